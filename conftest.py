"""Shared pytest fixtures of casescan: a ROS domain per test run, rclpy test nodes, node processes.

Every test process claims a ROS_DOMAIN_ID of its own (a lock file in the temp directory), sets
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and passes both to every process it starts, so that
parallel test runs never see each other and DDS discovery stays on this machine.
"""
from __future__ import annotations

import fcntl
import os
import random
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import pytest

ROOT = Path(__file__).resolve().parent
DOMAIN_RANGE = range(1, 101)
_domain_lock: Optional[Any] = None


def _claim_domain() -> int:
    """Claim a free ROS domain id with an exclusive lock file; keep it for this process.

    :returns: the domain id, 1..100.
    :raises RuntimeError: when every domain id is taken.
    """
    global _domain_lock
    preset = os.environ.get('CASESCAN_TEST_DOMAIN_ID')
    ids = [int(preset)] if preset else random.sample(list(DOMAIN_RANGE), len(DOMAIN_RANGE))
    lock_dir = Path(tempfile.gettempdir()) / 'casescan-ros-domains'
    lock_dir.mkdir(exist_ok=True)
    for domain in ids:
        handle = open(lock_dir / f'{domain}.lock', 'w')
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        _domain_lock = handle
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100 (all locked by other test runs)')


def pytest_configure(config: pytest.Config) -> None:
    """Set the ROS environment of this test process before any test imports rclpy."""
    os.environ['ROS_DOMAIN_ID'] = str(_claim_domain())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    os.environ['PYTHONUNBUFFERED'] = '1'


@pytest.fixture(scope='session', autouse=True)
def ros_domain() -> int:
    """ROS_DOMAIN_ID claimed for this pytest process."""
    return int(os.environ['ROS_DOMAIN_ID'])


class RosTestNode:
    """An rclpy node in a context of its own, spun on demand by the test.

    :param name: node name.
    """

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout: float = 0.05) -> None:
        """Process at most one pending callback, waiting up to ``timeout`` s."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, duration: float) -> None:
        """Spin for ``duration`` seconds of wall time."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin until ``predicate()`` is true or ``timeout`` s have passed.

        :returns: the last value of the predicate.
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def wait_future(self, future: Any, timeout: float = 10.0) -> Any:
        """Spin until an rclpy future is done; return its result.

        :raises TimeoutError: when it is not done within ``timeout`` s.
        """
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'future not done within {timeout} s')
        return future.result()

    def call(self, client: Any, request: Any, timeout: float = 10.0) -> Any:
        """Call a service once it is available and return the response.

        :raises TimeoutError: when the service does not appear or answer in time.
        """
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f'service {client.srv_name} not available within {timeout} s')
        return self.wait_future(client.call_async(request), timeout)

    def node_names(self) -> set[str]:
        """Fully qualified names of the nodes currently in the ROS graph."""
        return {
            (ns.rstrip('/') + '/' + name) for name, ns in
            self.node.get_node_names_and_namespaces()
        }

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros_node(request: pytest.FixtureRequest) -> Iterator[RosTestNode]:
    """Give one test a fresh rclpy test node in a context of its own."""
    name = 'casescan_test_' + ''.join(c if c.isalnum() else '_' for c in request.node.name)[:40]
    test_node = RosTestNode(name)
    try:
        yield test_node
    finally:
        test_node.close()


def ros_environment(extra: Optional[dict[str, str]] = None) -> dict[str, str]:
    """Environment for a child process: this test's ROS domain, localhost discovery.

    :param extra: variables to add or override.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = os.environ['ROS_DOMAIN_ID']
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    if extra:
        env.update(extra)
    return env


def executable_path(package: str, executable: str) -> Path:
    """Resolve ``lib/<package>/<executable>`` through the ament index, as ``ros2 run`` does.

    :raises FileNotFoundError: when the package is not in the index or has no such executable.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise FileNotFoundError(f'package {package!r} not in the ament index') from exc
    path = prefix / 'lib' / package / executable
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise FileNotFoundError(f'no executable {path}')
    return path


