"""Session runner (``ros2 run casescan_bringup session``): a whole recorded scan, no launch.

Starts the recorder, the I/O node, the simulator and the planner as processes in the session
namespace with the YAML files of ``config/``, waits until they are in the graph, asks the
planner for the plan (``plan_scan``, published and latched on ``scan_plan``), arms the I/O,
runs ``execute_scan`` with a progress bar on stderr, stops the nodes without losing a cloud
(see :meth:`Session.stop_processes`), writes the report and prints the summary table.
Planner and simulator work in one cell: the config's ``cell_file`` (``--cell FILE``; '' =
the default cell). The simulator writes the robot program it ran into ``<out>/program/``:
the RAPID module of the cell (``<controller.module>.mod``) and ``plan.json`` (poses with
position, quaternion and ``positioner_yaw``). SIGINT, SIGTERM or SIGHUP (the terminal
closed; the runner's output then goes on in ``logs/session.log``) cancels the goal, closes
the bag and stops every process; the exit code is then non-zero. A second signal cuts the
waits of the stop short. The children get a parent-death signal when the runner dies (they
stop as on SIGTERM), also when it is killed, so a new session can start at once; the bag of
a killed session is readable (closed by the recorder, or recovered by ``casescan-report``).

A full disk: the recorder closes the bag before the disk is full (``recorder.min_free_bytes``)
and exits with code 3; the runner stops the scan, says that the disk is full and exits 1.

Failures mid-session: a simulator that dies is started again and the goal is resumed from the
last completed pose (``start_index``; up to ``session.max_restarts`` times); the runs, the gap
and the poses run again go to ``session.json``, the report and the summary. A recorder that
dies stops the scan; its bag is recovered up to the last flushed chunk and the runner says
what was lost (``session.json`` ``recorder_lost``); the exit code is then 1.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any, Optional, Sequence

from casescan_common.core.processes import parent_death_signal
from casescan_common.core.ros_args import ros_args
from casescan_common.executables import ExecutableNotFound, executable_path
from casescan_planner.core.kinds import PLAN_SURFACE_CHOICES
from casescan_planner.core.methods import method_names

from .conversions import plan_request
from .core.bag import EXIT_DISK_FULL
from .core.session_runs import RunLog, recorder_loss
from .core.sessionconf import load_config
from .core.supervisor import Supervisor
from .errors import BringupError, SessionError, SimulatorDied
from .goal import GoalRunner
from .resume import Resumer, execute_with_resume
from .session_client import SessionClient

EXIT_FAILED = 1
EXIT_INTERRUPTED = 130


def share_dir() -> Path:
    """Config directory: the installed share of casescan_bringup, else the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        share = Path(get_package_share_directory('casescan_bringup')) / 'config'
        if (share / 'session.yaml').exists():
            return share
    except Exception:  # not in the ament index: use the source tree
        pass
    return Path(__file__).resolve().parents[1] / 'config'


def executable(package: str, name: str) -> Path:
    """``lib/<package>/<name>`` through the ament index, as ``ros2 run`` finds it.

    :raises SessionError: when the package or the executable is not installed.
    """
    try:
        return executable_path(package, name)
    except ExecutableNotFound as exc:
        raise SessionError(str(exc)) from None


def session_uses_sim_time(config: dict[str, Any]) -> bool:
    """Whether the session's nodes follow ``/clock``: the simulator publishes it off real time.

    :param config: the validated configuration.
    """
    return float(config['session']['time_scale']) != 1.0


