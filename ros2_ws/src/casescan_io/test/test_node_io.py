"""Integration tests: the real ``io_node`` executable as a subprocess, driven over rclpy."""
import signal
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pytest

from casescan_io.core.modbus import ModbusSimulator

BRINGUP_CONFIG = (Path(__file__).resolve().parents[2] / 'casescan_bringup' / 'config'
                  / 'io.yaml')


class IoClient:
    """Test-side view of the io node: input publishers, output recorders, service clients.

    :param ros: the ``ros_node`` fixture.
    :param ns: namespace of the io node (``''`` or e.g. ``'/casescan'``).
    """

    def __init__(self, ros: Any, ns: str = '') -> None:
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Bool
        from std_srvs.srv import SetBool, Trigger

        from casescan_msgs.msg import IoEvent, IoState
        from casescan_msgs.srv import InjectFault

        self.ros, self.node = ros, ros.node
        prefix = (ns.rstrip('/') + '/') if ns else ''
        latched = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.triggers: List[Tuple[float, bool]] = []
        self.states: List[Any] = []
        self.events: List[Any] = []
        self.node.create_subscription(
            Bool, prefix + 'io/scanner/trigger',
            lambda m: self.triggers.append((time.monotonic(), m.data)), latched)
        self.node.create_subscription(IoState, prefix + 'io/state', self.states.append, 50)
        self.node.create_subscription(IoEvent, prefix + 'io/events', self.events.append,
                                      latched)
        self.pubs = {name: self.node.create_publisher(Bool, prefix + 'io/' + name, 10)
                     for name in ('robot/program_running', 'robot/scan_active',
                                  'robot/protective_stop', 'robot/heartbeat',
                                  'tracker/tracking', 'safety/door_closed')}
        self.clients = {
            'arm': self.node.create_client(SetBool, prefix + 'io/arm'),
            'reset': self.node.create_client(Trigger, prefix + 'io/reset'),
            'set_safety': self.node.create_client(SetBool, prefix + 'io/set_safety'),
            'inject': self.node.create_client(InjectFault, prefix + 'io/inject_fault'),
        }
        self._types = {'arm': SetBool, 'reset': Trigger, 'set_safety': SetBool,
                       'inject': InjectFault}
        self._beat = False
        self._beat_timer: Optional[Any] = None
        #: System-clock time (the nodes' clock) of every heartbeat published, s.
        self.beats: List[float] = []

    def connected(self, timeout: float = 10.0) -> bool:
        """Wait until the publishers are matched and a state message arrived."""
        return self.ros.spin_until(
            lambda: all(p.get_subscription_count() > 0 for p in self.pubs.values())
            and bool(self.states) and bool(self.triggers), timeout)

    def publish(self, name: str, value: bool) -> None:
        """Publish one input (``'robot/scan_active'`` etc.)."""
        from std_msgs.msg import Bool
        self.pubs[name].publish(Bool(data=value))

    def heartbeat(self, on: bool, period: float = 0.05) -> None:
        """Start or stop publishing the robot heartbeat (toggling bit) every ``period`` s."""
        if self._beat_timer is not None:
            self.node.destroy_timer(self._beat_timer)
            self._beat_timer = None
        if on:
            def beat() -> None:
                self._beat = not self._beat
                self.publish('robot/heartbeat', self._beat)
                self.beats.append(time.time())
            beat()
            self._beat_timer = self.node.create_timer(period, beat)

    def call(self, service: str, **fields: Any) -> Any:
        """Call a service with request fields; return the response."""
        request = self._types[service].Request()
        for key, value in fields.items():
            setattr(request, key, value)
        return self.ros.call(self.clients[service], request)

    def state(self) -> Any:
        """Latest IoState."""
        return self.states[-1]

    def wait_state(self, name: str, timeout: float = 5.0) -> bool:
        """Spin until the latest IoState is in state ``name``."""
        return self.ros.spin_until(lambda: bool(self.states)
                                   and self.states[-1].state_name == name, timeout)

    def trigger(self) -> Optional[bool]:
        """Latest trigger value received."""
        return self.triggers[-1][1] if self.triggers else None


