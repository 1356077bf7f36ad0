"""Benchmark: the paper's whole scan session simulated without ROS (casescan_scanner_sim core).

Plans the paper casing (Table 4, outer and inner rings, 745 poses) and runs ``ScanExecutor``
over the whole session with the real world (PyBullet), kinematics, tracker and Embree laser,
without recording, at the demo's point rate (60,000 points/s) and at the scanner's full
480,000 points/s. The positioner follows the scan (``positioner_mode='follow'``: the
turntable presents every scan move to the robot) unless ``--positioner fixed`` (the paper's
fixed casing; unreachable poses are skipped and reported). Prints a table: simulated
duration, wall time, simulated-to-wall ratio, frames/s, points, tracked fraction of the
scan time, then the tracked fraction per ring.

Usage: ``python bench/bench_session.py [--rates 60000 480000] [--max-sim-time S]
[--positioner follow|fixed] [--tracker-stride N] [--backends native embreex] [--profile]``;
``--max-sim-time`` stops each run after S simulated seconds (0 = the whole session). Each
rate runs with the native laser kernel and with the numpy/embreex path, side by side.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from typing import Dict, List, Optional

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.kinds import SCAN, SURFACE_CHOICES
from casescan_planner.core.plan import paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import executor as ex
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.core.world import SimWorld


def run(rate: float, max_sim_time: float, surfaces: str, positioner: str,
        tracker_stride: int, profile: bool = False, backend: str = 'native') -> dict:
    """Simulate the session at one point rate; return the figures.

    :param rate: scanner point rate, points/s.
    :param max_sim_time: stop after this simulated time, s (0 = the whole session).
    :param surfaces: ``'outer'``, ``'inner'`` or ``'both'``.
    :param positioner: ``'follow'`` or ``'fixed'``.
    :param tracker_stride: tracker line-of-sight test every N frames.
    :param profile: print a cProfile summary of the run.
    :param backend: laser backend (``'native'`` kernel or the ``'embreex'`` numpy path).
    :returns: a dict of figures.
    """
    casing = paper_casing()
    plan = plan_scan(casing, paper_scanner(), paper_options(4, surfaces=surfaces))
    layout = default_cell()
    mesh = casing.mesh(0.005)
    world = SimWorld(layout, mesh, collision_spacing=0.01)
    laser = LaserScanner(mesh, paper_scanner(), backend=backend)
    tracker = TrackerModel.from_cell(layout)
    options = ex.ExecutorOptions(point_rate=rate, seed=1, unreachable='skip',
                                 positioner_mode=positioner, tracker_stride=tracker_stride)
    runner = ex.ScanExecutor(plan, layout, laser, tracker, OPWKinematics(), world,
                             options=options)
    ring_time: Dict[int, List[int]] = {}
    prof = cProfile.Profile() if profile else None
    t0 = time.perf_counter()
    if prof is not None:
        prof.enable()
    for fr in runner.frames():
        if fr.sample.kind == SCAN and fr.sample.trigger and not fr.paused:
            acc = ring_time.setdefault(fr.ring, [0, 0])
            acc[0] += 1
            acc[1] += int(fr.tracked)
        if max_sim_time > 0 and fr.sim_time >= max_sim_time:
            break
    if prof is not None:
        prof.disable()
    wall = time.perf_counter() - t0
    if prof is not None:
        pstats.Stats(prof).sort_stats('cumulative').print_stats(20)
    st = runner.stats
    world.close()
    laser.close()
    return dict(rate=rate, backend=laser.backend, poses=len(plan.kinds),
                program=runner.program.duration,
                sim=st.simulated_duration, wall=wall, frames=st.frames, points=st.points,
                state=st.state, unreachable=len(st.unreachable), collisions=len(st.collisions),
                tracked=st.tracked_fraction, speed=len(st.joint_speed_violations),
                skipped=len(st.skipped_scan_moves), message=st.message,
                rings={r: v[1] / v[0] for r, v in sorted(ring_time.items()) if v[0]},
                surfaces=[plan.rings[r].surface for r in range(len(plan.rings))])


def main(argv: Optional[List[str]] = None) -> None:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rates', type=float, nargs='+', default=[60000.0, 480000.0])
    ap.add_argument('--max-sim-time', type=float, default=0.0)
    ap.add_argument('--surfaces', default='both', choices=SURFACE_CHOICES)
    ap.add_argument('--positioner', default='follow', choices=list(ex.POSITIONER_MODES))
    ap.add_argument('--tracker-stride', type=int, default=3,
                    help='tracker line-of-sight test every N frames (as the node default)')
    ap.add_argument('--profile', action='store_true', help='print a cProfile summary')
    ap.add_argument('--backends', nargs='+', default=['native', 'embreex'],
                    choices=['native', 'embreex'],
                    help='laser backends, each run at every rate (side by side)')
    args = ap.parse_args(argv)
    rows = [run(r, args.max_sim_time, args.surfaces, args.positioner, args.tracker_stride,
                args.profile, b) for r in args.rates for b in args.backends]
    print(f'positioner {args.positioner}, tracker stride {args.tracker_stride}, '
          'no recording')
    print(f"{'points/s':>9} {'laser':>7} {'poses':>5} {'program s':>9} {'sim s':>8} {'wall s':>8} "
          f"{'sim/wall':>8} {'frames/s':>8} {'points':>10} {'tracked':>7} {'unreach':>7} "
          f"{'skipped':>7} {'collis':>6} {'jspeed':>6} state")
    for r in rows:
        print(f"{r['rate']:9.0f} {r['backend']:>7} {r['poses']:5d} {r['program']:9.1f} "
              f"{r['sim']:8.1f} "
              f"{r['wall']:8.1f} {r['sim'] / max(r['wall'], 1e-9):8.2f} "
              f"{r['frames'] / max(r['wall'], 1e-9):8.0f} {r['points']:10d} "
              f"{r['tracked']:7.4f} {r['unreachable']:7d} {r['skipped']:7d} "
              f"{r['collisions']:6d} {r['speed']:6d} {r['state']}")
    for rate in args.rates:
        walls = {r['backend']: r['wall'] for r in rows if r['rate'] == rate}
        if 'native' in walls and 'embreex' in walls:
            print(f"{rate:.0f} points/s: the native laser kernel runs the session "
                  f"{walls['embreex'] / walls['native']:.2f} times as fast as the embreex "
                  "path")
    for r in rows:
        rings = ', '.join(f"{i} {r['surfaces'][i]} {100.0 * f:.2f}%"
                          for i, f in r['rings'].items())
        print(f"{r['rate']:.0f} points/s ({r['backend']}), tracked per ring: {rings}")
        if r['message']:
            print(f"{r['rate']:.0f} points/s ({r['backend']}): {r['message']}")


if __name__ == '__main__':
    main()
