"""The one node ``main()``: the stop signals end a node with 0, start-up errors with its code.

A second stop signal cuts the node's drain short; repeats of the parent-death signal (Linux
sends one per thread of a dying parent) do not."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from casescan_common.core.processes import PARENT_DEATH_SIGNAL, ChildProcess
from casescan_common.testing import ros_environment

NODE = '''
import sys
from rclpy.node import Node
from casescan_common.node import run_node

class Boom(ValueError):
    pass

class Probe(Node):
    def __init__(self):
        super().__init__('casescan_main_probe')
        if sys.argv[1] == 'fail':
            raise Boom('bad start-up value')
        self.create_timer(0.05, lambda: print('spinning\\n', end='', flush=True))
        if sys.argv[1] == 'exit5':  # the node asks for exit code 5 and stops itself
            self.exit_code = 5
            self.create_timer(0.3, self.context.try_shutdown)

def close(node):
    print('closed', node.get_name(), flush=True)

def drain(node, hurry):  # 'drain' mode: a drain of 1.5 s unless a second signal hurries it
    done = 'hurried' if hurry.wait(1.5) else 'full'
    sys.stdout.write(f'drain {done}\\n')  # one write: the timer prints meanwhile
    sys.stdout.flush()

sys.exit(run_node(Probe, label='probe', errors=(Boom,), error_code=4, error_prefix='bad: ',
                  close=close, drain=drain if sys.argv[1] == 'drain' else None,
                  args=sys.argv[:1]))
'''


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT, signal.SIGHUP],
                         ids=['SIGTERM', 'SIGINT', 'SIGHUP'])
def test_signal_ends_the_node_cleanly(sig) -> None:
    child = ChildProcess([sys.executable, '-c', NODE, 'run'], ros_environment())
    end = time.monotonic() + 30
    while 'spinning' not in child.output():
        assert child.running() and time.monotonic() < end, child.output()
        time.sleep(0.05)
    assert child.stop(sig, timeout=10.0) == 0, child.output()
    assert 'closed casescan_main_probe' in child.output()
    assert 'Traceback' not in child.output()


def _spinning(mode: str) -> ChildProcess:
    child = ChildProcess([sys.executable, '-c', NODE, mode], ros_environment())
    end = time.monotonic() + 30
    while 'spinning' not in child.output():
        assert child.running() and time.monotonic() < end, child.output()
        time.sleep(0.05)
    return child


@pytest.mark.parametrize('first, second, drain', [
    (signal.SIGTERM, signal.SIGTERM, 'hurried'),
    (signal.SIGINT, signal.SIGTERM, 'hurried'),
    (PARENT_DEATH_SIGNAL, PARENT_DEATH_SIGNAL, 'full'),
    (PARENT_DEATH_SIGNAL, signal.SIGTERM, 'hurried')],
    ids=['SIGTERM-SIGTERM', 'SIGINT-SIGTERM', 'parent-death-repeated', 'parent-death-SIGTERM'])
def test_second_signal_cuts_the_drain_short(first, second, drain) -> None:
    child = _spinning('drain')
    child.proc.send_signal(first)
    time.sleep(0.3)  # delivered one by one (a signal still pending absorbs its repeat)
    child.proc.send_signal(second)  # well within the 1.5 s drain
    try:
        code = child.proc.wait(20.0)
    finally:
        child.stop(timeout=5.0)
    out = child.output()
    assert code == 0, out
    assert f'drain {drain}' in out and 'closed casescan_main_probe' in out, out
    assert 'Traceback' not in out


def test_start_up_error_gives_its_exit_code_and_one_line() -> None:
    out = subprocess.run([sys.executable, '-c', NODE, 'fail'], env=ros_environment(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 4
    assert out.stderr.strip() == 'probe: bad: bad start-up value'


def test_a_node_sets_its_exit_code() -> None:
    out = subprocess.run([sys.executable, '-c', NODE, 'exit5'], env=ros_environment(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 5, out.stderr
    assert 'closed casescan_main_probe' in out.stdout
    assert 'Traceback' not in out.stderr
