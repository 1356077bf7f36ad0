"""Core types <-> casescan_msgs: enum values, every IoState / IoEvent field filled."""
from casescan_msgs.msg import IoEvent, IoState

from casescan_io.conversions import event_to_msg, image_to_msg, msg_to_time, time_to_msg
from casescan_io.core.iomodule import Fault, IoConfig, IoModule, State


def test_enums_match_the_message_constants() -> None:
    for state in State:
        assert getattr(IoState, f'STATE_{state.name}') == state.value
    for fault in Fault:
        assert getattr(IoState, f'FAULT_{fault.name}') == fault.value


def test_time_round_trip() -> None:
    stamp = time_to_msg(1234.000000789)
    assert (stamp.sec, stamp.nanosec) == (1234, 789)
    assert msg_to_time(stamp) == 1234.000000789
    assert time_to_msg(-1.0).sec == 0


def test_image_and_event_messages() -> None:
    m = IoModule(IoConfig(switching_latency=0.0, debounce=0.0), now=10.0)
    m.set_input('heartbeat', True, 10.0)
    assert m.arm(True, 10.25).ok
    for name in ('program_running', 'tracking', 'scan_active'):
        m.set_input(name, True, 10.3)
    msg = image_to_msg(m.image(), 12.0, offset=0.25)
    assert isinstance(msg, IoState)
    assert (msg.state, msg.state_name) == (IoState.STATE_ACQUIRING, 'ACQUIRING')
    assert msg.robot_program_running and msg.robot_scan_active and msg.tracker_ok
    assert msg.robot_heartbeat_ok and msg.safety_ok and msg.armed
    assert msg.scanner_trigger and msg.scanner_ready and msg.tracker_ok_to_robot
    assert not (msg.fault_to_robot or msg.robot_protective_stop or msg.fault_cause_present)
    assert msg.transition_count == 2 and msg.state_since.nanosec == 50_000_000
    assert msg.header.stamp.sec == 12
    event = event_to_msg(m.history[-1], offset=0.25)
    assert isinstance(event, IoEvent)
    assert (event.sequence, event.from_name, event.to_name) == (2, 'ARMED', 'ACQUIRING')
    assert (event.from_state, event.to_state) == (IoState.STATE_ARMED, IoState.STATE_ACQUIRING)
    assert event.cause == 'scan segment started' and event.fault == IoState.FAULT_NONE
    assert (event.header.stamp.sec, event.header.stamp.nanosec) == (10, 50_000_000)
    m.set_input('heartbeat', True, 10.4)
    assert m.inject('safety', 10.5, 'drill').ok
    msg = image_to_msg(m.image(), 10.5)
    assert msg.fault == IoState.FAULT_SAFETY and msg.fault_cause == 'injected: safety (drill)'