def node_commands(config: dict[str, Any], namespace: str, bag: Path,
                  config_dir: Path, program_dir: Optional[Path] = None
                  ) -> list[tuple[str, str, list[str]]]:
    """Return (label, node name, command line) of the session's processes, in start order.

    The recorder comes first (it must hold every message), then io, sim and planner with
    their params files from ``config_dir``; the simulator also gets the session's time
    scale and point rate (it takes the casing and the scanner from the plan) and
    ``program_dir`` (where it writes the robot program it runs); planner and simulator get
    the session's ``cell_file`` (one cell for both; '' = the default cell). One time base:
    a simulator off real time publishes ``/clock``, and then every other node follows it
    (``use_sim_time``); the simulator itself never does (it is the clock).
    """
    s = config['session']
    rec = s['recorder']
    sim_time = session_uses_sim_time(config)
    recorder = [str(executable('casescan_bringup', 'recorder')), *ros_args(
        namespace=namespace, params={'bag_path': str(bag),
                                     'flush_period': float(rec['flush_period']),
                                     'use_sim_time': sim_time,
                                     **({'min_free_bytes': int(rec['min_free_bytes'])}
                                        if 'min_free_bytes' in rec else {})})]
    commands = [('recorder', 'casescan_recorder', recorder)]
    cell = str(s.get('cell_file', '') or '')
    params: dict[str, dict[str, Any]] = {
        'sim': {'time_scale': float(s['time_scale']), 'point_rate': float(s['point_rate']),
                'cell_file': cell, 'use_sim_time': False},
        'planner': {'cell_file': cell, 'use_sim_time': sim_time},
        'io': {'use_sim_time': sim_time}}
    if program_dir is not None:
        params['sim']['program_dir'] = str(program_dir)
    for key in ('io', 'sim', 'planner'):
        spec = s['nodes'][key]
        params_file = config_dir / spec.get('params_file', '')
        files = [str(params_file)] if spec.get('params_file') and params_file.is_file() else []
        argv = [str(executable(spec['package'], spec['executable'])),
                *ros_args(namespace=namespace, params_files=files, params=params.get(key))]
        commands.append((key, spec['name'], argv))
    return commands


