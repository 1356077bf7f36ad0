"""Faults mid-scan: tracker occluded, door opened, robot heartbeat lost, scanner trigger stuck.

Each test runs the I/O node, the simulator (trigger from the I/O node, real time) and the
recorder, arms the I/O, runs a short hand-made plan (two scan segments the robot reaches),
injects the fault while points are being measured, holds it, clears it, and checks:

- the documented state (docs/io.md) in ``io/state`` and in the action feedback;
- no point cloud is recorded while the fault lasts: the receive (log) times of ``points`` in
  the bag are compared with the fault interval taken from the bag's own ``io/state`` and
  ``io/scanner/trigger`` records (one clock, the recorder's);
- the scan finishes once the fault is cleared, and the bag holds every cloud published.

How each fault is made (the simulator has no obstacle service): tracker occlusion by
publishing ``io/tracker/tracking`` false (the simulator only publishes that topic on change;
the test repeats its level while the occlusion lasts); door by ``io/set_safety`` false;
heartbeat loss by ``io/inject_fault`` kind ``heartbeat`` (an injected fault is cleared like a
real one: the reset checks the real heartbeat); stuck trigger by ``trigger_feedback:=true``
and ``io/scanner/trigger_feedback`` held high after the trigger fell.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Callable, Optional

import pytest

import support.reliability as rh
from support.reliability import no_stray_processes  # noqa: F401

TABLE = rh.CaseTable('faults')
_print_table = rh.table_fixture(TABLE)

HOLD_S = 1.0          # how long each fault is held (wall time)
SLACK_S = 0.1         # clouds already in flight when the trigger falls (a few frames)


class FaultRun:
    """I/O node + simulator + recorder in a namespace of their own, and the test's clients.

    :param ros: the test node.
    :param ns: namespace.
    :param bag: bag directory.
    :param io_params: extra io node parameters.
    """

    def __init__(self, ros: rh.RosTestNode, ns: str, bag: Path,
                 io_params: Optional[dict] = None) -> None:
        """Start the three processes and wait for them."""
        from casescan_msgs.msg import IoState
        from casescan_msgs.srv import InjectFault
        from std_msgs.msg import Bool, String
        from std_srvs.srv import SetBool, Trigger

        self.ros, self.ns, self.bag = ros, ns, bag
        self.nodes = rh.NodeSet()
        self.nodes.start('recorder', 'recorder', namespace=ns,
                         params={'bag_path': str(bag), 'status_period': 0.2,
                                 'flush_period': 0.2})
        # the simulated controller's heartbeat shares a loaded 2-core machine with the
        # simulator (stalls up to about 1 s seen, see io.yaml): the session's 5 s watchdog
        self.nodes.start('io', 'io', namespace=ns,
                         params={'heartbeat_timeout': 5.0, **(io_params or {})})
        self.nodes.start('sim', 'sim', namespace=ns,
                         params={'trigger_source': 'io', 'time_scale': 1.0,
                                 'point_rate': 20000.0, 'seed': 3})
        rh.wait_nodes(ros, [rh.node_fqn(k, ns) for k in ('recorder', 'io', 'sim')],
                      list(self.nodes.procs.values()), 60.0)
        node = ros.node
        self.states: list[tuple[float, Any]] = []
        self.recorder: dict = {}
        node.create_subscription(IoState, f'{ns}/io/state',
                                 lambda m: self.states.append((time.time(), m)), 100)
        node.create_subscription(String, f'{ns}/recorder/status', self._on_status, 10)
        self.arm_client = node.create_client(SetBool, f'{ns}/io/arm')
        self.reset_client = node.create_client(Trigger, f'{ns}/io/reset')
        self.safety_client = node.create_client(SetBool, f'{ns}/io/set_safety')
        self.inject_client = node.create_client(InjectFault, f'{ns}/io/inject_fault')
        self.pubs = {name: node.create_publisher(Bool, f'{ns}/{name}', 10) for name in
                     ('io/tracker/tracking', 'io/scanner/trigger_feedback')}
        self.feedback: list[tuple[float, Any]] = []

    def _on_status(self, msg: Any) -> None:
        self.recorder = json.loads(msg.data)

    @property
    def state(self) -> Any:
        """The latest io/state."""
        return self.states[-1][1] if self.states else None

    def wait_state(self, test: Callable[[Any], bool], timeout: float, what: str) -> None:
        """Wait (bounded) until the latest io/state passes ``test``."""
        rh.wait_for(self.ros, lambda: self.state is not None and test(self.state), timeout,
                    f'io/state: {what} (last: {self.describe()})')

    def describe(self) -> str:
        """The latest io/state in words."""
        st = self.state
        return 'none' if st is None else f'{st.state_name} fault={st.fault} {st.fault_cause!r}'

    def arm(self) -> None:
        """Arm once the robot heartbeat is seen."""
        from std_srvs.srv import SetBool

        self.wait_state(lambda s: s.robot_heartbeat_ok, 20.0, 'heartbeat ok')
        # After a reset the robot lifts its protective stop once it sees the module leave
        # FAULT (contract item 6): an operator retries arming until then (bounded).
        end = time.monotonic() + 10.0
        while True:
            res = self.ros.call(self.arm_client, SetBool.Request(data=True), 10.0)
            if res.success or time.monotonic() > end:
                break
            self.ros.spin_for(0.1)
        assert res.success, f'{res.message}; io/state: {self.describe()}, protective stop ' \
            f'input {self.state.robot_protective_stop}'

    def reset_and_arm(self) -> None:
        """Reset the latched fault (bounded retries while the cause clears) and re-arm."""
        from std_srvs.srv import Trigger

        end = time.monotonic() + 10.0
        while True:
            res = self.ros.call(self.reset_client, Trigger.Request(), 10.0)
            if res.success:
                break
            assert time.monotonic() < end, f'reset refused: {res.message}'
            self.ros.spin_for(0.1)
        self.arm()

    def start_goal(self, plan: Any) -> Any:
        """Send the goal; return the result future."""
        from casescan_msgs.action import ExecuteScan
        from rclpy.action import ActionClient

        client = ActionClient(self.ros.node, ExecuteScan, f'{self.ns}/execute_scan')
        rh.wait_for(self.ros, client.server_is_ready, 15.0, 'execute_scan server')
        # the recorder gets only clouds published after it matched the simulator's publisher
        rh.wait_for(self.ros, lambda: self.recorder.get('publishers', {}).get(
            f'{self.ns}/points', 0) >= 1, 30.0, 'recorder matched to the points publisher')
        handle = self.ros.wait_future(client.send_goal_async(
            ExecuteScan.Goal(plan=plan),
            feedback_callback=lambda fb: self.feedback.append(
                (time.time(), fb.feedback.progress))), 10.0)
        assert handle.accepted
        self._client = client
        return handle.get_result_async()

    def wait_acquiring(self) -> None:
        """Wait until the I/O module acquires and the simulator measures points."""
        from casescan_msgs.msg import IoState

        self.wait_state(lambda s: s.state == IoState.STATE_ACQUIRING, 30.0, 'ACQUIRING')
        rh.wait_for(self.ros, lambda: self.feedback and self.feedback[-1][1].points > 0, 10.0,
                    'points measured before the fault')

    def finish(self, result: Any, timeout: float = 60.0) -> Any:
        """Wait for the result, let the recorder receive everything, stop everything.

        :returns: the action result.
        """
        res = self.ros.wait_future(result, timeout).result
        topic = f'{self.ns}/points'
        rh.wait_for(self.ros, lambda: self.recorder.get('received', {}).get(topic, -1)
                    >= res.frames and self.recorder.get('queue_depth', 1) == 0, 20.0,
                    'recorder received every cloud')
        self.codes = self.nodes.stop_all()
        return res

    def stop(self) -> None:
        """Stop whatever still runs (teardown)."""
        self.nodes.stop_all()


def _intervals(bag: rh.BagContents, bad: Callable[[Any], bool]) -> list[tuple[float, float]]:
    """Fault intervals on the bag clock: from the first io/state in a fault state to the
    first trigger rise after it (the acquisition may only restart then).

    :returns: [(start, end), ...] log times, s.
    """
    states = bag.of('io/state')
    rises = [t for t, m in bag.of('io/scanner/trigger') if m.data]
    out = []
    i = 0
    while i < len(states):
        t, m = states[i]
        if bad(m):
            after = [r for r in rises if r > t]
            end = after[0] if after else float('inf')
            out.append((t, end))
            while i < len(states) and states[i][0] < end:
                i += 1
            continue
        i += 1
    return out


def _check_bag(run: FaultRun, res: Any, bad: Callable[[Any], bool], case: str,
               fault_words: str) -> None:
    """Points vs the fault interval, counts, and the table row."""
    bag = rh.read_bag(run.bag, skip_types=['sensor_msgs/msg/PointCloud2'])
    clouds = [t for t, _ in bag.of('points')]
    spans = _intervals(bag, bad)
    assert spans, f'{case}: no fault state recorded in io/state'
    t0, t1 = spans[0]
    inside = [t for t in clouds if t0 + SLACK_S <= t < t1]
    before = [t for t in clouds if t < t0]
    after = [t for t in clouds if t >= t1]
    lost = res.frames - len(clouds)
    TABLE.add(case, f'{fault_words}; fault held {t1 - t0:.2f} s, clouds during it: '
              f'{len(inside)} (before {len(before)}, after {len(after)}); scan '
              f'{"completed" if res.success else "FAILED: " + res.message[:40]}',
              f'{lost} of {res.frames} clouds')
    assert t1 - t0 >= 0.8 * HOLD_S, spans
    assert not inside, f'{case}: {len(inside)} clouds recorded during the fault {spans[0]}'
    assert before and after, (len(before), len(after))
    assert lost == 0, f'{case}: the bag lacks {lost} of {res.frames} clouds'
    assert run.codes == {'recorder': 0, 'io': 0, 'sim': 0}, run.codes


def _feedback_during(run: FaultRun, since: float) -> list[Any]:
    return [fb for t, fb in run.feedback if t >= since]


@pytest.fixture
def run_factory(ros_node: rh.RosTestNode, tmp_path: Path):  # type: ignore[no-untyped-def]
    """Make :class:`FaultRun` objects, stopped at teardown."""
    runs: list[FaultRun] = []

    def make(ns: str, **kwargs: Any) -> FaultRun:
        run = FaultRun(ros_node, ns, tmp_path / 'bag', **kwargs)
        runs.append(run)
        return run
    yield make
    for run in runs:
        run.stop()


def test_tracker_occluded_mid_scan_pauses_acquisition(run_factory, ros_node) -> None:
    """Tracking lost while acquiring -> PAUSED, trigger low, no points; back -> ACQUIRING."""
    from casescan_msgs.msg import IoState
    from std_msgs.msg import Bool

    run = run_factory('/rel_fault_tracking')
    run.arm()
    result = run.start_goal(rh.make_plan(segments=2, length=0.12))
    run.wait_acquiring()
    t_fault = time.time()
    pub = run.pubs['io/tracker/tracking']
    end = time.monotonic() + HOLD_S
    while time.monotonic() < end:  # the occlusion: the tracker reports no line of sight
        pub.publish(Bool(data=False))
        ros_node.spin_for(0.05)
    st = run.state
    assert st.state == IoState.STATE_PAUSED and not st.scanner_trigger, run.describe()
    assert not st.tracker_ok
    during = _feedback_during(run, t_fault + SLACK_S)
    assert during and not any(fb.triggered for fb in during), \
        [(fb.triggered, fb.points) for fb in during]
    assert len({fb.points for fb in during}) == 1, 'points measured while occluded'
    pub.publish(Bool(data=True))
    run.wait_state(lambda s: s.state in (IoState.STATE_ACQUIRING, IoState.STATE_ARMED), 10.0,
                   'tracking regained')
    res = run.finish(result)
    assert res.success, res.message
    _check_bag(run, res, lambda m: m.state == IoState.STATE_PAUSED, 'tracker occluded mid-scan '
               '(io/tracker/tracking false)', 'io/state PAUSED, trigger low, feedback '
               'triggered=false')


def _fault_case(run: FaultRun, ros_node: rh.RosTestNode, make: Callable[[], None],
                clear: Callable[[], None], fault: int, words: str, case: str,
                wait_for_fault: float = 10.0) -> None:
    """Inject a latching fault mid-scan, check FAULT + protective stop, clear, finish."""
    from casescan_msgs.msg import IoState, ScanProgress

    make()
    # the outputs follow switching_latency after the state change (docs/io.md)
    run.wait_state(lambda s: s.state == IoState.STATE_FAULT and not s.scanner_trigger
                   and s.fault_to_robot, wait_for_fault, 'FAULT with the outputs switched')
    st = run.state
    assert st.fault == fault and not st.scanner_trigger and st.fault_to_robot, run.describe()
    assert words in st.fault_cause.lower(), st.fault_cause
    t_fault = time.time()
    rh.wait_for(ros_node, lambda: any(
        fb.state == ScanProgress.STATE_PROTECTIVE_STOP and 'fault' in fb.message.lower()
        for fb in _feedback_during(run, t_fault)), 10.0, 'feedback: protective stop')
    ros_node.spin_for(HOLD_S)
    during = _feedback_during(run, t_fault + SLACK_S)
    assert not any(fb.triggered for fb in during)
    assert len({fb.points for fb in during}) == 1, 'points measured during the fault'
    stop_fb = [fb for fb in during if fb.state == ScanProgress.STATE_PROTECTIVE_STOP]
    clear()
    run.reset_and_arm()
    res = run.finish(run._result)
    assert res.success, res.message
    assert res.protective_stops >= 1
    _check_bag(run, res, lambda m: m.state == IoState.STATE_FAULT, case,
               f'io/state FAULT ({st.fault_cause[:30]}), feedback PROTECTIVE_STOP '
               f'({stop_fb[-1].message[17:50] if stop_fb else "?"})')


def test_door_opened_mid_scan_faults_and_stops_the_robot(run_factory, ros_node) -> None:
    """Door open while acquiring -> FAULT SAFETY, protective stop; closed + reset -> resumes."""
    from casescan_msgs.msg import IoState
    from std_srvs.srv import SetBool

    run = run_factory('/rel_fault_door')
    run.arm()
    run._result = run.start_goal(rh.make_plan(segments=2, length=0.12))
    run.wait_acquiring()

    def door(closed: bool) -> Callable[[], None]:
        def apply() -> None:
            res = ros_node.call(run.safety_client, SetBool.Request(data=closed), 10.0)
            assert res.success, res.message
        return apply
    _fault_case(run, ros_node, door(False), door(True), IoState.FAULT_SAFETY, 'safety',
                'door opened mid-scan (io/set_safety false)')


def test_robot_heartbeat_lost_mid_scan_faults(run_factory, ros_node) -> None:
    """Heartbeat fault while acquiring -> FAULT HEARTBEAT, protective stop; reset -> resumes."""
    from casescan_msgs.msg import IoState
    from casescan_msgs.srv import InjectFault

    run = run_factory('/rel_fault_heartbeat')
    run.arm()
    run._result = run.start_goal(rh.make_plan(segments=2, length=0.12))
    run.wait_acquiring()

    def inject() -> None:
        res = ros_node.call(run.inject_client, InjectFault.Request(
            kind='heartbeat', cause='reliability test: robot heartbeat lost'), 10.0)
        assert res.success, res.message
    _fault_case(run, ros_node, inject, lambda: None, IoState.FAULT_HEARTBEAT, 'heartbeat',
                'robot heartbeat lost mid-scan (io/inject_fault heartbeat)')


def test_scanner_trigger_stuck_faults(run_factory, ros_node) -> None:
    """Trigger feedback still high after the trigger fell -> FAULT TRIGGER_STUCK."""
    from casescan_msgs.msg import IoState
    from std_msgs.msg import Bool

    run = run_factory('/rel_fault_stuck', io_params={'trigger_feedback': True})
    run.arm()
    run._result = run.start_goal(rh.make_plan(segments=2, length=0.12))
    run.wait_acquiring()
    pub = run.pubs['io/scanner/trigger_feedback']

    def stick() -> None:  # the read-back follows the trigger up, then stays high
        pub.publish(Bool(data=True))

    def unstick() -> None:
        pub.publish(Bool(data=False))
    _fault_case(run, ros_node, stick, unstick, IoState.FAULT_TRIGGER_STUCK, 'trigger',
                'scanner trigger stuck (trigger_feedback high after the segment)',
                wait_for_fault=20.0)
