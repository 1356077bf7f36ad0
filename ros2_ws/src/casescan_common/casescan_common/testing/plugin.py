"""pytest plugin of casescan: the start-up hook and the fixtures every package's tests use.

Taken into a conftest with ``from casescan_common.testing.plugin import *`` (the root
``conftest.py`` and each package's ``test/conftest.py`` do), so it works from the repository
root and from a package directory (``colcon test``).

- ``ros_domain`` (autouse, session): the ROS_DOMAIN_ID claimed for this pytest process.
- ``ros_node``: a fresh :class:`~.rosnode.RosTestNode`; ``ros_node.node`` is the rclpy node.
- ``launch_node``: factory ``launch_node(package, executable, *, namespace='', params=None,
  ros_args=None, env=None, args=None)`` returning a started :class:`~.nodes.NodeProcess`;
  everything it started is stopped at teardown, and the test fails if a process had to be
  killed because it ignored SIGTERM.

Texts given to :func:`~casescan_common.testing.reports.emit_report` (tables of cases) are
printed at the end of the run, also from pytest-xdist workers.
"""
from __future__ import annotations

import signal
from typing import Any, Callable, Iterator, Optional

import pytest

from casescan_common.testing import reports
from casescan_common.testing.domain import configure_environment
from casescan_common.testing.nodes import NodeProcess, start_node
from casescan_common.testing.rosnode import RosTestNode

__all__ = ['launch_node', 'pytest_configure', 'pytest_terminal_summary', 'pytest_unconfigure',
           'ros_domain', 'ros_node']


def pytest_configure(config: pytest.Config) -> None:
    """Set the ROS environment of this test process before any test imports rclpy.

    The main process (not an xdist worker) also makes the folder of the end-of-run reports;
    the workers it starts inherit its name.
    """
    configure_environment()
    if not hasattr(config, 'workerinput'):
        reports.open_reports()


def pytest_terminal_summary(terminalreporter: Any, exitstatus: int,
                            config: pytest.Config) -> None:
    """Print the reports of the run (main process only)."""
    if hasattr(config, 'workerinput'):
        return
    for text in reports.collected():
        terminalreporter.write_line('')
        for line in text.splitlines():
            terminalreporter.write_line(line)


def pytest_unconfigure(config: pytest.Config) -> None:
    """Remove the reports folder (main process only)."""
    if not hasattr(config, 'workerinput'):
        reports.close_reports()


@pytest.fixture(scope='session', autouse=True)
def ros_domain() -> int:
    """ROS_DOMAIN_ID claimed for this pytest process."""
    return configure_environment()


@pytest.fixture
def ros_node(request: pytest.FixtureRequest) -> Iterator[RosTestNode]:
    """Give one test a fresh rclpy test node in a context of its own."""
    name = 'casescan_test_' + ''.join(c if c.isalnum() else '_' for c in request.node.name)[:40]
    test_node = RosTestNode(name)
    try:
        yield test_node
    finally:
        test_node.close()


@pytest.fixture
def launch_node() -> Iterator[Callable[..., NodeProcess]]:
    """Start node executables (as ``ros2 run`` would); stop all of them at teardown."""
    started: list[NodeProcess] = []

    def factory(package: str, executable: str, *, namespace: str = '',
                params: Optional[dict[str, Any]] = None, ros_args: Optional[list[str]] = None,
                env: Optional[dict[str, str]] = None,
                args: Optional[list[str]] = None) -> NodeProcess:
        proc = start_node(package, executable, namespace=namespace, params=params,
                          ros_args_extra=ros_args or (), args=args or (), env=env)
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
