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
from casescan_planner.core.cell import default_cell
from casescan_planner.core.methods import get_method
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_planner.errors import PlanningError
from casescan_scanner_sim.core import coverage_estimate as ce
from casescan_scanner_sim.core import optimize as op
from casescan_scanner_sim.core.cell_check import SimCellCheck
from casescan_scanner_sim.core.motion import program_duration
from casescan_scanner_sim.core.plan_samples import plan_yaw

SCANNER = paper_scanner()
FAST = op.OptimizeOptions(window_step=math.radians(15.0), sector_modes=('side',),
                          sample_step=0.08, iterations=2)


def _check(casing, opts, spacing, goal, step=0.05):
    models = SimCellCheck(casing, default_cell())
    try:
        rep = op.OptimizeReport()
        plan = op.optimize_plan(casing, SCANNER, models, PlanOptions(surfaces='both'),
                                opts=opts, report=rep)
        assert rep.verified, rep.failures
        assert plan.method == 'optimized'
        assert plan.positioner_yaw is not None and plan.positioner_yaw.shape == (len(plan),)
        assert np.all(np.abs(np.diff(plan.positioner_yaw)) < math.pi)
        grid = ce.SurfaceGrid(casing, SCANNER, spacing=spacing)
        est = ce.estimate_coverage(plan, models, grid, step=step)
        assert np.all(est.masks.robot_ok) and np.all(est.masks.tracked)
        for s, w in est.walls.items():
            assert w.rate >= goal, (s, w.losses())
        return plan, rep
    finally:
        models.close()


def test_registered_and_band_checked():
    assert isinstance(get_method('optimized'), op.OptimizedMethod)
    casing = paper_casing(with_features=False)
    # plan_scan: the method's options by name, the cell check from the entry point
    plan = plan_scan(casing, SCANNER, PlanOptions(method='optimized', surfaces='outer'),
                     method_options=FAST.values())
    assert plan.method == 'optimized' and len(plan.rings) == 3
    assert plan.positioner_yaw is not None
    with pytest.raises(PlanningError, match=r"unknown option 'optimized.speed'"):
        plan_scan(casing, SCANNER, PlanOptions(method='optimized'),
                  method_options={'optimized.speed': 1.0})
    with pytest.raises(PlanningError, match=r'optimized.iterations must be in \[1, 20\]'):
        plan_scan(casing, SCANNER, PlanOptions(method='optimized'),
                  method_options={'iterations': 0})


def test_paper_casing_meets_the_goal():
    """Issue 8 'Done when': >= 99.5 % per wall, no contact, tracked, time <= paper's."""
    casing = paper_casing(with_features=True)
    plan, rep = _check(casing, FAST, 0.004, 0.995, step=0.03)
    paper = plan_scan(casing, SCANNER, paper_options(4, surfaces='both'))
    follow = plan_yaw(paper, default_cell(), 'follow')
    from dataclasses import replace
    assert program_duration(plan) <= program_duration(replace(paper, positioner_yaw=follow))
    assert plan.posture_count < paper.posture_count
    assert plan.estimated_duration < paper.estimated_duration
    assert rep.mode == 'side' and rep.positioner_turns > len(plan.rings)


@pytest.mark.parametrize('r0, h, beta_deg', [(0.40, 0.45, 4.0), (0.46, 0.70, 10.0)])
def test_other_cone_casings(r0, h, beta_deg):
    casing = casing_from_parameters(r0, h, math.radians(beta_deg), 0.004,
                                    with_features=True)
    assert isinstance(casing, ConeCasing)
    plan, rep = _check(casing, FAST, 0.01, 0.95)  # see docs/coverage_study.md
    assert {r.surface for r in plan.rings} == {'outer', 'inner'}
    # the shorter inner standoff where it verifies, else the scanner's everywhere
    n = len(plan.rings) // 2
    assert rep.standoffs in ([0.30] * 2 * n, [0.30] * n + [0.27] * n)
    cb = math.cos(casing.cone_angle)
    for r, aw in zip(plan.rings, rep.standoffs):
        assert math.isclose(abs(r.path_radius - r.radius), aw * cb)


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
    cell = SimCellCheck(casing, far)
    try:
        with pytest.raises(planmod.PlanningError, match='presentation azimuth'):
            op.optimize_plan(casing, SCANNER, cell, PlanOptions(surfaces='outer'), opts=FAST)
    finally:
        cell.close()


