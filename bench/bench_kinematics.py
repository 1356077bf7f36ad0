"""Benchmark of the IRB 6700 kinematics and the cell's collision and ray queries.

Prints a table: forward kinematics and closed-form IK (batched and single), joint-path
solving, collision checks at scan poses of the paper's plan, and batched ray tests.
Run: ``source setup.sh && python bench/bench_kinematics.py``.
"""
import math
import time

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.core.cell import default_cell, positioner_yaw_facing
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.reach import check_reachability
from casescan_scanner_sim.core.robot_model import IRB6700_LIMITS
from casescan_scanner_sim.core.world import SimWorld


def _rate(fn, count, repeat=3):
    """Best-of-``repeat`` rate of ``fn`` doing ``count`` items, items per second."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return count / best, best


def main() -> None:
    """Run every benchmark and print the table."""
    kin = OPWKinematics()
    rng = np.random.default_rng(0)
    n = 10000
    q = rng.uniform(IRB6700_LIMITS[:, 0], IRB6700_LIMITS[:, 1], (n, 6))
    T = kin.forward(q)
    rows = []
    r, t = _rate(lambda: kin.forward(q), n)
    rows.append(('FK batched (10,000 poses)', r, t))
    r, t = _rate(lambda: kin.solve_branches(T), n)
    rows.append(('IK all 8 branches, batched (10,000 poses)', r, t))
    r, t = _rate(lambda: kin.inverse_batch(T, q + 0.01), n)
    rows.append(('IK nearest, batched (10,000 poses)', r, t))
    m = 500
    r, t = _rate(lambda: [kin.inverse_nearest(T[i], q[i]) for i in range(m)], m)
    rows.append(('IK nearest, single pose calls', r, t))
    r, t = _rate(lambda: [kin.inverse(T[i]) for i in range(m)], m)
    rows.append(('IK all solutions with wraps, single', r, t))

    casing = paper_casing(with_features=True)
    mesh = casing.mesh(spacing=0.01)
    plan = plan_scan(casing, ScannerModel(), paper_options(4, surfaces='both'))
    P = tf.pose_matrix(plan.positions, plan.quaternions)
    lay = default_cell()
    yaw = positioner_yaw_facing(P, lay)
    r, t = _rate(lambda: check_reachability(P, lay, positioner_yaw=yaw,
                                            check_collision=False, interpolate=False),
                 len(P))
    rows.append((f'joint path on one branch (paper plan, {len(P)} poses)', r, t))
    t0 = time.perf_counter()
    world = SimWorld(lay, mesh)
    t_build = time.perf_counter() - t0
    try:
        rep = check_reachability(P, lay, positioner_yaw=yaw, world=world, interpolate=False)
        qs = rep.q[~np.isnan(rep.q[:, 0])]

        def collide():
            for i in range(len(qs)):
                world.set_positioner_yaw(float(yaw[i]))
                world.set_joints(qs[i])
                world.check_collisions()

        r, t = _rate(collide, len(qs), repeat=2)
        rows.append(('collision checks at scan poses (all pairs)', r, t))
        t0 = time.perf_counter()
        full = check_reachability(P, lay, positioner_yaw=yaw, world=world)
        t_full = time.perf_counter() - t0
        rows.append((f'full reach check ({full.checked_points} configurations)',
                     full.checked_points / t_full, t_full))
        nr = 100000
        W = world.world_from_workpiece()
        ang = rng.uniform(-math.pi, math.pi, nr)
        z = W[2, 3] + rng.uniform(0.0, 0.6, nr)
        starts = np.column_stack([W[0, 3] + 0.2 * np.cos(ang), W[1, 3] + 0.2 * np.sin(ang), z])
        ends = np.column_stack([W[0, 3] + 1.5 * np.cos(ang), W[1, 3] + 1.5 * np.sin(ang), z])
        r, t = _rate(lambda: world.ray_test(starts, ends), nr, repeat=2)
        rows.append(('ray_test (100,000 rays through the casing)', r, t))
    finally:
        world.close()
    print(f'SimWorld build (casing mesh {len(mesh.faces)} triangles): {t_build:.3f} s')
    print(f'{"benchmark":<58} {"per second":>14} {"time (s)":>10}')
    for name, rate, secs in rows:
        print(f'{name:<58} {rate:>14,.0f} {secs:>10.4f}')


if __name__ == '__main__':
    main()
