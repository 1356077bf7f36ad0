"""Test support of casescan: a ROS domain per test process, rclpy test nodes, node processes.

Every package's ``test/conftest.py`` (and the repository's root ``conftest.py``) takes the
fixtures and the start-up hook from :mod:`casescan_common.testing.plugin`, so the tests run
alike under ``make test`` (pytest from the repository root) and under ``colcon test`` (pytest
from each package's source directory). Helpers for test code:

- :func:`~.domain.ros_environment`: environment of a child process (this test process's
  ``ROS_DOMAIN_ID``, localhost discovery);
- :class:`~.rosnode.RosTestNode`: an rclpy node in a context of its own, spun on demand;
- :class:`~.nodes.NodeProcess`, :func:`~.nodes.start_node`: node executables as processes;
- :func:`~casescan_common.executables.executable_path` (re-exported here);
- :func:`~.reports.emit_report`: a text (a table of cases) printed at the end of the run;
- :func:`~.disks.small_tmpfs`, :func:`~.disks.fill_to`: a small disk for full-disk tests.
"""
from casescan_common.executables import executable_path
from casescan_common.testing.disks import fill_to, free_bytes, small_tmpfs
from casescan_common.testing.domain import claim_domain, ros_environment
from casescan_common.testing.nodes import NodeProcess, node_argv, start_node
from casescan_common.testing.reports import emit_report
from casescan_common.testing.rosnode import RosTestNode

__all__ = ['NodeProcess', 'RosTestNode', 'claim_domain', 'emit_report', 'executable_path',
           'fill_to', 'free_bytes', 'node_argv', 'ros_environment', 'small_tmpfs',
           'start_node']
