"""The session runner's ROS side: its client node, the services it calls, the goal it sends.

One rclpy context and node (``casescan_session`` in the session namespace) without rclpy's
signal handlers (the runner handles SIGINT/SIGTERM itself). It follows ``recorder/status``
(what the recorder received, its queue, the publishers it matched), ``sim/status`` (the
simulator is alive) and ``io/state`` (whether the I/O module sees the robot heartbeat).
Every wait spins the node and calls a *check* first, which raises when the session must
stop waiting (a child died, the runner was interrupted).
"""
from __future__ import annotations

import json
import time
from typing import Any, Callable, Optional

from .errors import SessionError

#: Shortest wait for a service to appear and answer one request, s.
ANSWER_TIMEOUT = 10.0
#: A check run before every spin of a wait, given what is waited for; it raises to end the
#: wait (e.g. ``SessionError('interrupted by SIGINT while <what>')``).
Check = Callable[[str], None]


class SessionClient:
    """Client node of a session.

    :param namespace: the session namespace (absolute).
    :param check: the default check of every wait.
    """

    def __init__(self, namespace: str, check: Check) -> None:
        """Prepare (nothing is created until :meth:`start`)."""
        self.ns = namespace.rstrip('/') or '/'
        self.check = check
        self.node: Any = None
        self.context: Any = None
        self.executor: Any = None
        #: The latest ``recorder/status`` (JSON decoded).
        self.recorder_status: dict[str, Any] = {}
        #: Wall time (``time.time()``) of the latest ``sim/status``.
        self.sim_status_wall = 0.0
        #: The latest ``io/state`` (None before the first).
        self.io_state: Any = None
        self._action_client: Any = None

    # ---------------------------------------------------------------- life cycle
    def start(self) -> None:
        """Create the rclpy context and client node (no signal handlers of rclpy)."""
        import rclpy
        from casescan_msgs.msg import IoState, ScanProgress
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String

        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('casescan_session', namespace=self.ns,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

        def on_status(msg: Any) -> None:
            try:
                self.recorder_status = json.loads(msg.data)
            except ValueError:
                pass

        def on_sim_status(_msg: Any) -> None:
            self.sim_status_wall = time.time()

        def on_io_state(msg: Any) -> None:
            self.io_state = msg
        self.node.create_subscription(String, 'recorder/status', on_status, 10)
        self.node.create_subscription(ScanProgress, 'sim/status', on_sim_status, 10)
        self.node.create_subscription(IoState, 'io/state', on_io_state, 10)

    def stop(self) -> None:
        """Destroy the client node and its context."""
        import rclpy

        if self.node is not None:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
            self.node = None

    # ---------------------------------------------------------------- waiting
    def spin_once(self, timeout: float = 0.05) -> None:
        """Process at most one callback, waiting up to ``timeout`` s."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_until(self, predicate: Callable[[], bool], timeout: float, what: str,
                   check: Optional[Check] = None) -> None:
        """Spin until ``predicate()`` holds.

        :param what: what is waited for (in the timeout message: ``timed out after N s
            <what>``).
        :param check: run before every spin (default: the client's check).
        :raises SessionError: on timeout; whatever the check raises.
        """
        check = check or self.check
        end = time.monotonic() + timeout
        while not predicate():
            check(what)
            if time.monotonic() > end:
                raise SessionError(f'timed out after {timeout:g} s {what}')
            self.spin_once(0.05)

    def pause(self, seconds: float) -> None:
        """Spin for ``seconds`` (the check runs throughout)."""
        until = time.monotonic() + seconds
        self.spin_until(lambda: time.monotonic() >= until, seconds + 1.0, 'waiting')

    # ---------------------------------------------------------------- the graph
    def node_names(self) -> set[str]:
        """Fully qualified names of the nodes in the graph."""
        return {(ns.rstrip('/') + '/' + n) for n, ns in
                self.node.get_node_names_and_namespaces()}

    def resolve(self, topic: str) -> str:
        """Return the absolute name of a topic relative to the session namespace."""
        return f"{self.ns.rstrip('/')}/{topic}"

    def received(self, topic: str) -> int:
        """Messages of ``topic`` (relative) the recorder received, by its last status."""
        return int(self.recorder_status.get('received', {}).get(self.resolve(topic), 0))

    def points_publishers(self) -> Optional[int]:
        """Return how many publishers the recorder's ``points`` subscription matched (or None)."""
        pubs = self.recorder_status.get('publishers') or {}
        counts = [int(v) for k, v in pubs.items() if k.rstrip('/').split('/')[-1] == 'points']
        return counts[0] if counts else None

    # ---------------------------------------------------------------- services, action
    def call(self, srv_type: Any, name: str, request: Any, timeout: float) -> Any:
        """Call a service of the session and return the response.

        :raises SessionError: when it does not appear or answer within ``timeout`` s.
        """
        client = self.node.create_client(srv_type, name)
        try:
            self.spin_until(client.service_is_ready, timeout, f'waiting for service {name}')
            future = client.call_async(request)
            self.spin_until(future.done, timeout, f'waiting for the answer of {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def plan(self, request: Any, timeout: float) -> Any:
        """Call ``plan_scan`` and return the plan.

        :raises SessionError: when the planner refuses (with its message) or is silent.
        """
        from casescan_msgs.srv import PlanScan

        res = self.call(PlanScan, 'plan_scan', request, timeout)
        if not res.success:
            raise SessionError(f'the planner refused the plan: {res.message}')
        return res.plan

    def call_until_accepted(self, srv_type: Any, name: str, request: Any,
                            retry_for: float) -> Any:
        """Call a ``success``/``message`` service again while it refuses, up to ``retry_for`` s.

        A refusal whose cause goes away by itself (the I/O module has not seen the robot's
        first heartbeat yet, a fault's cause is still clearing) is retried every 0.2 s.

        :param retry_for: s of retries (0: one call); each call may take
            :data:`ANSWER_TIMEOUT` s or ``retry_for`` s, whichever is longer.
        :returns: the accepting response.
        :raises SessionError: when it still refuses after ``retry_for`` s (with its message).
        """
        end = time.monotonic() + retry_for
        while True:
            res = self.call(srv_type, name, request, max(retry_for, ANSWER_TIMEOUT))
            if res.success:
                return res
            if time.monotonic() > end:
                raise SessionError(f'{name} refused for {retry_for:g} s: {res.message}')
            self.pause(0.2)

    def wait_for_heartbeat(self, timeout: float) -> None:
        """Wait until the I/O module sees the robot heartbeat (``io/state`` robot_heartbeat_ok).

        The simulator is in the graph before the I/O module has received its first heartbeat
        (discovery of its publishers, a loaded machine): arming before that is refused.

        :param timeout: longest wait, s.
        :raises SessionError: after ``timeout`` s, with the latest ``io/state`` in words.
        """
        def seen() -> bool:
            return self.io_state is not None and bool(self.io_state.robot_heartbeat_ok)
        try:
            self.spin_until(seen, timeout, 'waiting for the I/O module to see the robot '
                            'heartbeat (io/state robot_heartbeat_ok)')
        except SessionError as exc:
            st = self.io_state
            latest = ('no io/state received' if st is None else
                      f'latest io/state {st.state_name}, fault {st.fault_cause or "none"!r}')
            raise SessionError(f'{exc} ({latest}); see the simulator\'s log') from None

    def arm(self, wait_for: float = 60.0, retry_for: float = 20.0) -> None:
        """Arm the I/O module (``io/arm`` true) once it sees the robot heartbeat.

        :param wait_for: longest wait for the heartbeat (:meth:`wait_for_heartbeat`), s.
        :param retry_for: s the request is retried while refused for a cause that goes
            away by itself (the robot lifting its protective stop).
        :raises SessionError: when no heartbeat arrives or the module still refuses.
        """
        from std_srvs.srv import SetBool

        self.wait_for_heartbeat(wait_for)
        try:
            self.call_until_accepted(SetBool, 'io/arm', SetBool.Request(data=True), retry_for)
        except SessionError as exc:
            raise SessionError(f'the I/O module refused to arm: {exc}') from None

    def reset_and_arm(self, wait_for: float = 60.0, retry_for: float = 20.0) -> None:
        """Reset the I/O module's latched fault (``io/reset``), then arm it.

        Both once the module sees the robot heartbeat again (a restarted simulator).

        :param wait_for: longest wait for the heartbeat (:meth:`wait_for_heartbeat`), s.
        :param retry_for: s each of the two calls is retried while refused.
        :raises SessionError: when no heartbeat arrives or a call is still refused.
        """
        from std_srvs.srv import SetBool, Trigger

        try:
            self.wait_for_heartbeat(wait_for)
        except SessionError as exc:
            raise SessionError(f'after the simulator restart: {exc}') from None
        for name, srv, req in (('io/reset', Trigger, Trigger.Request()),
                               ('io/arm', SetBool, SetBool.Request(data=True))):
            try:
                self.call_until_accepted(srv, name, req, retry_for)
            except SessionError as exc:
                raise SessionError(f'after the simulator restart: {exc}') from None

    def action_client(self) -> Any:
        """Return the ``execute_scan`` action client (created once)."""
        if self._action_client is None:
            from casescan_msgs.action import ExecuteScan
            from rclpy.action import ActionClient

            self._action_client = ActionClient(self.node, ExecuteScan, 'execute_scan')
        return self._action_client
