"""Resume after a simulator death: restart it, wait until the graph is whole again, go on.

When the simulator process dies mid-goal, it is started again (same command line, a new
log), the runner waits for its first ``sim/status`` and for the recorder to match its new
``points`` publisher, resets and re-arms the I/O module (its watchdog latched the missing
heartbeat), and sends the goal again from the last completed pose, so the interrupted
segment is run again from its start. At most ``max_restarts`` times.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Optional

from .core.session_runs import RunLog
from .core.supervisor import Supervisor
from .errors import SessionError, SimulatorDied
from .goal import GoalRunner
from .session_client import SessionClient


class Resumer:
    """Brings a dead simulator back into the session.

    :param supervisor: the session's processes (the simulator is labelled ``sim``).
    :param client: the session's client node.
    :param runs: the run log (names the restart log files).
    :param startup_timeout: s for the restarted simulator to come up (and, as a warning
        only, for the recorder to match it).
    :param interrupted: the name of the signal that interrupted the runner, or None.
    :param say: prints a message line.
    """

    def __init__(self, supervisor: Supervisor, client: SessionClient, runs: RunLog,
                 startup_timeout: float, interrupted: Callable[[], Optional[str]],
                 say: Callable[[str], None]) -> None:
        """Prepare."""
        self.supervisor = supervisor
        self.client = client
        self.runs = runs
        self.startup_timeout = float(startup_timeout)
        self.interrupted = interrupted
        self.say = say

    def restart_sim(self) -> None:
        """Start the simulator again and wait until it is up and recorded.

        Its node name may linger in the graph after the death, so "up" is the first
        ``sim/status`` message received after the restart. Then it waits (bounded by
        ``startup_timeout``; a warning, not an error) until the recorder's ``points``
        subscription has matched the new simulator, i.e. its publisher count
        (``recorder/status``) rose above the lowest value seen since the death (the dead
        simulator's publisher lingers until its DDS lease runs out): a cloud published
        before that match would reach other subscribers but not the bag.
        """
        lowest = [self.client.points_publishers()]
        since = time.time()
        child = self.supervisor.restart('sim', f'sim.restart{len(self.runs)}.log')
        self.client.spin_until(lambda: self.client.sim_status_wall > since,
                               self.startup_timeout, 'waiting for the restarted simulator')
        self.say(f'simulator restarted (pid {child.pid}, log {child.log})')

        def recorder_matched() -> bool:
            count = self.client.points_publishers()
            if count is None or lowest[0] is None:
                lowest[0] = count
                return count is None and time.time() - since > 2.0   # no counts reported
            lowest[0] = min(lowest[0], count)
            return count > lowest[0]
        try:
            self.client.spin_until(recorder_matched, self.startup_timeout,
                                   'waiting for the recorder to match the restarted simulator')
        except SessionError as exc:
            if self.interrupted() or not str(exc).startswith('timed out'):
                raise
            self.say(f'warning: {exc}; resuming anyway')

    def recover_io(self) -> None:
        """Reset the I/O fault latched while the simulator was gone and arm again (bounded).

        Once the I/O module sees the restarted simulator's heartbeat (``startup_timeout``).
        """
        self.client.reset_and_arm(self.startup_timeout, 20.0)
        self.say('I/O reset and armed again')


def execute_with_resume(goals: GoalRunner, resumer: Resumer, runs: RunLog, plan: Any,
                        start: int, max_restarts: int, say: Callable[[str], None]) -> Any:
    """Run the plan's goal from ``start`` to its result, resuming after simulator deaths.

    Every run is kept in ``runs`` (for ``session.json`` and the report).

    :returns: the result of the last run.
    :raises SessionError: on interruption, rejection or more than ``max_restarts`` deaths.
    """
    restarts = int(max_restarts)
    while True:
        try:
            return goals.run(plan, start)
        except SimulatorDied as died:
            start = runs.died(died.code)
            if restarts <= 0:
                raise SessionError(f'the simulator died (exit code {died.code}) and no '
                                   'restart is left (session.max_restarts)') from None
            restarts -= 1
            run = runs.last or {}
            say(f"the simulator died (exit code {died.code}) at pose {run.get('pose_index')} "
                f"with {run.get('points')} points measured in this run: restarting it, "
                f'resuming from pose {start}')
            resumer.restart_sim()
            resumer.recover_io()
