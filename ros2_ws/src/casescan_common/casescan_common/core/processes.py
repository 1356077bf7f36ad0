"""Child processes of casescan (node executables started by the session runner and the tests).

ROS-free. A :class:`ChildProcess` runs in a session of its own (so a signal to the parent's
process group does not reach it and a kill of its group reaches all of its threads' helpers),
starts with the default SIGINT/SIGTERM dispositions, and sends its output either to a log file
or to an in-memory buffer. :func:`stop_process` is the one way to stop one: a signal, a bounded
wait, then SIGKILL of its process group. :func:`parent_death_signal` makes a child end with the
process that started it, also when that one is killed (``SIGKILL`` leaves no time to stop
anything).
"""
from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import threading
from collections import deque
from pathlib import Path
from typing import IO, Callable, Optional, Sequence

#: Seconds to wait for a process after SIGKILL of its group.
KILL_WAIT = 5.0
#: ``prctl`` option of Linux: the signal a process gets when its parent thread ends.
PR_SET_PDEATHSIG = 1
#: The signal of :func:`parent_death_signal` by default: one of its own, not ``SIGTERM``,
#: because Linux sends it again each time the child is handed to another thread of a dying
#: multi-threaded parent (a killed runner: one signal per thread ending), and a repeated
#: ``SIGTERM`` means "stop at once" to a node (:func:`casescan_common.node.run_node` stops
#: on this one like on ``SIGTERM`` and ignores its repeats).
PARENT_DEATH_SIGNAL = signal.SIGUSR1


def default_signals() -> None:
    """Give a child the default SIGINT/SIGTERM dispositions (like ``env --default-signal``).

    Processes started from a background script inherit an ignored SIGINT; a user's terminal
    does not, and a node must stop on both signals whoever started it. Runs in the child
    between fork and exec (``preexec_fn``).
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def parent_death_signal(sig: int = PARENT_DEATH_SIGNAL) -> Callable[[], None]:
    """Return a ``preexec`` that makes the child get ``sig`` when this process ends.

    The child asks Linux for ``sig`` at its parent's death (``prctl(PR_SET_PDEATHSIG)``), so
    a parent that is killed (``SIGKILL``, out of memory) takes its children with it; a node
    stops on the default :data:`PARENT_DEATH_SIGNAL` as on ``SIGTERM`` (the recorder drains
    and closes its bag), any other program ends by its default action. Should the parent
    have died between fork and ``prctl``, the child ends at once. Linux sends the signal when
    the *thread* that started the child ends, and again at each further thread end of a
    dying parent: start children from a thread that lives as long as the process (the main
    thread), and take a repeat as the same death. Elsewhere than Linux it does nothing.

    :param sig: signal the child receives.
    :returns: the function to run in the child between fork and exec (call it in the parent
        process, which it records as the parent).
    """
    parent = os.getpid()

    def preexec() -> None:
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        except (OSError, AttributeError):  # no prctl: not Linux
            return
        if os.getppid() != parent:  # the parent is already gone
            os._exit(128 + int(sig))
    return preexec


def stop_process(proc: subprocess.Popen, sig: int = signal.SIGTERM,
                 timeout: float = 10.0) -> int:
    """Send ``sig``, wait for the exit; SIGKILL the process group after ``timeout`` s.

    :param proc: the process (started with ``start_new_session=True`` for the group kill to
        reach only it and its own children).
    :param sig: signal to send first.
    :param timeout: s to wait after ``sig``.
    :returns: the exit code (negative: ended by that signal number, ``-9`` when killed).
    """
    if proc.poll() is None:
        try:
            os.kill(proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(KILL_WAIT)
    return proc.returncode


class ChildProcess:
    """A process in a session of its own, its output in a log file or collected in memory.

    :param argv: command line.
    :param env: environment.
    :param log: file for stdout and stderr; None collects them in memory (:meth:`output`).
    :param preexec: run in the child before exec, after :func:`default_signals` (e.g. a
        parent-death signal); None for nothing more.
    """

    def __init__(self, argv: Sequence[str], env: dict[str, str], log: Optional[Path] = None,
                 preexec: Optional[Callable[[], None]] = None) -> None:
        """Start the process."""
        self.argv = list(argv)
        self.log = Path(log) if log is not None else None
        self._handle: Optional[IO[bytes]] = open(self.log, 'wb') if self.log else None
        self._chunks: list[bytes] = []

        def before_exec() -> None:
            default_signals()
            if preexec is not None:
                preexec()
        self.proc = subprocess.Popen(
            self.argv, env=env, stdout=self._handle or subprocess.PIPE,
            stderr=subprocess.STDOUT, start_new_session=True, preexec_fn=before_exec)
        self._reader: Optional[threading.Thread] = None
        if self._handle is None:
            self._reader = threading.Thread(target=self._read, daemon=True)
            self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in iter(self.proc.stdout.readline, b''):
            self._chunks.append(line)

    @property
    def pid(self) -> int:
        """Process id."""
        return self.proc.pid

    @property
    def returncode(self) -> Optional[int]:
        """Exit code once it ended, else None."""
        return self.proc.poll()

    def running(self) -> bool:
        """Whether the process is still running."""
        return self.proc.poll() is None

    def output(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        if self.log is not None:
            if self._handle is not None and not self._handle.closed:
                self._handle.flush()
            try:
                return self.log.read_text(errors='replace')
            except OSError:
                return ''
        return b''.join(self._chunks).decode(errors='replace')

    def tail(self, lines: int = 15) -> str:
        """Return the last ``lines`` lines of its output."""
        return '\n'.join(deque(self.output().splitlines(), maxlen=lines))

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Stop it with :func:`stop_process`; close its log.

        :returns: the exit code.
        """
        code = stop_process(self.proc, sig, timeout)
        if self._reader is not None:
            self._reader.join(2)
        if self._handle is not None and not self._handle.closed:
            self._handle.close()
        return code