class Session:
    """One scan session: start the processes, plan, arm, scan, drain, stop, report.

    The jobs live in their own modules: the processes in
    :class:`~casescan_bringup.core.supervisor.Supervisor`, the ROS side in
    :class:`~casescan_bringup.session_client.SessionClient`, the goal in
    :class:`~casescan_bringup.goal.GoalRunner`, the restart of a dead simulator in
    :mod:`casescan_bringup.resume`, the runs in
    :class:`~casescan_bringup.core.session_runs.RunLog`; the report takes the runs through
    :func:`~casescan_bringup.session_bag.report_from_bag`.

    :param config: validated configuration (see :mod:`casescan_bringup.core.sessionconf`).
    :param out_dir: the session folder.
    :param report: whether to write the report.
    :param log: where progress and messages go (stderr).
    """

    def __init__(self, config: dict[str, Any], out_dir: Path, report: bool = True,
                 log: Any = None) -> None:
        """Prepare the session (nothing is started yet)."""
        self.config = config
        self.s = config['session']
        self.ns = self.s['namespace'].rstrip('/') or '/'
        self.out = Path(out_dir)
        self.bag = self.out / 'bag'
        #: The simulator writes the robot program it runs here (RAPID module and JSON plan).
        self.program_dir = (self.out / 'program').resolve()
        self.want_report = report
        self.err = log if log is not None else sys.stderr
        #: Set by the signal handler: the name of the signal that interrupted the runner.
        self.interrupted: Optional[str] = None
        #: Signals received (a second one cuts the drain short).
        self.interrupts = 0
        self.supervisor = Supervisor(self.env(), self.out / 'logs', self.out / 'pids.json',
                                     preexec=parent_death_signal())
        self.client = SessionClient(self.ns, self.check)
        #: One entry per execute_scan goal sent (see :class:`RunLog`).
        self.runs = RunLog()
        self.goals = GoalRunner(self.client, self.runs, lambda: self.check_children(True),
                                lambda: self.interrupted, self.say, self.err,
                                float(self.s['time_scale']),
                                float(self.s.get('fault_timeout', 30.0)))
        self.plan: Any = None
        self.result: Any = None
        self.report_files: dict[str, Path] = {}
        self.summary: dict[str, Any] = {}
        #: Why the session failed (None when it did not).
        self.failure: Optional[str] = None
        #: Set when the recorder died: what the bag lost (see :meth:`recover_bag`).
        self.recorder_lost: Optional[dict[str, Any]] = None
        #: Set when the recorder closed the bag for a full disk: its ``disk_full`` summary.
        self.disk_full: Optional[dict[str, Any]] = None
        #: The drain at the stop: clouds expected and received (see :meth:`drain`).
        self.drained: dict[str, Any] = {}

    # ---------------------------------------------------------------- helpers
    def say(self, text: str) -> None:
        """Print a message line on stderr."""
        try:
            print(f'[session] {text}', file=self.err, flush=True)
        except OSError:  # the terminal hung up (the SIGHUP handler moves the output)
            pass

    def env(self) -> dict[str, str]:
        """Environment of the children: this one, discovery on localhost unless set."""
        env = dict(os.environ)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env['PYTHONUNBUFFERED'] = '1'
        return env

    def check(self, what: str) -> None:
        """Check run by every wait: every child alive, the runner not interrupted.

        :raises SessionError: a child died, or the runner was interrupted while ``what``.
        """
        self.check_children(sim_may_die=False)
        if self.interrupted:
            raise SessionError(f'interrupted by {self.interrupted} while {what}')

    def check_children(self, sim_may_die: bool = False) -> None:
        """Raise when a child died.

        :param sim_may_die: raise :class:`SimulatorDied` for the simulator (it is restarted
            and the goal resumed) instead of a session failure.
        :raises SimulatorDied: the simulator died and ``sim_may_die``.
        :raises SessionError: any other child died.
        """
        child = self.supervisor.dead()
        if child is None:
            return
        code = child.returncode
        if child.label == 'sim' and sim_may_die:
            raise SimulatorDied(code)
        if child.label == 'recorder' and code == EXIT_DISK_FULL:
            raise SessionError(self._disk_full_message())
        if child.label == 'recorder' and self.recorder_lost is None:
            self.recorder_lost = {'exit_code': code,
                                  'last_status': dict(self.client.recorder_status)}
            raise SessionError(
                f'the recorder died (exit code {code}) during the session: the scan is '
                'stopped; the bag keeps what was flushed (see "recorder lost" below)')
        raise SessionError(f'{child.label} ({child.argv[0]}) exited with code {code}; its '
                           f'last output:\n{child.tail()}')

    def _disk_full_message(self) -> str:
        """Say that the disk is full, with the recorder's figures (its summary file)."""
        info: dict[str, Any] = {}
        try:
            summary = json.loads((self.bag / 'recorder_summary.json').read_text())
            info = summary.get('disk_full') or {}
            info['messages_written'] = sum(summary.get('written', {}).values())
        except (OSError, ValueError):
            pass
        self.disk_full = info or {'message': 'the recorder exited with code '
                                             f'{EXIT_DISK_FULL} (disk full)'}
        closed = (self.bag / 'metadata.yaml').exists()
        mib = [f'{v / 2**20:.1f} MiB' if isinstance(v, int) else '?' for v in
               (info.get('free_bytes'), info.get('min_free_bytes'))]
        return (f'the disk is full: the recorder stopped with {mib[0]} free on the file '
                f'system of {self.bag} (it keeps recorder.min_free_bytes = {mib[1]} free, '
                'and what closing the bag needs); the scan is stopped; ' + (
                    f"the bag is closed and readable ({info.get('messages_written', '?')} "
                    'messages)' if closed else 'the bag was not closed: casescan-report '
                    'recovers it once there is space') +
                '; free space or write the session to another disk (--out)')

    # ---------------------------------------------------------------- steps
    def start_processes(self) -> None:
        """Start recorder, io, sim and planner with their params files."""
        for label, node_name, argv in node_commands(self.config, self.ns, self.bag,
                                                    share_dir(), self.program_dir):
            self.supervisor.start(label, node_name, argv)
        self.say(f'started {len(self.supervisor.children)} processes in {self.ns} '
                 f'(logs in {self.supervisor.logs})')

    def stop_processes(self) -> dict[str, int]:
        """Stop the scan and the processes without losing a cloud; return the exit codes.

        In flight at the stop are the clouds the simulator has published that the recorder has
        not received yet. So: (1) a goal still running is cancelled (bounded): the simulator
        stops publishing and its result says how many clouds it published; (2) the recorder is
        given up to ``drain_timeout`` to receive them (:meth:`drain`); (3) the simulator is
        stopped first, then the recorder (which drains once more and closes the bag while the
        other nodes still run), then io and planner.
        """
        if self.client.node is not None:
            try:
                self.goals.cancel('stopping: cancelling the scan')
                self.drain()
            except BringupError as exc:  # the client failed: stop the processes anyway
                self.say(f'warning: {exc}')
        return self.supervisor.stop(float(self.s['stop_timeout']), order=['sim', 'recorder'])

    def wait_for_nodes(self) -> None:
        """Wait until every child's node is in the graph.

        :raises SessionError: naming the missing node with its last output lines.
        """
        timeout = float(self.s['startup_timeout'])
        end = time.monotonic() + timeout
        pending = {self.client.resolve(c.node_name): c for c in self.supervisor.children}
        while pending:
            self.check('starting up')
            names = self.client.node_names()
            for fq in [k for k in pending if k in names]:
                pending.pop(fq)
            if pending and time.monotonic() > end:
                fq, child = next(iter(pending.items()))
                raise SessionError(f'node {fq} ({child.label}) did not come up within '
                                   f'{timeout:g} s; its last output:\n{child.tail()}')
            self.client.spin_once(0.1)
        self.say('all nodes are up')

    def make_plan(self) -> Any:
        """Ask the planner for the plan (published and latched) and return it."""
        req = plan_request(self.config)
        self.say(f"planning: casing {self.s['casing']}, method {req.method}, "
                 f'surfaces {req.surfaces}')
        plan = self.plan = self.client.plan(req, float(self.s['plan_timeout']))
        self.say(f'plan: {len(plan.rings)} rings, {len(plan.poses)} poses, '
                 f'{plan.posture_count} postures, Q = {plan.path_length:.3f} m, '
                 f'T = {plan.estimated_duration:.1f} s')
        # The recorder must hold the latched plan before the scan starts.
        self.client.spin_until(lambda: self.client.received('scan_plan') >= 1, 20.0,
                               'waiting for the recorder to record scan_plan')
        return plan

    def arm(self) -> None:
        """Arm the I/O module (io/arm true) once it sees the robot heartbeat (bounded)."""
        self.client.arm(float(self.s['startup_timeout']), 20.0)
        self.say('I/O armed')

    def execute(self) -> Any:
        """Run the execute_scan goal to its result, resuming after simulator deaths.

        :returns: the result of the last run.
        :raises SessionError: on interruption, rejection or too many simulator deaths.
        """
        resumer = Resumer(self.supervisor, self.client, self.runs,
                          float(self.s['startup_timeout']), lambda: self.interrupted, self.say)
        self.result = execute_with_resume(self.goals, resumer, self.runs, self.plan,
                                          int(self.s['start_index']),
                                          int(self.s.get('max_restarts', 2)), self.say)
        return self.result

    def expected_clouds(self) -> Optional[int]:
        """Point clouds the simulator published in this session, or None when unknown.

        The last run's result (also of a cancelled goal) gives its frames; the clouds of the
        earlier runs are what the recorder had received when the last run started. Unknown
        when the last goal gave no result (the simulator did not answer).
        """
        run = self.runs.last
        if run is None:
            return 0
        if run.get('frames') is None:
            return None
        return int(run.get('recorded_before', 0)) + int(run['frames'])

    def drain(self) -> None:
        """Wait (bounded) until the recorder has received every cloud the simulator published.

        Waits for :meth:`expected_clouds` in ``recorder/status`` with an empty write queue, or,
        when that number is unknown, until the recorder's count holds still for 2.5 s; at
        most ``drain_timeout`` s, cut short by a second signal. Nothing to wait for when the
        recorder is gone.
        """
        recorder = next((c for c in self.supervisor.children if c.label == 'recorder'), None)
        if recorder is None or not recorder.running() or self.disk_full is not None:
            return
        expected = self.expected_clouds()
        start = time.monotonic()
        end = start + float(self.s['drain_timeout'])
        count, since = -1, start
        got = self.client.received('points')
        while time.monotonic() < end and self.interrupts < 2 and recorder.running():
            self.client.spin_once(0.1)
            got = self.client.received('points')
            empty = self.client.recorder_status.get('queue_depth', 1) == 0
            if got != count:
                count, since = got, time.monotonic()
            if empty and (got >= expected if expected is not None
                          else time.monotonic() - since >= 2.5):
                break
        self.drained = {'expected': expected, 'received': got,
                        'waited_s': round(time.monotonic() - start, 3)}
        if expected is not None and got < expected:
            self.say(f'warning: the recorder received {got} of {expected} point clouds '
                     'before it was stopped')

    # ---------------------------------------------------------------- whole session
    def run(self) -> int:
        """Run the session; return the exit code."""
        self.out.mkdir(parents=True, exist_ok=True)
        code = 0
        failure: Optional[str] = None
        try:
            self.client.start()
            self.start_processes()
            self.wait_for_nodes()
            self.make_plan()
            self.arm()
            result = self.execute()
            if not result.success:
                failure = f'the scan failed: {result.message}'
        except BringupError as exc:
            failure = str(exc)
        finally:
            try:
                exit_codes = self.stop_processes()
            finally:
                self.client.stop()
        bad = {k: v for k, v in exit_codes.items() if v != 0}
        if bad and not failure and not self.interrupted:
            failure = 'processes exited with errors: ' + ', '.join(
                f'{k} {v}' for k, v in bad.items())
        if self.interrupted:
            code = EXIT_INTERRUPTED
        elif failure:
            code = EXIT_FAILED
        if failure:
            self.say(f'error: {failure}')
        self.failure = failure
        if self.recorder_lost is not None:
            self.recover_bag()
        self.write_session_file()
        self.write_report()
        self.print_summary(exit_codes)
        return code

    def write_session_file(self) -> None:
        """Write ``session.json``: the runs, the gaps, and what the recorder lost."""
        data = {'runs': self.runs.rows(), 'recorder_lost': self.recorder_lost,
                'disk_full': self.disk_full, 'drain': self.drained}
        try:
            (self.out / 'session.json').write_text(json.dumps(data, indent=2))
        except OSError as exc:
            self.say(f'cannot write session.json: {exc}')

    def recover_bag(self) -> None:
        """Recover the bag of a recorder that died and say what the bag lost."""
        from .core.bag import ensure_readable

        lost = self.recorder_lost or {}
        try:
            recovery = ensure_readable(self.bag)
        except BringupError as exc:
            self.say(f'recorder lost: the bag cannot be recovered: {exc}')
            lost['recovered'] = False
            return
        feedback = self.goals.feedback
        lost.update(recorder_loss(
            lost.get('exit_code'), lost.get('last_status') or {},
            recovery.message_counts if recovery is not None else None,
            recovery.lost_bytes if recovery is not None else 0, self.client.resolve('points'),
            int(feedback.points) if feedback is not None else 0))
        self.say(f"recorder lost: it died (exit code {lost.get('exit_code')}); the bag was "
                 f"recovered up to its last flushed chunk: {lost['messages_in_bag']} messages "
                 f"kept ({lost['clouds_in_bag']} point clouds); at its last status it had "
                 f"received {lost['received_at_last_status']} messages "
                 f"({lost['clouds_received_at_last_status']} clouds) and written "
                 f"{lost['written_at_last_status']}; everything published after its death is "
                 'not in the bag (the simulator had measured '
                 f"{lost['points_measured_by_the_simulator']} points by the end); "
                 f"{lost['truncated_bytes']} bytes of an unfinished chunk dropped")

    def write_report(self) -> None:
        """Report from the bag (also after a failure, when the bag holds data)."""
        if not self.want_report or not (self.bag / 'metadata.yaml').exists():
            if self.bag.exists():
                self.say(f'bag: {self.bag}')
            return
        from .session_bag import report_from_bag

        r = self.s['report']
        try:
            report, self.report_files = report_from_bag(
                self.bag, self.out / 'report', spacing=float(r['spacing']),
                tolerance=float(r['tolerance']), cell=float(r['cell']),
                session_runs=self.runs.rows() if len(self.runs) > 1 else None,
                recorder_lost=self.recorder_lost)
            self.summary = report.summary
        except (BringupError, OSError) as exc:  # OSError: the disk is full
            self.say(f'no report: {exc}')

    def print_summary(self, exit_codes: dict[str, int]) -> None:
        """Print the summary table and the paths of bag and report, on stdout."""
        from .core.report import summary_rows
        from .report_cli import print_table

        summary = dict(self.summary) if self.summary else {}
        res = self.result
        if res is not None:
            summary['simulation'] = {'tracking_losses': int(res.tracking_losses),
                                     'collisions': len(res.collision_poses),
                                     'unreachable': len(res.unreachable_poses)}
            summary.setdefault('timing', {})['simulated_s'] = float(res.simulated_duration)
            summary.setdefault('points', {})['total'] = summary.get('points', {}).get(
                'total', int(res.points))
        if summary:
            print('casescan session summary:')
            print_table(summary_rows(summary))
        if res is not None:
            print(f'  result: {"success" if res.success else "FAILED"}: {res.message}; '
                  f'{res.points} points in {res.frames} frames, wall {res.wall_duration:.1f} s')
        if self.failure and (res is None or res.success):
            print(f'  result: FAILED: {self.failure.splitlines()[0]}')
        if len(self.runs) > 1:
            print('  runs (the simulator was restarted and the scan resumed):')
            for i, row in enumerate(self.runs.rows()):
                gap = f", gap {row['gap_s']:.1f} s, poses {row['rerun_poses'][0]}.." \
                      f"{row['rerun_poses'][1]} run again" if i else ''
                print(f"    run {i + 1}: from pose {row['start_index']} to "
                      f"{row['last_completed']}, {row['points']} points{gap}: {row['outcome']}")
        if self.recorder_lost is not None:
            rl = self.recorder_lost
            print(f"  recorder lost: died with exit code {rl.get('exit_code')}; bag recovered "
                  f"with {rl.get('messages_in_bag', 0)} messages "
                  f"({rl.get('clouds_in_bag', 0)} clouds); received at its last status "
                  f"{rl.get('received_at_last_status', 0)}; later data not recorded")
        print(f'  exit codes: {exit_codes}')
        print(f'bag: {self.bag}')
        programs = sorted(self.program_dir.glob('*.mod')) if self.program_dir.is_dir() else []
        if programs:
            print(f'robot program: {programs[0]} (and {self.program_dir / "plan.json"})')
        if self.report_files:
            print(f"report: {self.report_files['markdown']}")


