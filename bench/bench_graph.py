"""Benchmark: the recorded session through the node graph beside its ROS-free core.

Each row runs ``make demo``'s path: the session runner (in this process) with its four node
processes (recorder, io, simulator, planner, their shipped config files), the io trigger chain
and the recorder writing the MCAP bag, on a shortened plan: the planner's whole plan, executed
from the pose that leaves its last ``--fraction`` (the runner's start index). Beside it, the
ROS-free core runs the same plan (decoded from the bag's ``scan_plan``) from the same pose:
``ScanExecutor`` with the simulator's parameters (``config/scanner_sim.yaml`` over the node's
defaults, the session's point rate), the same mesh, cell, tracker and laser, no ROS, no
recording. Sessions and core runs alternate ``--repeat`` times; the best of each is printed.

Printed per row: simulated seconds, wall seconds of the execute phase (the simulator's own
loop time), times real time of both, their ratio (how much of the core's speed the graph
keeps), CPU seconds of each process per simulated second, and the clouds and points in the
bag against the simulator's result and the core run (every cloud must be in the bag).

Rows (``--rows``): ``demo``: paper casing, both walls, method optimized, 60,000 points/s;
``full-rate``: small casing, outer wall, method model, 480,000 points/s.

    source setup.sh && python bench/bench_graph.py [--rows demo full-rate] [--fraction 0.25]
    [--repeat 2] [--no-core]
"""
from __future__ import annotations

import argparse
import io
import os
import random
import sys
import tempfile
import threading
import time
from contextlib import redirect_stdout
from pathlib import Path
from typing import Any, Dict, List, Optional

import yaml

#: name -> (session overrides, goal in times real time, what the goal is)
ROWS: Dict[str, tuple] = {
    'demo': (dict(casing='paper', surfaces='both', method='optimized', point_rate=60000.0),
             15.0, 'paper casing, both walls, optimized, 60,000 points/s'),
    'full-rate': (dict(casing='small', surfaces='outer', method='model', point_rate=480000.0),
                  4.0, 'small casing, outer wall, model, 480,000 points/s'),
}
_TICK = os.sysconf('SC_CLK_TCK')


def _cpu_seconds(pid: int) -> Optional[float]:
    """CPU time (user + system) of a process, s; None when it is gone."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _TICK
    except (OSError, IndexError, ValueError):
        return None


class CpuWatch:
    """Samples the CPU time of the session's child processes (the last value before each exit).

    :param supervisor: the session's supervisor (its ``children`` have ``label`` and ``pid``).
    """

    def __init__(self, supervisor: Any) -> None:
        """Start sampling every 0.2 s."""
        self.supervisor = supervisor
        self.cpu: Dict[str, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            for child in list(self.supervisor.children):
                value = _cpu_seconds(child.pid)
                if value is not None:
                    self.cpu[child.label] = value

    def stop(self) -> Dict[str, float]:
        """Stop sampling; return CPU seconds per child label."""
        self._stop.set()
        self._thread.join()
        return dict(self.cpu)


def sim_parameters() -> Dict[str, Any]:
    """Return the simulator's parameter values: ``scanner_sim.yaml`` over the defaults."""
    from casescan_bringup.session import share_dir
    from casescan_scanner_sim.scanner_sim_node import PARAMETERS

    values = {spec.name: spec.default for spec in PARAMETERS}
    document = yaml.safe_load((share_dir() / 'scanner_sim.yaml').read_text()) or {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f'{prefix}{key}.', item)
        else:
            values[prefix[:-1]] = value

    for key, section in document.items():
        if str(key).endswith('casescan_scanner_sim'):
            walk('', section.get('ros__parameters', {}))
    return values


def bag_clouds(bag: Path) -> tuple:
    """``(clouds, points)`` of the ``points`` topic of a bag."""
    from rosbags.highlevel import AnyReader

    clouds = points = 0
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic.endswith('/points')]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            clouds += 1
            points += int(msg.width) * int(msg.height)
    return clouds, points


def run_session(overrides: dict, fraction: float, out: Path) -> dict:
    """Run one recorded session on the last ``fraction`` of the plan; return its figures."""
    from casescan_bringup.core.sessionconf import load_config
    from casescan_bringup.session import Session, share_dir

    # the rows time the execute phase; planning (the optimizer's own row) may take minutes on
    # a loaded machine
    config = load_config(share_dir() / 'session.yaml', dict(overrides, plan_timeout=600.0))

    class ShortSession(Session):
        """The runner, executing the plan from the pose that leaves its last ``fraction``."""

        def make_plan(self) -> Any:
            plan = super().make_plan()
            self.s['start_index'] = int(len(plan.poses) * (1.0 - fraction))
            return plan

    log = io.StringIO()
    session = ShortSession(config, out, report=False, log=log)
    start = time.monotonic()
    watch: Optional[CpuWatch] = None
    real_start = session.start_processes

    def start_processes() -> None:
        nonlocal watch
        real_start()
        watch = CpuWatch(session.supervisor)

    session.start_processes = start_processes  # type: ignore[method-assign]
    with redirect_stdout(io.StringIO()):
        code = session.run()
    cpu = watch.stop() if watch is not None else {}
    res = session.result
    if code != 0 or res is None or not res.success:
        tail = '\n'.join(log.getvalue().splitlines()[-15:])
        raise RuntimeError(f'session failed (exit code {code}):\n{tail}')
    clouds, points = bag_clouds(session.bag)
    return dict(plan=session.plan, start=int(session.s['start_index']),
                sim=float(res.simulated_duration), wall=float(res.wall_duration),
                frames=int(res.frames), points=int(res.points), bag_clouds=clouds,
                bag_points=points, cpu=cpu, total=time.monotonic() - start)


