"""Whole sessions of the runner for system tests: a small config, the runner as a process.

:func:`session_config` writes a runner config with a one-ring casing (quick) from the installed
``session.yaml``; :class:`SessionRun` starts ``casescan_bringup session`` on it, reads its
output as it comes (also through a pseudo-terminal, to hang it up like a closed terminal),
waits for a line, and ends it (bounded).
"""
from __future__ import annotations

import json
import os
import pty
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import yaml

from casescan_common.testing import executable_path, ros_environment

#: The casing of the quick sessions: the paper's cone cut to 0.27 m (one ring, ~120 poses).
ONE_RING = dict(bottom_radius=0.425, height=0.27, cone_angle=0.12435499454676144,
                wall_thickness=0.004, with_features=False)
#: Options of a quick session: outer wall, 20,000 points/s, as fast as possible.
QUICK = ('--surfaces', 'outer', '--point-rate', '20000', '--time-scale', '0')


def session_config(directory: Path, recorder: Optional[dict[str, Any]] = None,
                   **session: Any) -> Path:
    """Write a runner config with the :data:`ONE_RING` casing; return its path.

    :param directory: where to write ``session.yaml``.
    :param recorder: entries of ``session.recorder`` to set.
    :param session: entries of ``session`` to set.
    """
    from casescan_bringup.session import share_dir

    config = yaml.safe_load((share_dir() / 'session.yaml').read_text())
    config['casings']['one_ring'] = dict(ONE_RING)
    config['session']['casing'] = 'one_ring'
    config['session'].update(session)
    config['session']['recorder'].update(recorder or {})
    path = Path(directory) / 'session.yaml'
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(config))
    return path


class SessionRun:
    """The session runner as a process of this test, its output read as it comes.

    :param config: runner config (see :func:`session_config`).
    :param out: the session folder.
    :param args: more runner options (default :data:`QUICK`).
    :param terminal: run it on a pseudo-terminal of its own (its controlling terminal:
        :meth:`hang_up` closes it), else with pipes.
    """

    def __init__(self, config: Path, out: Path, args: Sequence[str] = QUICK,
                 terminal: bool = False) -> None:
        """Start the runner."""
        self.out = Path(out)
        self.argv = [str(executable_path('casescan_bringup', 'session')), '--config',
                     str(config), '--out', str(out), *args]
        self.lines: list[str] = []
        self._lock = threading.Lock()
        self._code: Optional[int] = None
        self._fd: Optional[int] = None
        env = ros_environment()
        if terminal:
            pid, fd = pty.fork()
            if pid == 0:  # the child: session leader on the terminal; exec the runner
                try:
                    os.execve(self.argv[0], self.argv, env)
                finally:
                    os._exit(127)
            self.pid, self._fd = pid, fd
            self.proc: Optional[subprocess.Popen] = None
            self._reader = threading.Thread(target=self._read_fd, daemon=True)
        else:
            self.proc = subprocess.Popen(self.argv, env=env, stdout=subprocess.PIPE,
                                         stderr=subprocess.STDOUT, text=True,
                                         start_new_session=True)
            self.pid = self.proc.pid
            self._reader = threading.Thread(target=self._read_pipe, daemon=True)
        self.started = time.monotonic()
        self._reader.start()

    def _add(self, text: str) -> None:
        with self._lock:
            self.lines.extend(text.replace('\r', '\n').splitlines())

    def _read_pipe(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self._add(line)

    def _read_fd(self) -> None:
        buf = b''
        while True:
            try:
                data = os.read(self._fd, 4096) if self._fd is not None else b''
            except OSError:  # EIO once the runner and the terminal are gone
                data = b''
            if not data:
                break
            buf += data
            if b'\n' in buf or b'\r' in buf:
                text, _, buf = buf.replace(b'\r', b'\n').rpartition(b'\n')
                self._add(text.decode(errors='replace'))
        if buf:
            self._add(buf.decode(errors='replace'))

    def output(self) -> str:
        """Everything the runner printed so far (stdout and stderr)."""
        with self._lock:
            return '\n'.join(self.lines)

    def poll(self) -> Optional[int]:
        """Exit code once the runner ended (negative: killed by that signal), else None."""
        if self._code is None:
            if self.proc is not None:
                self._code = self.proc.poll()
            else:
                pid, status = os.waitpid(self.pid, os.WNOHANG)
                if pid:
                    self._code = os.waitstatus_to_exitcode(status)
        return self._code

    def wait_for(self, text: str, timeout: float) -> None:
        """Wait until a line of the output contains ``text``.

        :raises AssertionError: when the runner ends first or after ``timeout`` s.
        """
        end = time.monotonic() + timeout
        while text not in self.output():
            assert self.poll() is None, f'the runner ended ({self.poll()}) before ' \
                f'{text!r}:\n{self.output()[-4000:]}'
            assert time.monotonic() < end, f'no {text!r} within {timeout} s:\n' \
                f'{self.output()[-4000:]}'
            time.sleep(0.05)

    def pids(self) -> dict[str, int]:
        """label -> pid of the runner's children (``pids.json``)."""
        return json.loads((self.out / 'pids.json').read_text())

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the runner."""
        os.kill(self.pid, sig)

    def hang_up(self) -> None:
        """Close the runner's terminal (the kernel sends it SIGHUP)."""
        assert self._fd is not None, 'not started on a terminal'
        fd, self._fd = self._fd, None
        os.close(fd)

    def finish(self, timeout: float) -> int:
        """Wait (bounded) for the runner's end; kill it (and fail) after ``timeout`` s.

        :returns: its exit code.
        :raises AssertionError: when it did not end in time.
        """
        end = time.monotonic() + timeout
        while self.poll() is None:
            if time.monotonic() > end:
                self.kill()
                raise AssertionError(f'the runner did not end within {timeout} s:\n'
                                     f'{self.output()[-4000:]}')
            time.sleep(0.05)
        self._reader.join(5)
        return int(self._code)

    def kill(self) -> None:
        """SIGKILL the runner (its process group) and reap it."""
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        end = time.monotonic() + 10
        while self.poll() is None and time.monotonic() < end:
            time.sleep(0.05)
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