def _start(launch_node: Any, ros_node: Any, ns: str = '', **params: Any) -> Tuple[Any, IoClient]:
    proc = launch_node('casescan_io', 'io_node', namespace=ns, params=params)
    proc.wait_for_node((ns.rstrip('/') + '/casescan_io') if ns else 'casescan_io', 20.0)
    client = IoClient(ros_node, ns)
    assert client.connected(), proc.output()
    return proc, client


def test_trigger_chain_safety_fault_and_refusals(launch_node: Any, ros_node: Any) -> None:
    proc, io = _start(launch_node, ros_node, '/casescan', switching_latency=0.005,
                      debounce=0.002)
    assert io.trigger() is False and io.state().state_name == 'DISARMED'
    refused = io.call('arm', data=True)
    assert not refused.success and 'heartbeat' in refused.message
    io.heartbeat(True)
    assert ros_node.spin_until(lambda: io.state().robot_heartbeat_ok, 5.0)
    assert io.call('arm', data=True).success
    for name in ('robot/program_running', 'tracker/tracking', 'robot/scan_active'):
        io.publish(name, True)
    assert ros_node.spin_until(lambda: io.trigger() is True, 5.0), proc.output()
    assert io.wait_state('ACQUIRING')

    # The fault is decided inside the service call (its event is stamped between request and
    # reply on the node's clock); how long the trigger then takes is the switching latency,
    # tested exactly on simulated time (test_sim_time_switching_latency_delays_the_trigger);
    # the wall-clock round trip is a benchmark figure, not a test bound.
    sent = time.time()
    assert io.call('set_safety', data=False).success
    replied = time.time()
    assert ros_node.spin_until(lambda: io.trigger() is False, 5.0)
    assert io.wait_state('FAULT')
    assert ros_node.spin_until(lambda: any(e.to_name == 'FAULT' for e in io.events), 5.0)
    fault_event = [e for e in io.events if e.to_name == 'FAULT'][0]
    assert sent - 0.002 <= _stamp(fault_event) <= replied + 0.002, \
        (_stamp(fault_event) - sent, replied - sent)
    # the outputs follow the state after the switching latency
    assert ros_node.spin_until(lambda: io.state().fault_to_robot, 5.0)
    state = io.state()
    assert state.fault == state.FAULT_SAFETY and state.fault_cause_present
    assert not state.scanner_trigger and not state.scanner_ready

    reset = io.call('reset')
    assert not reset.success and 'door open' in reset.message
    arm = io.call('arm', data=True)
    assert not arm.success and 'reset' in arm.message
    inject = io.call('inject', kind='meteor', cause='test')
    assert not inject.success and 'trigger_stuck' in inject.message
    assert io.call('set_safety', data=True).success
    assert ros_node.spin_until(lambda: not io.state().fault_cause_present, 5.0)
    assert io.call('reset').success
    assert io.wait_state('DISARMED')

    # the FAULT -> DISARMED event is the last one; all of them arrived in order
    assert ros_node.spin_until(lambda: len(io.events) >= 4, 5.0)
    pairs = [(e.from_name, e.to_name) for e in io.events]
    assert pairs == [('DISARMED', 'ARMED'), ('ARMED', 'ACQUIRING'), ('ACQUIRING', 'FAULT'),
                     ('FAULT', 'DISARMED')]
    assert [e.sequence for e in io.events] == [1, 2, 3, 4]
    stamps = [e.header.stamp.sec + e.header.stamp.nanosec * 1e-9 for e in io.events]
    assert stamps == sorted(stamps)
    assert io.events[2].fault == state.FAULT_SAFETY and io.events[2].cause.startswith(
        'safety circuit opened')
    assert io.events[3].cause == 'fault reset'
    io.heartbeat(False)
    assert proc.stop(signal.SIGTERM) == 0
    assert 'Traceback' not in proc.output()


