"""Tests of casescan_scanner_sim.core.occlusion (first estimate of tracking losses)."""
import math

import numpy as np
import pytest

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import occlusion as oc
from casescan_planner.core.cell import default_cell

CASING = paper_casing(with_features=True)


@pytest.fixture(scope='module')
def paper_plan():
    return plan_scan(CASING, paper_scanner(), paper_options(4, surfaces='both'))


@pytest.fixture(scope='module')
def mesh():
    return CASING.mesh(0.005)


def test_first_estimate_default_cell_hides_a_quarter_of_the_lower_rings(paper_plan, mesh):
    """Issue 8: 25-30 % of the lower rings' positions hidden by the casing itself."""
    occ = oc.ring_occlusion(paper_plan, mesh, oc.tracker_in_workpiece(default_cell()))
    outer = [o for o in occ if o.surface == 'outer']
    lower = [o.hidden for o in outer[:2]]
    assert 0.25 <= float(np.mean(lower)) <= 0.30, lower
    assert all(0.2 <= h <= 0.35 for h in lower), lower
    assert outer[-1].hidden < 0.05            # the top ring is seen over the casing
    assert all(o.positions > 100 for o in occ)


def test_occlusion_grows_as_the_tracker_comes_down(paper_plan, mesh):
    rows = oc.occlusion_sweep(paper_plan, mesh, default_cell(), [2.5], [1.5, 3.5],
                              [math.radians(130.0)], step=0.05)
    low, high = rows[0][3], rows[1][3]
    assert low[2] > high[2]                   # top outer ring: hidden only from low down
    assert low[3] > high[3]                   # lowest inner ring: seen only from high up