def follow_output(log: Path) -> None:
    """Send this process's stdout and stderr (file descriptors 1 and 2) to ``log``.

    After a hang-up the terminal is gone and every write to it fails (``EIO``); the runner's
    output goes on in the file instead, so it can still stop the processes and write the
    report.
    """
    try:
        log.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    except OSError:
        fd = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)


def parser() -> argparse.ArgumentParser:
    """Command-line parser of the runner."""
    p = argparse.ArgumentParser(prog='session', description=__doc__.split('\n')[0])
    p.add_argument('--config', type=Path, default=None,
                   help='runner config YAML (default: share/casescan_bringup/config/'
                        'session.yaml)')
    p.add_argument('--out', type=Path, default=None,
                   help='session folder (default: <session.out>/<date>_<time>)')
    p.add_argument('--point-rate', type=float, default=None, help='scanner points/s')
    p.add_argument('--time-scale', type=float, default=None,
                   help='0 = as fast as possible, 1 = real time, k = k x real time')
    p.add_argument('--surfaces', choices=PLAN_SURFACE_CHOICES, default=None,
                   help='walls and faces to scan (faces, all: flange and end faces too)')
    p.add_argument('--method', choices=method_names(), default=None,
                   help='a registered planning method')
    p.add_argument('--casing', default=None, help='a casing of the config (small, paper)')
    p.add_argument('--casing-mesh', type=Path, default=None, metavar='FILE',
                   help='scan the part of this mesh (STL/OBJ/PLY, m or mm, any placement) or '
                        'YAML section list; no other casing numbers needed')
    p.add_argument('--cell', default=None, metavar='FILE',
                   help="cell file (YAML, docs/cells.md) for planner and simulator "
                        "(default: the config's cell_file; '' = the default cell)")
    p.add_argument('--start-index', type=int, default=None, help='first pose to run')
    p.add_argument('--no-report', action='store_true', help='record only, no report')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run one session; exit code 0 on success, 1 on failure, 130 when interrupted."""
    args = parser().parse_args(argv)
    try:
        config = load_config(args.config or share_dir() / 'session.yaml', {
            'point_rate': args.point_rate, 'time_scale': args.time_scale,
            'surfaces': args.surfaces, 'method': args.method, 'casing': args.casing,
            'start_index': args.start_index, 'cell_file': args.cell},
            casing_mesh=args.casing_mesh)
    except BringupError as exc:
        print(f'session: error: {exc}', file=sys.stderr)
        return EXIT_FAILED
    out = args.out or Path(config['session']['out']) / datetime.now().strftime(
        '%Y%m%d_%H%M%S')
    session = Session(config, out, report=not args.no_report)

    def on_signal(signum: int, _frame: Any) -> None:
        if signum == signal.SIGHUP:
            follow_output(session.out / 'logs' / 'session.log')
        session.interrupts += 1
        session.interrupted = session.interrupted or signal.Signals(signum).name

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    code = session.run()
    if session.interrupted:
        print(f'session: interrupted by {session.interrupted}; processes stopped, bag closed: '
              f'{session.bag}', file=sys.stderr)
    return code


if __name__ == '__main__':
    sys.exit(main())