def test_heartbeat_loss_faults(launch_node: Any, ros_node: Any) -> None:
    proc, io = _start(launch_node, ros_node, heartbeat_timeout=0.3)
    io.heartbeat(True)
    assert ros_node.spin_until(lambda: io.state().robot_heartbeat_ok, 5.0)
    assert io.call('arm', data=True).success
    assert io.wait_state('ARMED')
    io.heartbeat(False)
    last_beat = io.beats[-1]
    assert io.wait_state('FAULT', 5.0)
    # On the node's own time line (the event stamp): never before the timeout after the last
    # beat was published (it can only have been received later). How late is DDS delivery
    # and load, not the watchdog; the exact timeout is tested on simulated time
    # (test_sim_time_drives_the_watchdog) and in the core (fake clock).
    assert ros_node.spin_until(lambda: any(e.to_name == 'FAULT' for e in io.events), 5.0)
    fault_event = [e for e in io.events if e.to_name == 'FAULT'][0]
    assert _stamp(fault_event) >= last_beat + 0.3 - 0.002, _stamp(fault_event) - last_beat
    state = io.state()
    assert state.fault == state.FAULT_HEARTBEAT and not state.robot_heartbeat_ok
    refused = io.call('reset')
    assert not refused.success and 'heartbeat' in refused.message
    io.heartbeat(True)
    assert ros_node.spin_until(lambda: io.state().robot_heartbeat_ok, 5.0)
    assert io.call('reset').success
    assert io.events[-1].to_name == 'DISARMED'
    io.heartbeat(False)


def _set_params(ros_node: Any, node_name: str, values: Dict[str, Any]) -> List[Any]:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = ros_node.node.create_client(SetParameters, f'/{node_name}/set_parameters')
    request = SetParameters.Request()
    request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return list(ros_node.call(client, request).results)


def test_parameters_validated(launch_node: Any, ros_node: Any) -> None:
    proc, io = _start(launch_node, ros_node, require_heartbeat=False, state_rate=20.0)
    bad = [{'switching_latency': 5.0}, {'debounce': -0.1}, {'tracking_loss_mode': 'panic'},
           {'state_rate': 0.0}, {'backend': 'modbus'}, {'heartbeat_timeout': 1}]
    for values in bad:
        (result,) = _set_params(ros_node, 'casescan_io', values)
        assert not result.successful and result.reason, values
    (result,) = _set_params(ros_node, 'casescan_io', {'tracking_loss_mode': 'fault'})
    assert result.successful
    # watchdog off: arming needs no heartbeat
    assert io.call('arm', data=True).success
    assert io.call('inject', kind='tracking', cause='training').success
    assert io.wait_state('FAULT')
    assert io.state().fault == io.state().FAULT_TRACKING
    assert io.events[-1].cause == 'injected: tracking (training)'
    assert proc.running()


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
def test_signal_exits_cleanly(launch_node: Any, ros_node: Any, sig: int) -> None:
    proc = launch_node('casescan_io', 'io_node', ros_args=['--params-file', str(BRINGUP_CONFIG)])
    proc.wait_for_node('casescan_io', 20.0)
    assert proc.stop(sig, 10.0) == 0, proc.output()
    assert 'Traceback' not in proc.output()


def test_bad_startup_parameter_exits_with_message(launch_node: Any) -> None:
    proc = launch_node('casescan_io', 'io_node', params={'tracking_loss_mode': 'panic'})
    assert proc.proc.wait(20.0) == 2
    assert 'tracking_loss_mode' in proc.output() and 'Traceback' not in proc.output()