def _param_arg(name: str, value: Any) -> str:
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, (list, tuple)):
        text = '[' + ','.join(_yaml_scalar(v) for v in value) + ']'
    else:
        text = _yaml_scalar(value)
    return f'{name}:={text}'


def _yaml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def _default_signals() -> None:
    """Give a child the default SIGINT/SIGTERM dispositions (like ``env --default-signal``).

    Processes started from a background script inherit an ignored SIGINT; a user's terminal
    does not, and the tests must see what the user sees.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class NodeProcess:
    """A node executable running as a subprocess, with its output collected.

    :param argv: command line.
    :param env: environment.
    """

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.argv = argv
        self.proc = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            start_new_session=True, preexec_fn=_default_signals)
        self._chunks: list[bytes] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in iter(self.proc.stdout.readline, b''):
            self._chunks.append(line)

    def output(self) -> str:
        """Everything the process printed so far (stdout and stderr)."""
        return b''.join(self._chunks).decode(errors='replace')

    def running(self) -> bool:
        """Whether the process is still running."""
        return self.proc.poll() is None

    def wait_for_node(self, name: str, timeout: float = 20.0) -> None:
        """Wait until a node with fully qualified ``name`` is in the ROS graph.

        :raises TimeoutError: with the process output when it does not appear.
        :raises RuntimeError: when the process exits first.
        """
        fq = name if name.startswith('/') else '/' + name
        probe = RosTestNode('casescan_probe_%d' % os.getpid())
        try:
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if not self.running():
                    raise RuntimeError(
                        f'{self.argv[0]} exited with {self.proc.returncode}:\n{self.output()}')
                if fq in probe.node_names():
                    return
                probe.spin_once(0.1)
            raise TimeoutError(f'node {fq} did not appear in {timeout} s:\n{self.output()}')
        finally:
            probe.close()

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 10.0) -> int:
        """Send ``sig`` and wait for the exit; kill after ``timeout`` s.

        :returns: the exit code (negative: killed by that signal number).
        """
        if self.running():
            try:
                os.kill(self.proc.pid, sig)
            except ProcessLookupError:
                pass
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._reader.join(2)
        if self.proc.returncode != 0:
            # Shown by pytest with the failing test's captured output.
            print(f'--- {self.argv[0]} exited with {self.proc.returncode}; its output:\n'
                  f'{self.output()[-6000:]}')
        return self.proc.returncode


@pytest.fixture
def launch_node() -> Iterator[Callable[..., NodeProcess]]:
    """Start node executables (as ``ros2 run`` would); stop all of them at teardown.

    The factory takes ``(package, executable, *, namespace='', params=None, ros_args=None,
    env=None, args=None)``; ``params`` is a dict of parameter values (``-p name:=value``).
    Teardown fails the test if a started process does not stop on SIGTERM.
    """
    started: list[NodeProcess] = []

    def factory(package: str, executable: str, *, namespace: str = '',
                params: Optional[dict[str, Any]] = None, ros_args: Optional[list[str]] = None,
                env: Optional[dict[str, str]] = None,
                args: Optional[list[str]] = None) -> NodeProcess:
        argv = [str(executable_path(package, executable))] + list(args or [])
        extra = list(ros_args or [])
        if namespace:
            extra += ['-r', f'__ns:={namespace}']
        for key, value in (params or {}).items():
            extra += ['-p', _param_arg(key, value)]
        if extra:
            argv += ['--ros-args'] + extra
        proc = NodeProcess(argv, ros_environment(env))
        started.append(proc)
        return proc

    yield factory
    survivors = []
    for proc in started:
        if proc.running():
            proc.stop(signal.SIGTERM, 10.0)
        if proc.proc.returncode == -signal.SIGKILL:
            survivors.append(proc.argv[0])
    assert not survivors, f'processes did not stop on SIGTERM and were killed: {survivors}'
