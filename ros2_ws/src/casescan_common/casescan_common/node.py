"""The one ``main()`` of every casescan node: init, spin, clean stop on SIGINT, SIGTERM, SIGHUP.

The stop signals (:data:`STOP_SIGNALS`: Ctrl-C, ``kill``, the terminal closed, the parent's
death) are caught by Python handlers that do nothing themselves; the signal number reaches a
helper thread through ``signal.set_wakeup_fd`` at once, also while the main thread waits inside
rcl. That thread runs the node's optional *drain* (the recorder keeps receiving what was
published before the signal) and then shuts the context down, which ends the spin. A second
signal during the drain cuts it short (not a repeat of the parent-death signal). No
``KeyboardInterrupt`` is ever raised, so no frame (a ``__del__`` in the middle of rclpy's
teardown) is interrupted, and every stop is exit code 0 with no traceback.

An error the node's constructor raises for bad start-up parameters is printed as one line and
gives the node's error exit code. A node may ask for another exit code: it sets its attribute
``exit_code`` and shuts its context down (the recorder after it closed its bag on a full disk).
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any, Callable, Optional, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from casescan_common.core.processes import PARENT_DEATH_SIGNAL

#: Signals that stop a node cleanly: interrupt (Ctrl-C), terminate, hang-up (terminal closed),
#: and the parent-death signal of the session runner's children
#: (:data:`~casescan_common.core.processes.PARENT_DEATH_SIGNAL`, whose repeats are ignored).
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, PARENT_DEATH_SIGNAL)

#: A drain: called in a helper thread with the node and an event that is set when a second
#: signal asks to stop at once; it returns when the node may stop (bounded by the node).
Drain = Callable[[Any, threading.Event], None]


def _ignore(_signum: int, _frame: Any) -> None:
    """Python-level handler of the stop signals: the work is done by :class:`StopSignals`."""


class StopSignals:
    """Hands the stop signals to ``on_signal`` in a helper thread, as soon as they arrive.

    Install from the main thread (``signal.set_wakeup_fd`` requires it).

    :param on_signal: called (in the helper thread ``casescan-signals``) with each signal's
        name, in order of arrival.
    :param signals: the signals to catch.
    """

    def __init__(self, on_signal: Callable[[str], None],
                 signals: Sequence[int] = STOP_SIGNALS) -> None:
        """Prepare (nothing installed until :meth:`install`)."""
        self.on_signal = on_signal
        self.signals = tuple(signals)
        self._old: dict[int, Any] = {}
        self._old_fd = -1
        self._read_fd = self._write_fd = -1
        self._thread: Optional[threading.Thread] = None

    def install(self) -> None:
        """Catch the signals and start the helper thread."""
        self._read_fd, self._write_fd = os.pipe()
        os.set_blocking(self._write_fd, False)
        self._old_fd = signal.set_wakeup_fd(self._write_fd, warn_on_full_buffer=False)
        for sig in self.signals:
            self._old[sig] = signal.signal(sig, _ignore)
        self._thread = threading.Thread(target=self._run, name='casescan-signals', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            try:
                data = os.read(self._read_fd, 64)
            except OSError:
                return
            if not data:
                return
            for number in data:
                if number in self.signals:
                    self.on_signal(signal.Signals(number).name)

    def uninstall(self) -> None:
        """Give the signals their previous handlers back and end the helper thread."""
        if self._thread is None:
            return
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        signal.set_wakeup_fd(self._old_fd)
        os.close(self._write_fd)  # the helper reads end-of-file and returns
        self._thread.join(1.0)
        os.close(self._read_fd)
        self._thread = None


def run_node(make_node: Callable[[], Node], *, label: str,
             errors: tuple[type[BaseException], ...] = (), error_code: int = 1,
             error_prefix: str = '', executor: Optional[Callable[[], Executor]] = None,
             close: Optional[Callable[[Node], None]] = None,
             drain: Optional[Drain] = None,
             args: Optional[Sequence[str]] = None) -> int:
    """Create the node, spin it until a stop signal, destroy it; return the exit code.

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
    :param drain: run at the first stop signal, while the node still spins (see
        :data:`Drain`); None stops at once.
    :param args: command line for ``rclpy.init`` (default ``sys.argv``).
    :returns: 0 after a clean stop, ``error_code`` after one of ``errors``, or the node's
        ``exit_code`` attribute when it set one.
    """
    node: Optional[Node] = None
    hurry = threading.Event()
    drained = threading.Event()
    lock = threading.Lock()
    stopping: list[str] = []

    def stop_after_drain(current: Node) -> None:
        try:
            drain(current, hurry)  # type: ignore[misc]
        finally:
            drained.set()
            rclpy.try_shutdown()

    def on_signal(name: str) -> None:
        with lock:
            if name == PARENT_DEATH_SIGNAL.name and name in stopping:
                return  # Linux repeats it as the threads of the dead parent end
            stopping.append(name)
            first = len(stopping) == 1
            current = node
        if name == PARENT_DEATH_SIGNAL.name:
            print(f'{label}: the process that started it ended ({name}): stopping',
                  file=sys.stderr)
        if not first:
            print(f'{label}: {name} after {stopping[0]}: stopping at once', file=sys.stderr)
            hurry.set()
        elif drain is not None and current is not None:
            threading.Thread(target=stop_after_drain, args=(current,), name='casescan-drain',
                             daemon=True).start()
        else:
            rclpy.try_shutdown()

    signals = StopSignals(on_signal)
    signals.install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    spinner = executor() if executor is not None else SingleThreadedExecutor()
    code = 0
    try:
        built = make_node()
        with lock:
            node = built
            early = bool(stopping)
        if early:  # a signal arrived while the node was being built
            rclpy.try_shutdown()
        spinner.add_node(built)
        spinner.spin()
    except ExternalShutdownException:
        pass
    except errors as exc:
        print(f'{label}: {error_prefix}{exc}', file=sys.stderr)
        code = error_code
    except Exception:  # noqa: BLE001
        # A signal can shut the context down while the node is built or the executor builds
        # its wait set (an RCLError or an invalid handle): that is the signal, not an error.
        if rclpy.ok():
            raise
    finally:
        if stopping and drain is not None and not drained.is_set():
            print(f'{label}: stopped before the drain ended', file=sys.stderr)
        hurry.set()
        if node is not None and close is not None:
            close(node)
        spinner.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        signals.uninstall()
    if code == 0 and node is not None:
        code = int(getattr(node, 'exit_code', 0) or 0)
    return code