def run_core(plan_msg: Any, start: int, point_rate: float) -> dict:
    """Run the ROS-free core on the same plan from pose ``start``; return its figures."""
    from casescan_planner.conversions import plan_from_msg
    from casescan_scanner_sim.core import executor as ex
    from casescan_planner.core.cell import cell_or_default
    from casescan_scanner_sim.core.kinematics import OPWKinematics
    from casescan_scanner_sim.core.laser import LaserScanner
    from casescan_scanner_sim.core.tracker import TrackerModel
    from casescan_scanner_sim.core.world import SimWorld
    from casescan_scanner_sim.scanner_sim_node import executor_options

    values = sim_parameters()
    values['point_rate'] = point_rate
    plan = plan_from_msg(plan_msg)
    layout = cell_or_default(str(values['cell_file']))
    mesh = plan.casing.mesh(float(values['casing.mesh_spacing']))
    world = SimWorld(layout, mesh)
    laser = LaserScanner(mesh, plan.scanner, frame_rate=float(values['frame_rate']))
    tracker = TrackerModel.from_cell(
        layout, sigma_position=float(values['tracker.sigma_position']),
        sigma_orientation=float(values['tracker.sigma_orientation']))
    try:
        runner = ex.ScanExecutor(plan, layout, laser, tracker, OPWKinematics(), world,
                                 options=executor_options(values.__getitem__, layout),
                                 start_index=start)
        cpu0, t0 = time.process_time(), time.perf_counter()
        stats = runner.run()
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    finally:
        world.close()
        laser.close()
    return dict(sim=float(stats.simulated_duration), wall=wall, cpu=cpu,
                frames=int(stats.point_frames), points=int(stats.points), state=stats.state)


def main(argv: Optional[List[str]] = None) -> int:
    """Run the rows and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--rows', nargs='+', choices=list(ROWS), default=list(ROWS))
    ap.add_argument('--fraction', type=float, default=0.25,
                    help='run the last fraction of each plan (1 = the whole plan)')
    ap.add_argument('--repeat', type=int, default=2, help='sessions and core runs per row')
    ap.add_argument('--no-core', action='store_true', help='sessions only')
    args = ap.parse_args(argv)
    if not 0.0 < args.fraction <= 1.0:
        ap.error('--fraction must be in (0, 1]')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(100, 199)))
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    print(f'bench_graph: ROS_DOMAIN_ID {os.environ["ROS_DOMAIN_ID"]}, last '
          f'{100 * args.fraction:g} % of each plan, best of {args.repeat}; load average '
          f'{os.getloadavg()[0]:.1f} at the start', flush=True)
    results = []
    ok = True
    for name in args.rows:
        overrides, goal, text = ROWS[name]
        sessions: List[dict] = []
        cores: List[dict] = []
        for i in range(args.repeat):
            with tempfile.TemporaryDirectory(prefix='bench_graph_') as tmp:
                s = run_session(overrides, args.fraction, Path(tmp) / 'session')
            sessions.append(s)
            print(f"  {name} session {i + 1}: {s['sim']:.1f} s simulated in {s['wall']:.1f} s "
                  f"= {s['sim'] / s['wall']:.2f}x ({s['total']:.0f} s with start-up and "
                  f"planning), {s['bag_clouds']} of {s['frames']} clouds in the bag", flush=True)
            if not args.no_core:
                c = run_core(s['plan'], s['start'], overrides['point_rate'])
                cores.append(c)
                print(f"  {name} core {i + 1}: {c['sim']:.1f} s simulated in {c['wall']:.1f} s "
                      f"= {c['sim'] / c['wall']:.2f}x", flush=True)
        results.append((name, goal, text, sessions, cores))
    print()
    print('| row | goal | graph x real | core x real | graph / core | CPU s per simulated s '
          '(sim, recorder, io, planner; core) | clouds in bag / sent | points bag / sent / '
          'core |')
    print('|---|---|---|---|---|---|---|---|')
    for name, goal, text, sessions, cores in results:
        s = min(sessions, key=lambda r: r['wall'])
        sx = s['sim'] / s['wall']
        cpu = ', '.join(f"{s['cpu'].get(k, float('nan')) / s['sim']:.3f}"
                        for k in ('sim', 'recorder', 'io', 'planner'))
        if cores:
            c = min(cores, key=lambda r: r['wall'])
            cx = c['sim'] / c['wall']
            core_cells = (f'{cx:.2f}', f'{sx / cx:.2f}', f"{c['cpu'] / c['sim']:.3f}",
                          str(c['points']))
        else:
            core_cells = ('-', '-', '-', '-')
        lost = [r for r in sessions if r['bag_clouds'] != r['frames']
                or r['bag_points'] != r['points']]
        ok = ok and not lost
        print(f"| {name}: {text} | >= {goal:g}x | {sx:.2f} | {core_cells[0]} | "
              f"{core_cells[1]} | {cpu}; {core_cells[2]} | {s['bag_clouds']} / {s['frames']} "
              f"| {s['bag_points']} / {s['points']} / {core_cells[3]} |")
        if lost:
            print(f'{name}: {len(lost)} sessions lost clouds or points in the bag')
    print(f'load average {os.getloadavg()[0]:.1f} at the end')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