def test_sim_time_drives_the_watchdog(launch_node: Any, ros_node: Any) -> None:
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    clock = ros_node.node.create_publisher(Clock, '/clock', 10)

    def tick(seconds: float) -> None:
        clock.publish(Clock(clock=Time(sec=int(seconds),
                                       nanosec=int(round((seconds % 1) * 1e9)))))

    proc = launch_node('casescan_io', 'io_node',
                       params={'use_sim_time': True, 'heartbeat_timeout': 0.5})
    proc.wait_for_node('casescan_io', 20.0)
    io = IoClient(ros_node)
    assert ros_node.spin_until(lambda: clock.get_subscription_count() > 0, 10.0)
    sim = [100.0]

    def advance() -> bool:            # simulated time creeps on until the node answers
        tick(sim[0])
        sim[0] += 0.01                # io/state comes at state_rate = 10 Hz of simulated time
        return False

    assert ros_node.spin_until(lambda: advance() or io.connected(0.05), 10.0), proc.output()
    t0 = sim[0] - 0.01                # the node's simulated time at the heartbeat
    # the bit toggles (a heartbeat is a change) while the clock stands at t0: a sample sent
    # before the node's reader matched this publisher is lost, so beat until the node saw one
    # (every 0.1 s of wall time); every beat is stamped t0, however late it arrives
    level, sent = [False], [0.0]

    def beat() -> bool:
        if time.monotonic() - sent[0] > 0.1:
            level[0], sent[0] = not level[0], time.monotonic()
            io.publish('robot/heartbeat', level[0])
        return False

    assert ros_node.spin_until(lambda: beat() or io.state().robot_heartbeat_ok, 5.0)
    ros_node.spin_for(0.3)            # the last beat in flight arrives while the clock is t0
    assert io.call('arm', data=True).success
    tick(t0 + 0.4)                    # 0.4 s of simulated time: still within the timeout
    ros_node.spin_for(0.6)            # more wall time than the timeout: no fault
    assert io.state().state_name == 'ARMED'
    for t in (0.45, 0.55, 0.6):
        tick(t0 + t)
        ros_node.spin_for(0.05)
    assert io.wait_state('FAULT', 5.0)
    fault = [e for e in io.events if e.to_name == 'FAULT'][0]
    stamp = fault.header.stamp.sec + fault.header.stamp.nanosec * 1e-9
    assert t0 + 0.49 < stamp < t0 + 0.61, (stamp, t0)


