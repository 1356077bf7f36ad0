"""The one ``main()`` of every casescan node: init, spin, clean stop on SIGINT and SIGTERM.

SIGINT and SIGTERM both end the process with exit code 0 and no traceback (rclpy's handlers
shut the context down, which ends the spin with ``ExternalShutdownException``, or Python's
SIGINT handler raises ``KeyboardInterrupt``). An error the node's constructor raises for bad
start-up parameters is printed as one line and gives the node's error exit code.
"""
from __future__ import annotations

import signal
import sys
from typing import Callable, Optional, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def run_node(make_node: Callable[[], Node], *, label: str,
             errors: tuple[type[BaseException], ...] = (), error_code: int = 1,
             error_prefix: str = '', executor: Optional[Callable[[], Executor]] = None,
             close: Optional[Callable[[Node], None]] = None,
             args: Optional[Sequence[str]] = None) -> int:
    """Create the node, spin it until SIGINT/SIGTERM, destroy it; return the exit code.

    :param make_node: builds the node (after ``rclpy.init``).
    :param label: prefix of the error line (the node name).
    :param errors: exception classes that mean "bad start-up parameters" (or a bag that
        cannot be created): printed as ``<label>: <error_prefix><message>``, exit code
        ``error_code``, no traceback.
    :param error_code: exit code for ``errors``.
    :param error_prefix: text between the label and the message.
    :param executor: builds the executor (default a ``SingleThreadedExecutor``).
    :param close: called with the node before the executor shuts down and the node is
        destroyed (stop worker threads, close files, print a summary).
    :param args: command line for ``rclpy.init`` (default ``sys.argv``).
    :returns: 0 after a clean stop, ``error_code`` after one of ``errors``.
    """
    # With SIGINT ignored (a process started from a background shell), Python would never
    # raise KeyboardInterrupt; rclpy's own handlers (ALL) cover SIGINT and SIGTERM.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.ALL)
    spinner = executor() if executor is not None else SingleThreadedExecutor()
    node: Optional[Node] = None
    code = 0
    try:
        node = make_node()
        spinner.add_node(node)
        spinner.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors as exc:
        print(f'{label}: {error_prefix}{exc}', file=sys.stderr)
        code = error_code
    except Exception:  # noqa: BLE001
        # A signal can shut the context down while the executor builds its wait set (an
        # RCLError or an invalid handle): that is the signal, not an error.
        if rclpy.ok():
            raise
    finally:
        if node is not None and close is not None:
            close(node)
        spinner.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
