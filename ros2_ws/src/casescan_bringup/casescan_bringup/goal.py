"""One ``execute_scan`` goal of a session: send it, show its progress, watch it, cancel it.

The goal runs from a start pose to its result. Its feedback updates the current run of the
:class:`~casescan_bringup.core.session_runs.RunLog` and the progress bar on stderr; a
protective stop (the I/O module faulted) is reported and fails the session when it lasts
longer than ``fault_timeout``; an interruption of the runner cancels the goal.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Optional, TextIO

from .core.session_runs import RunLog
from .core.sessionconf import progress_line
from .errors import SessionError, SimulatorDied
from .session_client import SessionClient


class GoalRunner:
    """Runs ``execute_scan`` goals of one session.

    :param client: the session's client node.
    :param runs: the run log (one run is added per goal).
    :param alive: raises when a child died (:class:`~casescan_bringup.errors.SimulatorDied`
        for the simulator: the caller resumes).
    :param interrupted: the name of the signal that interrupted the runner, or None.
    :param say: prints a message line.
    :param err: stream of the progress bar.
    :param time_scale: the goal's time scale.
    :param fault_timeout: s a protective stop may last before the session fails.
    """

    def __init__(self, client: SessionClient, runs: RunLog, alive: Callable[[], None],
                 interrupted: Callable[[], Optional[str]], say: Callable[[str], None],
                 err: TextIO, time_scale: float, fault_timeout: float) -> None:
        """Prepare; goals are sent by :meth:`run`."""
        self.client = client
        self.runs = runs
        self.alive = alive
        self.interrupted = interrupted
        self.say = say
        self.err = err
        self.time_scale = float(time_scale)
        self.fault_timeout = float(fault_timeout)
        #: The latest feedback progress (casescan_msgs/ScanProgress), or None.
        self.feedback: Any = None
        self._rings = 0
        self._last_bar = 0.0
        #: The goal being run: its handle and result future (None between goals).
        self._running: Optional[tuple[Any, Any]] = None

    def _check(self, what: str) -> None:
        self.alive()
        name = self.interrupted()
        if name:
            raise SessionError(f'interrupted by {name} while {what}')

    def run(self, plan: Any, start: int) -> Any:
        """Send one goal from pose ``start`` and wait for its result.

        :returns: the goal's result (ExecuteScan.Result).
        :raises SimulatorDied: when the simulator dies before the result (from ``alive``).
        :raises SessionError: on rejection, interruption (goal cancelled) or a protective
            stop longer than ``fault_timeout``.
        """
        from casescan_msgs.action import ExecuteScan

        client = self.client.action_client()
        self.client.spin_until(lambda: client.server_is_ready(), 30.0,
                               'waiting for the execute_scan action server', self._check)
        goal = ExecuteScan.Goal()
        goal.plan = plan
        goal.start_index = int(start)
        goal.time_scale = self.time_scale
        self._rings = len(plan.rings) if plan is not None else 0
        self.runs.start(start, self.client.received('points'))
        future = client.send_goal_async(goal, feedback_callback=self._on_feedback)
        self.client.spin_until(future.done, 30.0, 'waiting for the goal to be accepted',
                               self._check)
        handle = future.result()
        if not handle.accepted:
            raise SessionError('the simulator rejected the execute_scan goal')
        self.say('scan started' if len(self.runs) == 1 else f'scan resumed from pose {start}')
        result_future = handle.get_result_async()
        self._running = (handle, result_future)
        stopped_since: Optional[float] = None
        while not result_future.done():
            try:
                self.alive()
            except SimulatorDied:
                self._running = None  # its goal died with it
                raise
            stopped_since = self._watch_protective_stop(stopped_since)
            name = self.interrupted()
            if name:
                answered = self.cancel(f'{name}: cancelling the scan')
                raise SessionError(f'interrupted by {name}; scan cancelled'
                                   + ('' if answered else ' (no cancel answer)'))
            self.client.spin_once(0.05)
        if self.err.isatty():
            print(file=self.err)
        self._running = None
        result = result_future.result().result
        self._finished(result)
        return result

    def _finished(self, result: Any) -> None:
        self.runs.finished(result.success, result.message, result.points, result.frames,
                           result.last_completed_index)

    def cancel(self, why: str, timeout: float = 10.0) -> bool:
        """Cancel the goal being run, if any, and wait (bounded) for its result.

        The simulator stops publishing when it ends the goal; the cancelled result, recorded
        in the run log, says how many clouds it published (what the recorder must hold).

        :param why: said on stderr.
        :param timeout: s to wait for the result.
        :returns: whether the goal ended (or none was running); False without an answer.
        """
        if self._running is None:
            return True
        handle, result_future = self._running
        self._running = None
        if result_future.done():
            self._finished(result_future.result().result)
            return True
        self.say(why)
        handle.cancel_goal_async()
        end = time.monotonic() + timeout
        while not (result_future.done() or time.monotonic() > end):
            self.client.spin_once(0.05)
        if not result_future.done():
            return False
        self._finished(result_future.result().result)
        return True

    def _on_feedback(self, msg: Any) -> None:
        p = self.feedback = msg.feedback.progress
        self.runs.progress(p.pose_index, p.points)
        now = time.monotonic()
        if now - self._last_bar < 0.25:
            return
        self._last_bar = now
        line = progress_line(p.progress, p.ring_index + 1, self._rings, p.pose_index,
                             p.pose_count, p.points, p.tracking)
        try:
            if self.err.isatty():
                print('\r' + line, end='', file=self.err, flush=True)
            else:
                print(line, file=self.err, flush=True)
        except OSError:  # the terminal hung up (the runner moves its output to a file)
            pass

    def _watch_protective_stop(self, since: Optional[float]) -> Optional[float]:
        """Tell the operator about a protective stop; give up when it lasts too long.

        The robot halts while the I/O module is faulted and goes on once an operator resets it
        (``io/reset``); the runner never resets a fault by itself.

        :param since: monotonic time the current stop was first seen, or None.
        :returns: the updated ``since``.
        :raises SessionError: when the stop lasts longer than ``fault_timeout``.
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
                     f'{self.fault_timeout:.0f} s to go on')
            return now
        if now - since > self.fault_timeout:
            raise SessionError(f'protective stop for more than {self.fault_timeout:.0f} s '
                               f'(session.fault_timeout): {p.message}')
        return since
