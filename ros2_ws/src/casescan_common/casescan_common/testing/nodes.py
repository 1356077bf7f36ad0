"""Node executables as processes of a test: start as ``ros2 run`` would, wait, stop, output."""
from __future__ import annotations

import os
import signal
import time
from typing import Any, Mapping, Optional, Sequence

from casescan_common.core.processes import ChildProcess
from casescan_common.core.ros_args import ros_args
from casescan_common.executables import executable_path
from casescan_common.testing.domain import ros_environment
from casescan_common.testing.rosnode import RosTestNode


class NodeProcess(ChildProcess):
    """A node executable running as a subprocess of a test, its output collected in memory.

    :param argv: command line.
    :param env: environment (see :func:`~casescan_common.testing.domain.ros_environment`).
    """

    def __init__(self, argv: Sequence[str], env: dict[str, str]) -> None:
        """Start the process (own session, default signal dispositions)."""
        super().__init__(argv, env)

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

        A non-zero exit prints the process output (pytest shows it with a failing test).

        :returns: the exit code (negative: killed by that signal number).
        """
        code = super().stop(sig, timeout)
        if code != 0:
            print(f'--- {self.argv[0]} exited with {code}; its output:\n'
                  f'{self.output()[-6000:]}')
        return code


def node_argv(package: str, executable: str, *, namespace: str = '',
              params: Optional[Mapping[str, Any]] = None, params_files: Sequence[str] = (),
              ros_args_extra: Sequence[str] = (), args: Sequence[str] = ()) -> list[str]:
    """Return the command line of a node executable (``lib/<package>/<executable>``).

    :param args: arguments before ``--ros-args``.
    :param ros_args_extra: ``--ros-args`` arguments before the namespace and parameters.
    """
    return [str(executable_path(package, executable)), *args,
            *ros_args(namespace=namespace, params_files=params_files, params=params,
                      extra=ros_args_extra)]


def start_node(package: str, executable: str, *, namespace: str = '',
               params: Optional[Mapping[str, Any]] = None, params_files: Sequence[str] = (),
               ros_args_extra: Sequence[str] = (), args: Sequence[str] = (),
               env: Optional[dict[str, str]] = None) -> NodeProcess:
    """Start a node executable as ``ros2 run`` would, in this test's ROS domain.

    :param env: extra environment variables.
    """
    return NodeProcess(node_argv(package, executable, namespace=namespace, params=params,
                                 params_files=params_files, ros_args_extra=ros_args_extra,
                                 args=args), ros_environment(env))
