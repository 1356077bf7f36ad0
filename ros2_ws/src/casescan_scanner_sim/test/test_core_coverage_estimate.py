"""Tests of casescan_scanner_sim.core.coverage_estimate (fast coverage estimate).

The estimate is validated against the frame-by-frame executor on a short plan: both must
agree on the reconstruction rate of the patch the plan scans.
"""
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.cell import default_cell
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import coverage_estimate as ce
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core.cell_check import SimCellCheck
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.plan_samples import plan_yaw

CASING = paper_casing(with_features=True)
SCANNER = paper_scanner()


@pytest.fixture(scope='module')
def paper_plan():
    return plan_scan(CASING, SCANNER, paper_options(4, surfaces='both'))


@pytest.fixture(scope='module')
def mesh():
    return CASING.mesh(0.005)


@pytest.fixture(scope='module')
def models():
    m = SimCellCheck(CASING, default_cell())
    yield m
    m.close()


def test_window_selects_the_patch(mesh):
    grid = ce.SurfaceGrid(CASING, SCANNER, mesh=mesh, spacing=0.004, surfaces=('outer',))
    w = grid.walls['outer']
    idx = w.window(0.5, 0.3, 0.05, 0.02)
    arc = np.abs((w.theta[idx] - 0.5 + np.pi) % (2 * np.pi) - np.pi) * np.hypot(
        w.points[idx, 0], w.points[idx, 1])
    assert len(idx) > 100
    assert np.all(np.abs(w.z[idx] - 0.3) <= 0.02 + 1e-9) and np.all(arc <= 0.06)


def test_boss_shadows_and_field_band(mesh):
    """A pose looking at a boss: the samples right beside it are in camera/laser shadow."""
    grid = ce.SurfaceGrid(CASING, SCANNER, mesh=mesh, spacing=0.002, surfaces=('outer',))
    boss = next(f for f in CASING.features if f.kind == 'boss')
    r = float(CASING.outer_radius(boss.z_center)) + 0.30
    th = boss.theta_center + 0.12          # looking at the boss from well beside it
    et = np.array([-math.sin(th), math.cos(th), 0.0])
    z = -np.array([math.cos(th), math.sin(th), 0.0])
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = et, np.cross(z, et), z
    T[:3, 3] = [r * math.cos(th), r * math.sin(th), boss.z_center]
    idx = grid.candidates('outer', T)
    inf = grid.in_field('outer', T, idx)
    vis = grid.visible('outer', T, idx[inf])
    assert inf.sum() > 1000 and vis.mean() > 0.9
    assert not vis.all()                   # the boss (4 mm proud) hides some of its foot


def test_estimate_matches_executor_on_a_short_plan(models, mesh):
    """Fast estimate vs frame-by-frame executor: the same patch measured."""
    layout = models.layout
    plan = plan_scan(CASING, SCANNER, paper_options(4, surfaces='outer'))
    n = 16                                  # approach + 7 sides of ring 0
    yaw = plan_yaw(plan, layout, 'follow')
    short = replace(plan, positions=plan.positions[:n], quaternions=plan.quaternions[:n],
                    kinds=plan.kinds[:n], trigger=plan.trigger[:n],
                    ring_index=plan.ring_index[:n], positioner_yaw=yaw[:n],
                    rings=plan.rings[:1])
    grid = ce.SurfaceGrid(CASING, SCANNER, mesh=mesh, spacing=0.002, surfaces=('outer',))
    est = ce.estimate_coverage(short, models, grid)
    assert np.all(est.masks.ok)
    laser = LaserScanner(mesh, SCANNER)
    run = ex.ScanExecutor(short, layout, laser, models.tracker, models.kin, models.world,
                          options=ex.ExecutorOptions(seed=3, noise=False))
    pts = [f.points for f in run.frames() if len(f.points)]
    laser.close()
    pts = np.concatenate(pts).astype(float)         # the short plan sees the outer wall only
    w = grid.walls['outer']
    # measured: a point of the executor's cloud within 1 mm of the sample (the report's rule)
    measured = np.isfinite(cKDTree(pts).query(w.points, distance_upper_bound=0.001)[0])
    estimated = est.walls['outer'].level == ce.COVERED
    assert run.stats.tracking_losses == 0 and not run.stats.collisions
    # away from the open ends of the partial ring (where the field edge passes only once)
    th = w.theta[estimated]
    lo, hi = th.min() + 0.13 / 0.45, th.max() - 0.13 / 0.45
    inner = (w.theta > lo) & (w.theta < hi)
    measured &= inner
    estimated &= inner
    # the estimate agrees with the executor on >= 99 % of the samples it calls covered
    agree = np.count_nonzero(measured & estimated) / max(np.count_nonzero(estimated), 1)
    assert agree > 0.99, agree
    extra = np.count_nonzero(measured & ~estimated) / max(np.count_nonzero(measured), 1)
    assert extra < 0.03, extra
    assert 0.05 < est.walls['outer'].rate < 0.5
    assert np.count_nonzero(estimated) > 5000


def test_levels_name_the_loss(models, mesh, paper_plan):
    """Casing fixed: the far side is out of reach or untracked, not lost to the field."""
    grid = ce.SurfaceGrid(CASING, SCANNER, mesh=mesh, spacing=0.006, surfaces=('outer',))
    outer = replace(paper_plan, positioner_yaw=None)
    est = ce.estimate_coverage(outer, models, grid, step=0.05)
    loss = est.walls['outer'].losses()
    assert loss['robot'] + loss['tracker'] > 0.4
    assert loss['field'] < 0.01
    assert any(r['unreachable'] > 0.2 for r in est.ring_stats)
    excl = ce.line_of_sight_exclusion(grid, {'outer': est.walls['outer'].level})
    assert excl['outer'].mean() < 0.01
