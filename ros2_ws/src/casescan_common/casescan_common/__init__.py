"""Plumbing shared by the casescan packages.

- :mod:`casescan_common.node`: the one ``main()`` of every node (:func:`~.node.run_node`).
- :mod:`casescan_common.params`: parameters declared from a table of
  :class:`~casescan_common.core.params.ParamSpec` (the table also renders the reference page).
- :mod:`casescan_common.executables`: ``lib/<package>/<executable>`` as ``ros2 run`` finds it.
- :mod:`casescan_common.core.processes`, :mod:`casescan_common.core.ros_args`: child
  processes (start, stop) and their ``--ros-args`` command lines (ROS-free).
- :mod:`casescan_common.testing`: the pytest fixtures of every package's tests.
"""
