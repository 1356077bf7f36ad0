"""One time base for a session's nodes: act on the node clock once it runs.

A node with ``use_sim_time:=true`` reads time 0 until its first ``/clock`` message arrives.
Anything it stamps before that (a latched plan, the first I/O state, a recorded message's
receive time) would lie off the simulated time line of the session. :func:`clock_running`
says whether the node clock has a time yet, :func:`when_clock_runs` runs a callback once it
has (at once without simulated time), polling on the steady clock meanwhile.
"""
from __future__ import annotations

from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

#: Poll period while waiting for the first /clock message, s (steady clock).
POLL_PERIOD = 0.02


def uses_sim_time(node: Node) -> bool:
    """Whether the node's clock follows ``/clock`` (parameter ``use_sim_time``)."""
    return bool(node.get_parameter('use_sim_time').value)


def clock_running(node: Node) -> bool:
    """Whether the node clock has a time: wall time, or simulated time after a ``/clock``."""
    return not uses_sim_time(node) or node.get_clock().now().nanoseconds > 0


def when_clock_runs(node: Node, callback: Callable[[], None]) -> bool:
    """Call ``callback`` once the node clock runs (now, when it already does).

    :param node: the node.
    :param callback: called without arguments, once, in the node's executor (or here).
    :returns: whether it was called at once.
    """
    if clock_running(node):
        callback()
        return True
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    timer = None

    def poll() -> None:
        if timer is None or timer.is_canceled() or not clock_running(node):
            return
        timer.cancel()
        node.destroy_timer(timer)
        callback()

    timer = node.create_timer(POLL_PERIOD, poll, clock=steady)
    return False
