"""Child processes: one stop path (signal, bounded wait, SIGKILL of the group), output, signals."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from casescan_common.core.processes import ChildProcess, stop_process

IGNORES_TERM = ('import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); '
                "print('ready', flush=True); time.sleep(60)")
WAITS = "import time; print('ready', flush=True); time.sleep(60)"


def wait_output(child: ChildProcess, text: str, timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while text not in child.output():
        assert time.monotonic() < end, child.output()
        time.sleep(0.02)


def test_sigterm_ends_a_well_behaved_child() -> None:
    child = ChildProcess([sys.executable, '-c', WAITS], dict(os.environ))
    wait_output(child, 'ready')
    assert child.stop(timeout=10.0) == -signal.SIGTERM
    assert not child.running()


def test_a_child_ignoring_sigterm_is_killed_with_its_group_after_the_timeout() -> None:
    # the child starts a grandchild in its own group; both must be gone after the kill
    code = ('import subprocess, sys, signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN)'
            f'; p = subprocess.Popen([sys.executable, "-c", {IGNORES_TERM!r}]); '
            "print('pid', p.pid, flush=True); time.sleep(60)")
    child = ChildProcess([sys.executable, '-c', code], dict(os.environ))
    wait_output(child, 'pid')
    grandchild = int(child.output().split()[1])
    start = time.monotonic()
    assert child.stop(timeout=0.5) == -signal.SIGKILL
    assert time.monotonic() - start < 5.0
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        try:
            os.kill(grandchild, 0)
        except ProcessLookupError:
            break
        time.sleep(0.05)
    else:
        raise AssertionError('grandchild survived the group kill')


def test_stop_of_an_ended_process_returns_its_code() -> None:
    proc = subprocess.Popen([sys.executable, '-c', 'raise SystemExit(3)'])
    proc.wait(10)
    assert stop_process(proc) == 3


def test_log_file_and_default_signal_dispositions(tmp_path) -> None:
    # started from a parent that ignores SIGINT (as a background shell does), the child still
    # has the default SIGINT disposition
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        child = ChildProcess([sys.executable, '-c', WAITS], dict(os.environ),
                             log=tmp_path / 'child.log')
    finally:
        signal.signal(signal.SIGINT, old)
    wait_output(child, 'ready')
    # Python's default SIGINT handler raised KeyboardInterrupt, then it died by SIGINT
    assert child.stop(signal.SIGINT, timeout=10.0) == -signal.SIGINT
    assert (tmp_path / 'child.log').read_text().startswith('ready')
    assert child.tail(1) == 'KeyboardInterrupt' and child.output().startswith('ready')


def _alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[-1].split()[0] != 'Z'
    except OSError:
        return False


#: A parent that starts a child (sleeping 60 s), with or without the parent-death signal,
#: prints the child's pid and waits to be killed.
PARENT = (
    'import sys, time\n'
    'from casescan_common.core.processes import ChildProcess, parent_death_signal\n'
    'pre = parent_death_signal() if sys.argv[1] == "pdeathsig" else None\n'
    f'c = ChildProcess([sys.executable, "-c", {WAITS!r}], {{}}, log=sys.argv[2], preexec=pre)\n'
    'print("child", c.pid, flush=True)\n'
    'time.sleep(60)\n')


@pytest.mark.parametrize('mode', ['pdeathsig', 'none'])
def test_parent_death_signal_ends_the_child_when_the_parent_is_killed(mode: str,
                                                                      tmp_path) -> None:
    """SIGKILL of the parent: the child gets the parent-death signal (ends) only with preexec."""
    parent = ChildProcess([sys.executable, '-c', PARENT, mode, str(tmp_path / 'child.log')],
                          dict(os.environ))
    wait_output(parent, 'child')
    child = int(parent.output().split()[1])
    assert _alive(child)
    os.kill(parent.pid, signal.SIGKILL)
    end = time.monotonic() + 5.0
    while _alive(child) and time.monotonic() < end:
        time.sleep(0.05)
    survived = _alive(child)
    if survived:
        os.kill(child, signal.SIGKILL)
    parent.stop(timeout=1.0)
    assert survived == (mode == 'none')
