"""Session runner (``ros2 run casescan_bringup session``): a whole recorded scan, no launch.

Starts the recorder, the I/O node, the simulator and the planner as processes in the session
namespace with the YAML files of ``config/``, waits until they are in the graph, asks the
planner for the plan (``plan_scan``, published and latched on ``scan_plan``), arms the I/O,
runs ``execute_scan`` with a progress bar on stderr, stops the recorder first and then the
nodes, writes the report and prints the summary table. SIGINT or SIGTERM cancels the goal,
closes the bag and stops every process; the exit code is then non-zero.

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
from typing import Any, Callable, Optional, Sequence

from casescan_common.core.processes import ChildProcess
from casescan_common.core.ros_args import param_arg, ros_args
from casescan_common.executables import ExecutableNotFound, executable_path
from casescan_planner.core.kinds import SURFACE_CHOICES

from .core.sessionconf import casing_parameters, load_config, progress_line
from .errors import BringupError, SessionError, SimulatorDied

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


class Child(ChildProcess):
    """A node process of the session with its output in a log file.

    :param label: short name for messages (``recorder``, ``io``, ``sim``, ``planner``).
    :param node_name: its node name (without namespace).
    :param argv: command line.
    :param env: environment.
    :param log: log file path.
    """

    def __init__(self, label: str, node_name: str, argv: list[str], env: dict[str, str],
                 log: Path) -> None:
        """Start the process."""
        self.label = label
        self.node_name = node_name
        super().__init__(argv, env, log)


class Session:
    """One scan session: processes, ROS client side, bag and report.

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
        self.want_report = report
        self.err = log if log is not None else sys.stderr
        self.children: list[Child] = []
        self.interrupted: Optional[str] = None
        self.node: Any = None
        self.context: Any = None
        self.executor: Any = None
        self.goal_handle: Any = None
        self.result: Any = None
        self.feedback: Any = None
        self.recorder_status: dict[str, Any] = {}
        self.plan: Any = None
        self.report_files: dict[str, Path] = {}
        self.summary: dict[str, Any] = {}
        self._last_bar = 0.0
        #: One entry per execute_scan goal sent: start index, last pose seen, outcome.
        self.runs: list[dict[str, Any]] = []
        self._action_client: Any = None
        self._sim_status_wall = 0.0
        #: Set when the recorder died: what the bag lost (see :meth:`recorder_loss`).
        self.recorder_lost: Optional[dict[str, Any]] = None
        self._recorder_last: dict[str, Any] = {}

    # ---------------------------------------------------------------- helpers
    def say(self, text: str) -> None:
        """Print a message line on stderr."""
        print(f'[session] {text}', file=self.err, flush=True)

    def env(self) -> dict[str, str]:
        """Environment of the children: this one, discovery on localhost unless set."""
        env = dict(os.environ)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        env['PYTHONUNBUFFERED'] = '1'
        return env

    def _spin_until(self, predicate: Callable[[], bool], timeout: float,
                    what: str, sim_may_die: bool = False) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            self._check_alive(sim_may_die)
            if self.interrupted:
                raise SessionError(f'interrupted by {self.interrupted} while {what}')
            if time.monotonic() > end:
                raise SessionError(f'timed out after {timeout:g} s {what}')
            self.executor.spin_once(timeout_sec=0.05)

    def _pause(self, seconds: float) -> None:
        """Spin for ``seconds`` (children checked, interruptions honoured)."""
        until = time.monotonic() + seconds
        self._spin_until(lambda: time.monotonic() >= until, seconds + 1.0, 'waiting')

    def _check_alive(self, sim_may_die: bool = False) -> None:
        """Raise when a child died.

        :param sim_may_die: raise :class:`SimulatorDied` for the simulator (it is restarted
            and the goal resumed) instead of a session failure.
        :raises SimulatorDied: the simulator died and ``sim_may_die``.
        :raises SessionError: any other child died.
        """
        for child in self.children:
            if not child.running():
                if child.label == 'sim' and sim_may_die:
                    raise SimulatorDied(child.proc.returncode)
                if child.label == 'recorder' and self.recorder_lost is None:
                    self.recorder_lost = {'exit_code': child.proc.returncode,
                                          'last_status': dict(self._recorder_last)}
                    raise SessionError(
                        f'the recorder died (exit code {child.proc.returncode}) during the '
                        'session: the scan is stopped; the bag keeps what was flushed '
                        '(see "recorder lost" below)')
                raise SessionError(
                    f'{child.label} ({child.argv[0]}) exited with code {child.proc.returncode}'
                    f'; its last output:\n{child.tail()}')

    # ---------------------------------------------------------------- processes
    def start_processes(self) -> None:
        """Start recorder, io, sim and planner with their params files."""
        config_dir = share_dir()
        logs = self.out / 'logs'
        logs.mkdir(parents=True, exist_ok=True)
        casing = casing_parameters(self.config)
        recorder = [str(executable('casescan_bringup', 'recorder')), *ros_args(
            namespace=self.ns, params={'bag_path': str(self.bag),
                                       'flush_period': float(self.s['recorder']['flush_period'])})]
        self.children.append(Child('recorder', 'casescan_recorder', recorder, self.env(),
                                   logs / 'recorder.log'))
        sim_params = {'time_scale': float(self.s['time_scale']),
                      'point_rate': float(self.s['point_rate']),
                      **{f'casing.{k}': v for k, v in casing.items()}}
        extra = {'sim': sim_params}
        for key in ('io', 'sim', 'planner'):
            spec = self.s['nodes'][key]
            argv = [str(executable(spec['package'], spec['executable'])), '--ros-args',
                    '-r', f'__ns:={self.ns}']
            params_file = config_dir / spec.get('params_file', '')
            if spec.get('params_file') and params_file.is_file():
                argv += ['--params-file', str(params_file)]
            for name, value in extra.get(key, {}).items():
                argv += ['-p', param_arg(name, value)]
            self.children.append(Child(key, spec['name'], argv, self.env(),
                                       logs / f'{key}.log'))
        (self.out / 'pids.json').write_text(json.dumps({c.label: c.proc.pid
                                                        for c in self.children}))
        self.say(f'started {len(self.children)} processes in {self.ns} (logs in {logs})')

    def stop_processes(self) -> dict[str, int]:
        """Stop the recorder first (bag closed), then the nodes; return the exit codes."""
        codes: dict[str, int] = {}
        timeout = float(self.s['stop_timeout'])
        for child in self.children:  # recorder is first
            codes[child.label] = child.stop(timeout=timeout)
        return codes

    # ---------------------------------------------------------------- ROS side
    def start_ros(self) -> None:
        """Create the rclpy context and client node of the runner (no signal handlers of rclpy)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('casescan_session', namespace=self.ns,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        from std_msgs.msg import String

        def on_status(msg: Any) -> None:
            try:
                self.recorder_status = json.loads(msg.data)
                self._recorder_last = self.recorder_status
            except ValueError:
                pass
        self.node.create_subscription(String, 'recorder/status', on_status, 10)
        from casescan_msgs.msg import ScanProgress

        def on_sim_status(_msg: Any) -> None:
            self._sim_status_wall = time.time()
        self.node.create_subscription(ScanProgress, 'sim/status', on_sim_status, 10)

    def stop_ros(self) -> None:
        """Destroy the runner's node and context."""
        import rclpy

        if self.node is not None:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
            self.node = None

    def wait_for_nodes(self) -> None:
        """Wait until every child's node is in the graph.

        :raises SessionError: naming the missing node with its last output lines.
        """
        timeout = float(self.s['startup_timeout'])
        end = time.monotonic() + timeout
        pending = {f"{self.ns.rstrip('/')}/{c.node_name}": c for c in self.children}
        while pending:
            self._check_alive()
            if self.interrupted:
                raise SessionError(f'interrupted by {self.interrupted} during start-up')
            names = {(ns.rstrip('/') + '/' + n) for n, ns in
                     self.node.get_node_names_and_namespaces()}
            for fq in [k for k in pending if k in names]:
                pending.pop(fq)
            if pending and time.monotonic() > end:
                fq, child = next(iter(pending.items()))
                raise SessionError(f'node {fq} ({child.label}) did not come up within '
                                   f'{timeout:g} s; its last output:\n{child.tail()}')
            self.executor.spin_once(timeout_sec=0.1)
        self.say('all nodes are up')

    def call(self, srv_type: Any, name: str, request: Any, timeout: float) -> Any:
        """Call a service of the session; raise SessionError when absent or silent."""
        client = self.node.create_client(srv_type, name)
        try:
            self._spin_until(client.service_is_ready, timeout, f'waiting for service {name}')
            future = client.call_async(request)
            self._spin_until(future.done, timeout, f'waiting for the answer of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def make_plan(self) -> Any:
        """Ask the planner for the plan (published and latched) and return it."""
        from casescan_msgs.srv import PlanScan

        req = PlanScan.Request()
        for key, value in casing_parameters(self.config).items():
            setattr(req.casing, key, value)
        req.casing.frame_id = 'workpiece'
        for key, value in (self.config.get('scanner') or {}).items():
            setattr(req.scanner, key, float(value))
        req.scanner.point_rate = float(self.s['point_rate'])
        req.speed = float(self.s['speed'])
        req.adjust_time = float(self.s['adjust_time'])
        req.method = self.s['method']
        req.deflection_angles = [float(a) for a in self.s.get('deflection_angles') or []]
        req.deflection_margin = float(self.s.get('deflection_margin', 0.0))
        req.compensate_overlap = bool(self.s.get('compensate_overlap', True))
        req.surfaces = self.s['surfaces']
        req.publish = True
        self.say(f"planning: casing {self.s['casing']}, method {req.method}, "
                 f'surfaces {req.surfaces}')
        res = self.call(PlanScan, 'plan_scan', req, float(self.s['plan_timeout']))
        if not res.success:
            raise SessionError(f'the planner refused the plan: {res.message}')
        self.plan = res.plan
        self.say(f'plan: {len(res.plan.rings)} rings, {len(res.plan.poses)} poses, '
                 f'{res.plan.posture_count} postures, Q = {res.plan.path_length:.3f} m, '
                 f'T = {res.plan.estimated_duration:.1f} s')
        # The recorder must hold the latched plan before the scan starts.
        self._spin_until(lambda: self._received('scan_plan') >= 1, 20.0,
                         'waiting for the recorder to record scan_plan')
        return res.plan

    def _received(self, topic: str) -> int:
        got = self.recorder_status.get('received', {})
        return int(got.get(f"{self.ns.rstrip('/')}/{topic}", 0))

    def arm(self) -> None:
        """Arm the I/O module (io/arm true)."""
        from std_srvs.srv import SetBool

        res = self.call(SetBool, 'io/arm', SetBool.Request(data=True), 20.0)
        if not res.success:
            raise SessionError(f'the I/O module refused to arm: {res.message}')
        self.say('I/O armed')

    def _on_feedback(self, msg: Any) -> None:
        self.feedback = msg.feedback.progress
        if self.runs:
            run = self.runs[-1]
            pose = int(self.feedback.pose_index)
            run['pose_index'] = pose
            # moving to pose p: the segment ending at pose p - 1 is complete
            run['last_completed'] = max(int(run['start_index']), pose - 1)
            run['points'] = int(self.feedback.points)
        now = time.monotonic()
        if now - self._last_bar < 0.25:
            return
        self._last_bar = now
        p = self.feedback
        rings = len(self.plan.rings) if self.plan is not None else 0
        line = progress_line(p.progress, p.ring_index + 1, rings, p.pose_index, p.pose_count,
                             p.points, p.tracking)
        if self.err.isatty():
            print('\r' + line, end='', file=self.err, flush=True)
        else:
            print(line, file=self.err, flush=True)

    def execute(self) -> Any:
        """Run the execute_scan goal to its result; resume after a simulator death.

        When the simulator process dies mid-goal it is started again, the I/O module is reset
        and re-armed (its watchdog latched the missing heartbeat), and the goal is sent again
        with ``start_index`` = the last completed pose seen in the feedback, so the
        interrupted segment is run again from its start. At most ``session.max_restarts``
        (default 2) restarts; every run is kept in :attr:`runs` for the report.

        :returns: the result of the last run.
        :raises SessionError: on interruption, rejection or too many simulator deaths.
        """
        start = int(self.s['start_index'])
        restarts = int(self.s.get('max_restarts', 2))
        while True:
            try:
                self.result = self._execute_from(start)
                return self.result
            except SimulatorDied as died:
                run = self.runs[-1]
                run['outcome'] = f'simulator died (exit code {died.code})'
                run['ended_wall'] = time.time()
                if restarts <= 0:
                    raise SessionError(f'the simulator died (exit code {died.code}) and no '
                                       'restart is left (session.max_restarts)') from None
                restarts -= 1
                start = int(run['last_completed'])
                self.say(f"the simulator died (exit code {died.code}) at pose "
                         f"{run['pose_index']} with {run['points']} points measured in this "
                         f'run: restarting it, resuming from pose {start}')
                self.restart_sim()
                self.recover_io()

    def _execute_from(self, start: int) -> Any:
        """Send one goal from pose ``start`` and wait for its result.

        :raises SimulatorDied: when the simulator dies before the result.
        """
        from casescan_msgs.action import ExecuteScan
        from rclpy.action import ActionClient

        if self._action_client is None:
            self._action_client = ActionClient(self.node, ExecuteScan, 'execute_scan')
        client = self._action_client
        self._spin_until(lambda: client.server_is_ready(), 30.0,
                         'waiting for the execute_scan action server', sim_may_die=True)
        goal = ExecuteScan.Goal()
        goal.plan = self.plan
        goal.start_index = int(start)
        goal.time_scale = float(self.s['time_scale'])
        run: dict[str, Any] = {'start_index': int(start), 'pose_index': int(start),
                               'last_completed': int(start), 'points': 0,
                               'started_wall': time.time(), 'outcome': 'running',
                               'recorded_before': self._received('points')}
        self.runs.append(run)
        future = client.send_goal_async(goal, feedback_callback=self._on_feedback)
        self._spin_until(future.done, 30.0, 'waiting for the goal to be accepted',
                         sim_may_die=True)
        handle = future.result()
        if not handle.accepted:
            raise SessionError('the simulator rejected the execute_scan goal')
        self.goal_handle = handle
        self.say('scan started' if len(self.runs) == 1 else f'scan resumed from pose {start}')
        result_future = handle.get_result_async()
        stopped_since: Optional[float] = None
        fault_timeout = float(self.s.get('fault_timeout', 30.0))
        while not result_future.done():
            self._check_alive(sim_may_die=True)
            stopped_since = self._watch_protective_stop(stopped_since, fault_timeout)
            if self.interrupted:
                self.say(f'{self.interrupted}: cancelling the scan')
                cancel = handle.cancel_goal_async()
                end = time.monotonic() + 10.0
                while not (result_future.done() or time.monotonic() > end):
                    self.executor.spin_once(timeout_sec=0.05)
                raise SessionError(f'interrupted by {self.interrupted}; scan cancelled'
                                   + ('' if cancel.done() else ' (no cancel answer)'))
            self.executor.spin_once(timeout_sec=0.05)
        if self.err.isatty():
            print(file=self.err)
        result = result_future.result().result
        run.update(outcome=('completed: ' if result.success else 'failed: ') + result.message,
                   points=int(result.points), frames=int(result.frames),
                   last_completed=int(result.last_completed_index), ended_wall=time.time())
        return result

    def _watch_protective_stop(self, since: Optional[float], timeout: float
                               ) -> Optional[float]:
        """Tell the operator about a protective stop; give up when it lasts too long.

        The robot halts while the I/O module is faulted and goes on once an operator resets it
        (``io/reset``); the runner never resets a fault by itself.

        :param since: monotonic time the current stop was first seen, or None.
        :param timeout: s a stop may last before the session fails (``session.fault_timeout``).
        :returns: the updated ``since``.
        :raises SessionError: when the stop lasts longer than ``timeout``.
        """
        from casescan_msgs.msg import ScanProgress

        p = self.feedback
        if p is None or p.state != ScanProgress.STATE_PROTECTIVE_STOP:
            if since is not None:
                self.say('protective stop cleared: the scan goes on')
            return None
        now = time.monotonic()
        if since is None:
            self.say(f'protective stop: {p.message}; reset the I/O module (io/reset) within '
                     f'{timeout:.0f} s to go on')
            return now
        if now - since > timeout:
            raise SessionError(f'protective stop for more than {timeout:.0f} s '
                               f'(session.fault_timeout): {p.message}')
        return since

    def restart_sim(self) -> None:
        """Start the simulator again (same command line, a new log) and wait until it is up.

        Its node name may linger in the graph after the death, so "up" is the first
        ``sim/status`` message received after the restart. Then it waits (bounded by
        ``session.startup_timeout``; a warning, not an error) until the recorder's
        ``points`` subscription has matched the new simulator, i.e. its publisher count
        (``recorder/status``) rose above the lowest value seen since the death (the dead
        simulator's publisher lingers until its DDS lease runs out): a cloud published
        before that match would reach other subscribers but not the bag.
        """
        index = next(i for i, c in enumerate(self.children) if c.label == 'sim')
        old = self.children[index]
        lowest = [self._points_publishers()]
        old.stop(timeout=1.0)
        log = old.log.with_name(f'sim.restart{len(self.runs)}.log')
        since = time.time()
        self.children[index] = Child('sim', old.node_name, old.argv, self.env(), log)
        (self.out / 'pids.json').write_text(json.dumps({c.label: c.proc.pid
                                                        for c in self.children}))
        self._spin_until(lambda: self._sim_status_wall > since,
                         float(self.s['startup_timeout']), 'waiting for the restarted simulator')
        self.say(f'simulator restarted (pid {self.children[index].proc.pid}, log {log})')

        def recorder_matched() -> bool:
            count = self._points_publishers()
            if count is None or lowest[0] is None:
                lowest[0] = count
                return count is None and time.time() - since > 2.0   # no counts reported
            lowest[0] = min(lowest[0], count)
            return count > lowest[0]
        try:
            self._spin_until(recorder_matched, float(self.s['startup_timeout']),
                             'waiting for the recorder to match the restarted simulator')
        except SessionError as exc:
            if self.interrupted or not str(exc).startswith('timed out'):
                raise
            self.say(f'warning: {exc}; resuming anyway')

    def _points_publishers(self) -> Optional[int]:
        """Return how many publishers the recorder's ``points`` subscription matched (or None)."""
        pubs = self.recorder_status.get('publishers') or {}
        counts = [int(v) for k, v in pubs.items() if k.rstrip('/').split('/')[-1] == 'points']
        return counts[0] if counts else None

    def recover_io(self) -> None:
        """Reset the I/O fault latched while the simulator was gone and arm again (bounded)."""
        from std_srvs.srv import SetBool, Trigger

        for name, srv, req in (('io/reset', Trigger, Trigger.Request()),
                               ('io/arm', SetBool, SetBool.Request(data=True))):
            end = time.monotonic() + 20.0
            while True:
                res = self.call(srv, name, req, 20.0)
                if res.success:
                    break
                if time.monotonic() > end:
                    raise SessionError(f'{name} refused after the simulator restart: '
                                       f'{res.message}')
                self._pause(0.2)
        self.say('I/O reset and armed again')

    def drain(self) -> None:
        """Wait until the recorder has received every point cloud the simulator published."""
        frames = int(getattr(self.result, 'frames', 0)) if self.result is not None else 0
        if self.runs:  # a resumed scan: the clouds of the earlier runs are already in
            frames += int(self.runs[-1].get('recorded_before', 0))
        end = time.monotonic() + float(self.s['drain_timeout'])
        while time.monotonic() < end and not self.interrupted:
            self.executor.spin_once(timeout_sec=0.1)
            st = self.recorder_status
            if self._received('points') >= frames and st.get('queue_depth', 1) == 0:
                return
        self.say(f"warning: the recorder received {self._received('points')} of {frames} "
                 'point clouds before it was stopped')

    # ---------------------------------------------------------------- whole session
    def run(self) -> int:
        """Run the session; return the exit code."""
        self.out.mkdir(parents=True, exist_ok=True)
        code = 0
        failure: Optional[str] = None
        try:
            self.start_ros()
            self.start_processes()
            self.wait_for_nodes()
            self.make_plan()
            self.arm()
            result = self.execute()
            if not result.success:
                failure = f'the scan failed: {result.message}'
            self.drain()
        except BringupError as exc:
            failure = str(exc)
        finally:
            try:
                exit_codes = self.stop_processes()
            finally:
                self.stop_ros()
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
        if self.recorder_lost is not None:
            self.recorder_loss()
        self.write_session_file()
        self.write_report()
        self.print_summary(exit_codes)
        return code

    def run_rows(self) -> list[dict[str, Any]]:
        """Return the goal runs with the gaps between them (for the report and the summary).

        :returns: one dict per run: start index, last completed pose, points, outcome, and
            for a resumed run the gap (wall seconds without a running goal) and the poses run
            again (from the resume index to the pose the interrupted run had reached).
        """
        rows = []
        for i, run in enumerate(self.runs):
            row = {k: run.get(k) for k in ('start_index', 'last_completed', 'pose_index',
                                           'points', 'frames', 'outcome')}
            if i:
                prev = self.runs[i - 1]
                row['gap_s'] = round(float(run['started_wall'])
                                     - float(prev.get('ended_wall', run['started_wall'])), 3)
                row['rerun_poses'] = [int(run['start_index']), int(prev['pose_index'])]
            rows.append(row)
        return rows

    def write_session_file(self) -> None:
        """Write ``session.json``: the runs, the gaps, and what the recorder lost."""
        data = {'runs': self.run_rows(), 'recorder_lost': self.recorder_lost}
        try:
            (self.out / 'session.json').write_text(json.dumps(data, indent=2))
        except OSError as exc:
            self.say(f'cannot write session.json: {exc}')

    def recorder_loss(self) -> None:
        """Recover the bag of a recorder that died and say what the bag lost.

        Compares the recovered bag with the recorder's last status (what it had received and
        written) and with the simulator's feedback (points measured by the end).
        """
        from .core.bag import ensure_readable

        lost = self.recorder_lost or {}
        last = lost.get('last_status') or {}
        try:
            recovery = ensure_readable(self.bag)
        except BringupError as exc:
            self.say(f'recorder lost: the bag cannot be recovered: {exc}')
            lost['recovered'] = False
            return
        counts = recovery.message_counts if recovery is not None else {}
        received = {k: int(v) for k, v in (last.get('received') or {}).items()}
        in_bag = sum(counts.values())
        points_topic = f"{self.ns.rstrip('/')}/points"
        measured = int(self.feedback.points) if self.feedback is not None else 0
        lost.update(recovered=recovery is not None, messages_in_bag=in_bag,
                    messages_in_bag_by_topic=counts,
                    received_at_last_status=sum(received.values()),
                    written_at_last_status=sum(int(v) for v in
                                               (last.get('written') or {}).values()),
                    clouds_in_bag=int(counts.get(points_topic, 0)),
                    clouds_received_at_last_status=received.get(points_topic, 0),
                    points_measured_by_the_simulator=measured,
                    truncated_bytes=recovery.lost_bytes if recovery is not None else 0)
        self.say(f"recorder lost: it died (exit code {lost.get('exit_code')}); the bag was "
                 f"recovered up to its last flushed chunk: {in_bag} messages kept "
                 f"({lost['clouds_in_bag']} point clouds); at its last status it had received "
                 f"{lost['received_at_last_status']} messages "
                 f"({lost['clouds_received_at_last_status']} clouds) and written "
                 f"{lost['written_at_last_status']}; everything published after its death is "
                 f'not in the bag (the simulator had measured {measured} points by the end); '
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
                tolerance=float(r['tolerance']), cell=float(r['cell']))
            self.summary = report.summary
        except BringupError as exc:
            self.say(f'no report: {exc}')
            return
        if len(self.runs) > 1 or self.recorder_lost is not None:
            self._add_runs_to_report()

    def _add_runs_to_report(self) -> None:
        """Add the runs (gaps, resumed parts) and the recorder loss to the written report."""
        self.summary['session_runs'] = self.run_rows()
        if self.recorder_lost is not None:
            self.summary['recorder_lost'] = self.recorder_lost
        lines = ['', '## Session runs', '',
                 '| run | from pose | last completed pose | points | gap before, s | poses run '
                 'again | outcome |', '|---|---|---|---|---|---|---|']
        for i, row in enumerate(self.summary['session_runs']):
            again = row.get('rerun_poses')
            lines.append(f"| {i + 1} | {row['start_index']} | {row['last_completed']} | "
                         f"{row['points']} | {row.get('gap_s', '')} | "
                         f"{'' if not again else f'{again[0]}..{again[1]}'} | "
                         f"{row['outcome']} |")
        if self.recorder_lost is not None:
            lines += ['', f"Recorder died (exit code {self.recorder_lost.get('exit_code')}): "
                      f"the bag keeps {self.recorder_lost.get('messages_in_bag')} messages up "
                      'to its last flushed chunk; later messages are lost.']
        try:
            md = self.report_files.get('markdown')
            if md is not None:
                Path(md).write_text(Path(md).read_text() + '\n'.join(lines) + '\n')
            js = self.report_files.get('summary')
            if js is not None:
                Path(js).write_text(json.dumps(self.summary, indent=2, default=str))
        except OSError as exc:
            self.say(f'cannot add the runs to the report: {exc}')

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
        if len(self.runs) > 1:
            print('  runs (the simulator was restarted and the scan resumed):')
            for i, row in enumerate(self.run_rows()):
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
        if self.report_files:
            print(f"report: {self.report_files['markdown']}")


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
    p.add_argument('--surfaces', choices=SURFACE_CHOICES, default=None)
    p.add_argument('--method', choices=('paper', 'model', 'optimized'), default=None)
    p.add_argument('--casing', default=None, help='a casing of the config (small, paper)')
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
            'start_index': args.start_index})
    except BringupError as exc:
        print(f'session: error: {exc}', file=sys.stderr)
        return EXIT_FAILED
    out = args.out or Path(config['session']['out']) / datetime.now().strftime(
        '%Y%m%d_%H%M%S')
    session = Session(config, out, report=not args.no_report)

    def on_signal(signum: int, _frame: Any) -> None:
        session.interrupted = signal.Signals(signum).name

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    code = session.run()
    if session.interrupted:
        print(f'session: interrupted by {session.interrupted}; processes stopped, bag closed: '
              f'{session.bag}', file=sys.stderr)
    return code


if __name__ == '__main__':
    sys.exit(main())
