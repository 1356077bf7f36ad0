"""Benchmark: the paper's whole scan session simulated without ROS (casescan_scanner_sim core).

Plans the paper casing (outer and inner rings), turns the turntable so every scan move faces
the robot (``cell.positioner_yaw_facing``, one yaw per scan move), and runs
``ScanExecutor`` frame by frame with the real world (PyBullet), kinematics, tracker and
Embree laser, at the demo's point rate and at the scanner's full 480,000 points/s. Prints a
table: simulated duration, wall time, simulated-to-wall ratio, frames/s and points.

Usage: ``python bench/bench_session.py [--rates 60000 480000] [--max-sim-time S]``;
``--max-sim-time`` stops each run after S simulated seconds (0 = the whole session).
"""
from __future__ import annotations

import argparse
import math
import time
from typing import List, Optional

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.plan import PlanOptions, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core import motion as mo
from casescan_scanner_sim.core.cell import default_cell, positioner_yaw_facing
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.core.world import SimWorld


def run(rate: float, max_sim_time: float, surfaces: str, azimuth: Optional[float],
        min_targets: int = 4) -> dict:
    """Simulate the session at one point rate; return the figures."""
    casing = paper_casing()
    plan = plan_scan(casing, paper_scanner(), PlanOptions(surfaces=surfaces))
    layout = default_cell()
    if azimuth is not None:
        layout = layout.with_changes(scan_azimuth=azimuth, inner_scan_azimuth=azimuth)
    poses = tf.pose_matrix(plan.positions, plan.quaternions)
    segments = np.cumsum(plan.kinds == mo.KIND_SCAN)
    plan.positioner_yaw = positioner_yaw_facing(poses, layout, segments)
    mesh = casing.mesh(0.005)
    world = SimWorld(layout, mesh, collision_spacing=0.01)
    laser = LaserScanner(mesh, paper_scanner())
    tracker = TrackerModel(layout.tracker, min_targets=min_targets)
    runner = ex.ScanExecutor(plan, layout, laser, tracker, OPWKinematics(), world,
                             options=ex.ExecutorOptions(point_rate=rate, seed=1,
                                                        abort_on_unreachable=False))
    t0 = time.perf_counter()
    for fr in runner.frames():
        if max_sim_time > 0 and fr.sim_time >= max_sim_time:
            break
    wall = time.perf_counter() - t0
    st = runner.stats
    world.close()
    laser.close()
    return dict(rate=rate, poses=len(plan.kinds), program=runner.program.duration,
                sim=st.simulated_duration, wall=wall, frames=st.frames, points=st.points,
                state=st.state, unreachable=len(st.unreachable), collisions=len(st.collisions),
                tracked=st.tracked_fraction, speed=len(st.joint_speed_violations),
                message=st.message)


def main(argv: Optional[List[str]] = None) -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rates', type=float, nargs='+', default=[60000.0, 480000.0])
    ap.add_argument('--max-sim-time', type=float, default=0.0)
    ap.add_argument('--surfaces', default='both', choices=['outer', 'inner', 'both'])
    ap.add_argument('--scan-azimuth-deg', type=float, default=None,
                    help="world azimuth the turntable turns each scan move to (default: the "
                         "cell's scan_azimuth)")
    ap.add_argument('--min-targets', type=int, default=4,
                    help='visible tracker targets needed for tracking')
    args = ap.parse_args(argv)
    az = None if args.scan_azimuth_deg is None else math.radians(args.scan_azimuth_deg)
    rows = [run(r, args.max_sim_time, args.surfaces, az, args.min_targets) for r in args.rates]
    print(f"{'points/s':>9} {'poses':>5} {'program s':>9} {'sim s':>8} {'wall s':>8} "
          f"{'sim/wall':>8} {'frames/s':>8} {'points':>10} {'tracked':>7} {'unreach':>7} "
          f"{'collis':>6} {'jspeed':>6} state")
    for r in rows:
        print(f"{r['rate']:9.0f} {r['poses']:5d} {r['program']:9.1f} {r['sim']:8.1f} "
              f"{r['wall']:8.1f} {r['sim'] / max(r['wall'], 1e-9):8.2f} "
              f"{r['frames'] / max(r['wall'], 1e-9):8.0f} {r['points']:10d} "
              f"{r['tracked']:7.3f} {r['unreachable']:7d} {r['collisions']:6d} "
              f"{r['speed']:6d} {r['state']}")
    for r in rows:
        if r['message']:
            print(f"{r['rate']:.0f} points/s: {r['message']}")


if __name__ == '__main__':
    main()
