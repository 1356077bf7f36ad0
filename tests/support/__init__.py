"""Helpers of the system tests under ``tests/`` (importable as ``support``; see pytest.ini).

The fixtures and the node-process helpers every test uses live in
:mod:`casescan_common.testing`; this package holds what only the cross-package tests need:
:mod:`support.reliability` (node stacks, parameter services, bags, stray-process checks).
"""
