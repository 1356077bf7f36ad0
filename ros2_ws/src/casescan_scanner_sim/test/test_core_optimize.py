"""Tests of the planning method 'optimized' (casescan_scanner_sim.core.optimize).

Every plan is verified with the simulator's models (reach, contacts, tracking) and its
coverage estimated on the design surface; the paper casing must reach the issue's goal.
"""
import math

import numpy as np
import pytest

from casescan_planner.core import plan as planmod
from casescan_planner.core.casing import ConeCasing, MeshCasing, casing_from_parameters, \
    paper_casing
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import coverage_estimate as ce
from casescan_scanner_sim.core import optimize as op
from casescan_scanner_sim.core.cell import default_cell

SCANNER = paper_scanner()
FAST = op.OptimizeOptions(window_step=math.radians(15.0), sector_modes=('side',),
                          sample_step=0.08, iterations=2)


def _check(casing, opts, spacing, goal, step=0.05):
    layout = default_cell()
    models = op.CellModels(casing, layout)
    try:
        rep = op.OptimizeReport()
        plan = op.optimize_plan(casing, SCANNER, layout, PlanOptions(surfaces='both'),
                                opts=opts, models=models, report=rep)
        assert rep.verified, rep.failures
        assert plan.method == 'optimized'
        assert plan.positioner_yaw is not None and plan.positioner_yaw.shape == (len(plan),)
        assert np.all(np.abs(np.diff(plan.positioner_yaw)) < math.pi)
        grid = ce.SurfaceGrid(casing, SCANNER, spacing=spacing)
        est = ce.estimate_coverage(plan, layout, grid, models.world, models.tracker,
                                   models.kin, step=step)
        assert np.all(est.masks.robot_ok) and np.all(est.masks.tracked)
        for s, w in est.walls.items():
            assert w.rate >= goal, (s, w.losses())
        return plan, rep
    finally:
        models.close()


def test_registered_and_band_checked():
    from casescan_planner.core.check import check_band
    assert planmod.METHODS['optimized'] is op._method_optimized
    casing = paper_casing(with_features=False)
    plan = op.optimize_plan(casing, SCANNER, default_cell(), PlanOptions(surfaces='outer'),
                            opts=FAST)
    assert check_band(plan).ok            # what plan_scan checks for every method
    assert plan.method == 'optimized' and len(plan.rings) == 3
    assert plan.positioner_yaw is not None


def test_paper_casing_meets_the_goal():
    """Issue 8 'Done when': >= 99.5 % per wall, no contact, tracked, time <= paper's."""
    casing = paper_casing(with_features=True)
    plan, rep = _check(casing, FAST, 0.004, 0.995, step=0.03)
    paper = plan_scan(casing, SCANNER, paper_options(4, surfaces='both'))
    follow = ce.plan_yaw(paper, default_cell(), 'follow')
    from dataclasses import replace
    assert op.program_duration(plan) <= op.program_duration(replace(paper,
                                                                    positioner_yaw=follow))
    assert plan.posture_count < paper.posture_count
    assert plan.estimated_duration < paper.estimated_duration
    assert rep.mode == 'side' and rep.positioner_turns > len(plan.rings)


@pytest.mark.parametrize('r0, h, beta_deg', [(0.40, 0.45, 4.0), (0.46, 0.70, 10.0)])
def test_other_cone_casings(r0, h, beta_deg):
    casing = casing_from_parameters(r0, h, math.radians(beta_deg), 0.004,
                                    with_features=True)
    assert isinstance(casing, ConeCasing)
    plan, _ = _check(casing, FAST, 0.01, 0.95)  # see docs/coverage_study.md
    assert {r.surface for r in plan.rings} == {'outer', 'inner'}


def test_mesh_casing(tmp_path):
    cone = casing_from_parameters(0.43, 0.55, math.radians(8.0), 0.005, with_features=True)
    path = tmp_path / 'casing.stl'
    cone.mesh(0.01).export(str(path))
    casing = MeshCasing.from_file(str(path))
    plan, _ = _check(casing, FAST, 0.01, 0.95)  # see docs/coverage_study.md
    assert abs(plan.casing.height - 0.55) < 1e-3


def test_sector_plan_and_side_index():
    sides = op._ring_side_index(4)
    assert list(sides) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    opts = op.OptimizeOptions()
    per, count = op._sector_plan(60, (math.radians(150), math.radians(230)), opts)
    assert per * count >= 61 and per * 2 * math.pi / 60 <= math.radians(80)
    assert op._sector_plan(60, (0.0, 1.0), opts, 'side') == (1, 61)


def test_no_window_is_a_clear_error():
    casing = paper_casing(with_features=False)
    far = default_cell().with_changes(robot_base=np.array(
        [[1, 0, 0, -6.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float))
    with pytest.raises(planmod.PlanningError, match='presentation azimuth'):
        op.optimize_plan(casing, SCANNER, far, PlanOptions(surfaces='outer'), opts=FAST)
