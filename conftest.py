"""pytest set-up of the whole repository (``make test``): casescan's shared test support.

The hook and fixtures (``ros_domain``, ``ros_node``, ``launch_node``) come from
:mod:`casescan_common.testing.plugin`, as in every package's ``test/conftest.py``; helpers for
test code are in :mod:`casescan_common.testing` (node processes, test nodes, environment) and,
for the system tests under ``tests/``, in the ``support`` package (``tests/support``).
"""
from casescan_common.testing.plugin import *  # noqa: F401,F403
