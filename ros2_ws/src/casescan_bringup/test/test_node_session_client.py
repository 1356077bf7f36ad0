"""The session runner's client against the real I/O node: it arms once the robot heartbeat is seen.

The race of the session runner (``arm refused: no robot heartbeat received yet``): the
simulator is in the graph before the I/O node has received its first heartbeat. The client
must wait for the I/O node's own report (``io/state`` robot_heartbeat_ok), bounded, and
then arm; with no heartbeat at all it must fail after its wait with a message that says so.
"""
from __future__ import annotations

import threading
import time

import pytest

NS = '/session_client_test'


def _client():
    from casescan_bringup.session_client import SessionClient

    def check(what: str) -> None:
        pass
    client = SessionClient(NS, check)
    client.start()
    return client


def _beat(ros_node, delay: float, stop: threading.Event) -> threading.Thread:
    """Publish the robot heartbeat at 10 Hz from ``delay`` s on, until ``stop`` (a thread)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Bool

    pub = ros_node.node.create_publisher(Bool, f'{NS}/io/robot/heartbeat', QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def run() -> None:
        if stop.wait(delay):
            return
        bit = False
        while not stop.wait(0.1):
            bit = not bit
            pub.publish(Bool(data=bit))
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def test_arm_waits_for_the_first_heartbeat(launch_node, ros_node):
    """Heartbeats start 3 s after the arm request: armed, with no retry of a refusal."""
    from casescan_msgs.msg import IoState

    proc = launch_node('casescan_io', 'io_node', namespace=NS)
    proc.wait_for_node(f'{NS}/casescan_io', 30)
    client = _client()
    stop = threading.Event()
    thread = None
    states = []
    ros_node.node.create_subscription(IoState, f'{NS}/io/state', states.append, 10)
    try:
        # the I/O node runs and refuses to arm: it has seen no heartbeat
        client.spin_until(lambda: client.io_state is not None, 20.0, 'the first io/state')
        assert not client.io_state.robot_heartbeat_ok
        thread = _beat(ros_node, 3.0, stop)
        t0 = time.monotonic()
        # retry_for 0: a single refusal would fail the call; the wait must avoid it
        client.arm(wait_for=60.0, retry_for=0.0)
        waited = time.monotonic() - t0
        assert waited >= 3.0, f'armed after {waited:.2f} s, before the first heartbeat'
        ros_node.spin_until(lambda: states and states[-1].state == IoState.STATE_ARMED, 10.0)
        assert states[-1].state == IoState.STATE_ARMED, states[-1].state_name
    finally:
        stop.set()
        client.stop()
        if thread is not None:
            thread.join(2.0)


def test_arm_without_heartbeat_fails_after_its_wait(launch_node, ros_node):
    """No heartbeat at all: a bounded wait, then an error naming the missing heartbeat."""
    from casescan_bringup.errors import SessionError

    proc = launch_node('casescan_io', 'io_node', namespace=NS)
    proc.wait_for_node(f'{NS}/casescan_io', 30)
    client = _client()
    try:
        t0 = time.monotonic()
        with pytest.raises(SessionError) as err:
            client.arm(wait_for=2.0, retry_for=0.0)
        assert time.monotonic() - t0 >= 2.0
        text = str(err.value)
        assert 'robot heartbeat' in text and 'robot_heartbeat_ok' in text, text
        assert 'DISARMED' in text or 'no io/state received' in text, text
    finally:
        client.stop()
