"""Conversions between the I/O module's core types and ROS messages (the only such module)."""
from __future__ import annotations

from builtin_interfaces.msg import Time
from casescan_msgs.msg import IoEvent, IoState

from casescan_io.core.iomodule import IoImage, Transition


def time_to_msg(seconds: float) -> Time:
    """Convert a time in seconds to ``builtin_interfaces/Time``.

    :param seconds: time, s (negative values are clamped to 0).
    """
    nanoseconds = max(0, int(round(seconds * 1e9)))
    return Time(sec=nanoseconds // 1_000_000_000, nanosec=nanoseconds % 1_000_000_000)


def msg_to_time(stamp: Time) -> float:
    """Convert ``builtin_interfaces/Time`` to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def image_to_msg(image: IoImage, stamp: float, offset: float = 0.0) -> IoState:
    """Build an ``IoState`` from an I/O image.

    :param image: the image.
    :param stamp: header stamp, s on the node clock.
    :param offset: core time minus node time, s (subtracted from the image's times).
    """
    msg = IoState()
    msg.header.stamp = time_to_msg(stamp)
    msg.state = int(image.state)
    msg.state_name = image.state.name
    msg.robot_program_running = image.inputs['program_running']
    msg.robot_scan_active = image.inputs['scan_active']
    msg.robot_protective_stop = image.inputs['protective_stop']
    msg.robot_heartbeat_ok = image.heartbeat_ok
    msg.tracker_ok = image.inputs['tracking']
    msg.safety_ok = image.safety_ok
    msg.armed = image.armed
    msg.scanner_trigger = image.outputs['scanner_trigger']
    msg.scanner_ready = image.outputs['scanner_ready']
    msg.tracker_ok_to_robot = image.outputs['tracker_ok_to_robot']
    msg.fault_to_robot = image.outputs['fault_to_robot']
    msg.fault = int(image.fault)
    msg.fault_cause = image.fault_cause
    msg.fault_cause_present = image.fault_cause_present
    msg.transition_count = image.transition_count
    msg.state_since = time_to_msg(image.state_since - offset)
    return msg


def event_to_msg(event: Transition, offset: float = 0.0) -> IoEvent:
    """Build an ``IoEvent`` from a transition.

    :param event: the transition.
    :param offset: core time minus node time, s (the stamp is the transition's node time).
    """
    msg = IoEvent()
    msg.header.stamp = time_to_msg(event.time - offset)
    msg.sequence = event.sequence
    msg.from_state = int(event.source)
    msg.to_state = int(event.target)
    msg.from_name = event.source.name
    msg.to_name = event.target.name
    msg.cause = event.cause
    msg.fault = int(event.fault)
    return msg
