"""A small disk for tests of full-disk behaviour: a tmpfs of a given size, mounted for a test.

Mounting needs root (or ``CAP_SYS_ADMIN``); where it is not permitted the test is skipped with
the reason. The tmpfs is unmounted when the context ends (lazily, so a process that still has
a file open there does not keep it mounted).
"""
from __future__ import annotations

import contextlib
import os
import subprocess
from pathlib import Path
from typing import Iterator

import pytest


def free_bytes(path: Path) -> int:
    """Free bytes for an unprivileged writer on the file system holding ``path``."""
    st = os.statvfs(path)
    return int(st.f_bavail) * int(st.f_frsize)


@contextlib.contextmanager
def small_tmpfs(where: Path, size_mib: int) -> Iterator[Path]:
    """Mount a ``size_mib`` MiB tmpfs on ``where`` (created) for the ``with`` block.

    :param where: mount point (an empty directory, created when missing).
    :param size_mib: size of the file system, MiB.
    :returns: the mount point.
    :raises pytest.skip.Exception: when mounting is not permitted here.
    """
    where = Path(where)
    where.mkdir(parents=True, exist_ok=True)
    try:
        out = subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={int(size_mib)}m', 'tmpfs',
                              str(where)], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f'cannot mount a tmpfs for the full-disk test: {exc}')
    if out.returncode != 0:
        pytest.skip('cannot mount a tmpfs for the full-disk test (needs root or '
                    f'CAP_SYS_ADMIN): {out.stderr.strip() or out.stdout.strip()}')
    try:
        yield where
    finally:
        subprocess.run(['umount', '-l', str(where)], capture_output=True, timeout=30)


def fill_to(where: Path, free: int) -> Path:
    """Write a filler file on the file system of ``where`` until ``free`` bytes are left.

    :returns: the filler file.
    """
    filler = Path(where) / 'filler.bin'
    excess = free_bytes(where) - int(free)
    block = b'\0' * 2**20
    with open(filler, 'ab') as f:
        while excess > 0:
            n = min(excess, len(block))
            f.write(block[:n])
            excess -= n
    return filler
