"""Tests of casescan_scanner_sim.core.plan_samples (poses along a plan's moves)."""
import numpy as np
import pytest

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import plan_samples as ps
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.errors import CoverageEstimateError


@pytest.fixture(scope='module')
def paper_plan():
    return plan_scan(paper_casing(with_features=True), paper_scanner(),
                     paper_options(4, surfaces='both'))


def test_scan_move_samples_cover_scan_moves_only(paper_plan):
    s = ps.scan_move_samples(paper_plan, step=0.02)
    assert len(s) > 1000
    assert np.all(paper_plan.kinds[s.pose_index] == 0)
    assert set(np.unique(s.ring)) == set(range(6))
    assert np.all(s.surface[s.ring >= 3] == 1)
    with pytest.raises(CoverageEstimateError):
        ps.scan_move_samples(paper_plan, step=0.0)
    with pytest.raises(CoverageEstimateError):
        ps.plan_yaw(paper_plan, default_cell(), 'spin')
