"""A ROS_DOMAIN_ID of its own for every test process, and the environment of its children.

The domain is claimed with an exclusive lock file in the temp directory and kept for the
life of the process, so concurrent test runs (and pytest-xdist workers) never see each other;
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery on this machine.
"""
from __future__ import annotations

import fcntl
import os
import random
import tempfile
from pathlib import Path
from typing import IO, Optional

DOMAIN_RANGE = range(1, 101)
_lock: Optional[IO[str]] = None
_domain: Optional[int] = None


def claim_domain() -> int:
    """Claim a free ROS domain id for this process (idempotent: the same id on every call).

    ``CASESCAN_TEST_DOMAIN_ID`` picks the id to claim.

    :returns: the domain id, 1..100.
    :raises RuntimeError: when every domain id is locked by other test processes.
    """
    global _lock, _domain
    if _domain is not None:
        return _domain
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
        _lock, _domain = handle, domain
        return domain
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..100 (all locked by other test runs)')


def configure_environment() -> int:
    """Set this process's ROS environment (before any test imports rclpy); return the domain."""
    domain = claim_domain()
    os.environ['ROS_DOMAIN_ID'] = str(domain)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    os.environ['PYTHONUNBUFFERED'] = '1'
    return domain


def ros_environment(extra: Optional[dict[str, str]] = None) -> dict[str, str]:
    """Environment for a child process: this test's ROS domain, localhost discovery.

    :param extra: variables to add or override.
    """
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(configure_environment())
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    if extra:
        env.update(extra)
    return env