def test_inner_options_verified_and_cover_at_least_as_much():
    """Issue 8 options: extra sides and the inner standoff give verified plans, no worse."""
    casing = paper_casing(with_features=True)
    models = SimCellCheck(casing, default_cell())
    configs = {'before': dict(standoff_inner=0.0, extra_sides_inner=0),
               'sides': dict(standoff_inner=0.0, extra_sides_inner=2),
               'aw': dict(standoff_inner=0.25, extra_sides_inner=0)}
    out = {}
    try:
        grid = ce.SurfaceGrid(casing, SCANNER, spacing=0.006, surfaces=('inner',))
        for name, kw in configs.items():
            rep = op.OptimizeReport()
            opts = op.OptimizeOptions(window_step=math.radians(15.0), sector_modes=('side',),
                                      sample_step=0.08, iterations=2, **kw)
            plan = op.optimize_plan(casing, SCANNER, models, PlanOptions(surfaces='inner'),
                                    opts=opts, report=rep)
            assert rep.verified, (name, rep.failures)
            check = models.verify_plan(plan, 0.08)
            assert check.ok and check.samples > len(plan), (name, check.failures)
            est = ce.estimate_coverage(plan, models, grid, step=0.04)
            out[name] = (plan, est.walls['inner'].rate, program_duration(plan))
    finally:
        models.close()
    before, sides, aw = out['before'], out['sides'], out['aw']
    assert [r.postures for r in sides[0].rings] == [r.postures + 2 for r in before[0].rings]
    for r in sides[0].rings:
        assert math.isclose(r.deflection_angle, 2.0 * math.pi / r.postures)
        assert r.deflection_angle < r.gamma_max
    assert sides[1] >= before[1] >= 0.99 and aw[1] >= before[1]
    assert 0.0 < sides[2] - before[2] < 6 * 2.0      # about one adjustment per added side
    # the inner path moves out by 0.05 m cos(beta); a longer path, still far below the bound
    cb = math.cos(casing.cone_angle)
    for r0, r1 in zip(before[0].rings, aw[0].rings):
        assert math.isclose(r1.path_radius, r1.radius - 0.25 * cb)
        assert math.isclose(r1.path_radius - r0.path_radius, 0.05 * cb)
    assert aw[0].path_length > before[0].path_length and 0.0 < aw[2] - before[2] < 40.0
    from casescan_planner.core.check import check_band
    assert check_band(aw[0]).ok
    assert aw[0].scanner.standoff == SCANNER.standoff     # the plan keeps the scanner


def test_ring_gammas_scanners_and_bad_values():
    specs = [planmod.RingSpec('outer', 0.1, 0.4375, 0.0),
             planmod.RingSpec('inner', 0.1, 0.433, 0.0)]
    bounds = [math.radians(6.468), math.radians(22.5)]
    g0 = op._ring_gammas(specs, bounds, op.OptimizeOptions())
    assert [planmod.ceil_count(2 * math.pi / g) for g in g0] == [57, 17]
    g = op._ring_gammas(specs, bounds, op.OptimizeOptions(extra_sides_outer=1,
                                                          extra_sides_inner=3))
    assert [planmod.ceil_count(2 * math.pi / x) for x in g] == [58, 20]
    with pytest.raises(PlanningError, match='extra_sides_inner'):
        op._ring_gammas(specs, bounds, op.OptimizeOptions(extra_sides_inner=-1))
    with pytest.raises(PlanningError, match='standoff_inner'):
        op._ring_scanners(specs, SCANNER, op.OptimizeOptions(standoff_inner=0.45))
    sc = op._ring_scanners(specs, SCANNER, op.OptimizeOptions(standoff_inner=0.25))
    assert sc[0] is SCANNER and sc[1].standoff == 0.25
    assert op.OptimizeOptions().standoff_inner == 0.27    # the measured default