def test_sim_time_switching_latency_delays_the_trigger(launch_node: Any, ros_node: Any) -> None:
    """The trigger rises ``switching_latency`` of simulated time after its inputs: never
    while the clock stands still, however long the wall waits, and at once when it passes."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    clock = ros_node.node.create_publisher(Clock, '/clock', 10)
    sim = [200.0]

    def tick(seconds: float) -> None:
        sim[0] = seconds
        clock.publish(Clock(clock=Time(sec=int(seconds),
                                       nanosec=int(round((seconds % 1) * 1e9)))))

    latency = 0.2
    proc = launch_node('casescan_io', 'io_node', params={
        'use_sim_time': True, 'require_heartbeat': False, 'switching_latency': latency,
        'debounce': 0.0})
    proc.wait_for_node('casescan_io', 20.0)
    io = IoClient(ros_node)
    assert ros_node.spin_until(lambda: clock.get_subscription_count() > 0, 10.0)
    assert ros_node.spin_until(lambda: tick(sim[0] + 0.01) or io.connected(0.05), 10.0), \
        proc.output()
    assert io.call('arm', data=True).success and io.wait_state('ARMED')
    # from here the clock stands still at sim[0] until the test moves it
    for name in ('robot/program_running', 'tracker/tracking', 'robot/scan_active'):
        io.publish(name, True)
    assert io.wait_state('ACQUIRING', 5.0)
    assert ros_node.spin_until(lambda: any(e.to_name == 'ACQUIRING' for e in io.events), 5.0)
    started = _stamp([e for e in io.events if e.to_name == 'ACQUIRING'][0])
    assert started <= sim[0] + 1e-6
    ros_node.spin_for(1.0)            # wall time passes, simulated time stands still
    assert io.trigger() is False and not io.state().scanner_trigger
    tick(started + 0.5 * latency)
    ros_node.spin_for(0.5)
    assert io.trigger() is False
    tick(started + latency + 0.01)
    assert ros_node.spin_until(lambda: io.trigger() is True, 5.0), proc.output()
    assert proc.stop(signal.SIGTERM) == 0


def test_modbus_backend_drives_a_remote_module(launch_node: Any, ros_node: Any) -> None:
    with ModbusSimulator('127.0.0.1', 0) as module:
        module.set_inputs({'door_closed': True, 'light_curtain_clear': True})
        proc = launch_node('casescan_io', 'io_node', params={
            'backend': 'modbus', 'modbus.host': '127.0.0.1', 'modbus.port': module.port,
            'modbus.poll_rate': 100.0, 'require_heartbeat': False})
        proc.wait_for_node('casescan_io', 20.0)
        io = IoClient(ros_node)
        assert ros_node.spin_until(lambda: bool(io.states), 10.0), proc.output()
        assert ros_node.spin_until(lambda: io.state().safety_ok, 5.0), proc.output()
        refused = io.call('set_safety', data=False)
        assert not refused.success and 'Modbus' in refused.message
        assert io.call('arm', data=True).success
        module.set_inputs({'program_running': True, 'tracking': True, 'scan_active': True})
        assert ros_node.spin_until(lambda: module.outputs()['scanner_trigger'], 5.0)
        assert io.wait_state('ACQUIRING') and io.trigger() is True
        module.set_input('light_curtain_clear', False)
        assert ros_node.spin_until(lambda: module.outputs()['fault_to_robot'], 5.0)
        assert not module.outputs()['scanner_trigger']
        assert io.wait_state('FAULT')
        assert proc.stop(signal.SIGTERM) == 0
        assert not any(module.outputs().values())   # outputs written low on shutdown


class ModbusBeat:
    """The robot's heartbeat bit on a simulated Modbus module, toggled from a thread.

    :ivar toggles: wall-clock (``time.time()``, the nodes' system clock) of every toggle, s.
    """

    def __init__(self, module: ModbusSimulator, period: float = 0.05) -> None:
        """Prepare (not started)."""
        import threading
        self.module, self.period = module, period
        self.toggles: List[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        bit = False
        while not self._stop.is_set():
            bit = not bit
            try:
                self.module.set_input('heartbeat', bit)
            except Exception:  # noqa: BLE001 - the module was stopped: the robot beats on
                break          # into the void, nothing arrives any more
            self.toggles.append(time.time())
            self._stop.wait(self.period)

    def start(self) -> 'ModbusBeat':
        """Start toggling."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop toggling: the bit stays at its last level (a stuck heartbeat)."""
        self._stop.set()
        self._thread.join(5.0)


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _modbus_io(launch_node: Any, ros_node: Any, module: ModbusSimulator,
               timeout: float) -> Tuple[Any, IoClient]:
    module.set_inputs({'door_closed': True, 'light_curtain_clear': True})
    proc = launch_node('casescan_io', 'io_node', params={
        'backend': 'modbus', 'modbus.host': '127.0.0.1', 'modbus.port': module.port,
        'modbus.poll_rate': 100.0, 'require_heartbeat': True,
        'heartbeat_timeout': timeout})
    proc.wait_for_node('casescan_io', 20.0)
    io = IoClient(ros_node)
    assert ros_node.spin_until(lambda: bool(io.states) and io.state().safety_ok, 10.0), \
        proc.output()
    return proc, io


def _heartbeat_fault(ros_node: Any, io: Any) -> Any:
    # io/state and io/events are separate topics: the event may come after the state
    ros_node.spin_until(lambda: any(e.to_name == 'FAULT' for e in io.events), 5.0)
    faults = [e for e in io.events if e.to_name == 'FAULT']
    assert len(faults) == 1, [(e.from_name, e.to_name, e.cause) for e in io.events]
    assert faults[0].fault == io.state().FAULT_HEARTBEAT, faults[0].cause
    return faults[0]


def test_modbus_heartbeat_arms_scans_and_a_stuck_bit_faults(launch_node: Any,
                                                            ros_node: Any) -> None:
    """The robot heartbeat over Modbus, watchdog on: arming, scanning, a stuck bit.

    The watchdog's decision is judged on the node's own time line (the fault event's stamp
    is the moment the module's clock passed the deadline), not on when the test saw it:
    the fault is stamped exactly ``heartbeat_timeout`` after the last heartbeat the node
    read, which it read at most one (loaded-machine) poll delay after the robot wrote it.
    """
    timeout = 0.5
    with ModbusSimulator('127.0.0.1', 0) as module:
        proc, io = _modbus_io(launch_node, ros_node, module, timeout)
        # reads of a bit that never toggles are no heartbeat: not for a moment (io/state is
        # published on every change, so a short-lived heartbeat_ok would be in the list)
        ros_node.spin_for(2 * timeout)
        assert not any(s.robot_heartbeat_ok for s in io.states), 'heartbeat without a toggle'
        refused = io.call('arm', data=True)
        assert not refused.success and 'heartbeat' in refused.message
        beat = ModbusBeat(module).start()
        try:
            assert ros_node.spin_until(lambda: io.state().robot_heartbeat_ok, 10.0), \
                proc.output()
            assert io.call('arm', data=True).success
            module.set_inputs({'program_running': True, 'tracking': True, 'scan_active': True})
            assert ros_node.spin_until(lambda: module.outputs()['scanner_trigger'], 10.0)
            assert io.wait_state('ACQUIRING')
            # still beating after several timeouts: no fault
            ros_node.spin_for(3 * timeout)
            assert io.state().state_name == 'ACQUIRING'
        finally:
            beat.stop()
        assert io.wait_state('FAULT', 10.0), proc.output()
        fault = _heartbeat_fault(ros_node, io)
        assert ros_node.spin_until(lambda: not module.outputs()['scanner_trigger'], 10.0)
        assert module.outputs()['fault_to_robot']
        seen = _stamp(fault) - timeout          # when the node read its last heartbeat
        assert beat.toggles[0] - 0.002 <= seen, (seen, beat.toggles[0])
        # read after the robot's last write, within a poll delay (< 0.4 s even under load):
        # a watchdog longer than `timeout` or a bit read long after it toggled fails here
        assert beat.toggles[-1] - 0.002 <= seen <= beat.toggles[-1] + 0.4, \
            (seen - beat.toggles[-1])
        refused = io.call('reset')
        assert not refused.success and 'heartbeat' in refused.message
        assert proc.stop(signal.SIGTERM) == 0
        assert 'Traceback' not in proc.output()


def test_unreachable_modbus_module_faults_within_the_watchdog(launch_node: Any,
                                                              ros_node: Any) -> None:
    """The module goes away while armed: FAULT no later than ``heartbeat_timeout`` after."""
    timeout = 0.5
    module = ModbusSimulator('127.0.0.1', 0).start()
    try:
        proc, io = _modbus_io(launch_node, ros_node, module, timeout)
        beat = ModbusBeat(module).start()
        assert ros_node.spin_until(lambda: io.state().robot_heartbeat_ok, 10.0), proc.output()
        assert io.call('arm', data=True).success and io.wait_state('ARMED')
        port = module.port
        gone = time.time()
        module.stop()                 # the beats stop with it: nothing reaches the node
        beat.stop()
    finally:
        module.stop()
    assert io.wait_state('FAULT', 10.0), proc.output()
    fault = _heartbeat_fault(ros_node, io)
    # the node read its last heartbeat before the module went away, and faulted one
    # watchdog timeout after that read: never later than `timeout` after the module went
    assert _stamp(fault) <= gone + timeout + 0.002, (_stamp(fault) - gone)
    assert _stamp(fault) - timeout >= beat.toggles[0] - 0.002
    # the lost connection is logged, naming the module
    assert f'Modbus module 127.0.0.1:{port}' in proc.output(), proc.output()[-2000:]
    assert proc.running()
    assert proc.stop(signal.SIGTERM) == 0
    assert 'Traceback' not in proc.output()
