"""Filter what C libraries print straight to the process's stdout / stderr.

Python's ``sys.stdout`` redirection does not see ``printf`` from a C extension: the text goes
to file descriptors 1 and 2. :func:`drop_native_lines` points both descriptors at temporary
files for the duration of a block, then writes everything captured back to the original
descriptors except the lines that match the given patterns. Output of other threads during
the block is therefore delayed, not lost.
"""
from __future__ import annotations

import contextlib
import ctypes
import os
import re
import sys
import tempfile
from typing import Iterator, Sequence


def _flush_c_streams() -> None:
    """``fflush(NULL)``: push what C's stdio still buffers to the descriptors."""
    with contextlib.suppress(OSError, AttributeError, TypeError):
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def drop_native_lines(patterns: Sequence[str]) -> Iterator[None]:
    """Drop the lines matching ``patterns`` from fd 1 and fd 2 while the block runs.

    :param patterns: regular expressions; a line is dropped when one matches at its start.
    :returns: a context manager.
    """
    regex = re.compile('|'.join(f'(?:{p})' for p in patterns)) if patterns else None
    saved = []
    captures = []
    _flush_c_streams()
    for stream, fd in ((sys.stdout, 1), (sys.stderr, 2)):
        try:
            if stream is not None:
                stream.flush()
            saved.append((fd, os.dup(fd)))
        except (OSError, ValueError):      # no such descriptor (e.g. a daemon)
            continue
        capture = tempfile.TemporaryFile()
        os.dup2(capture.fileno(), fd)
        captures.append((fd, capture))
    try:
        yield
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        _flush_c_streams()
        for fd, original in saved:
            os.dup2(original, fd)
            os.close(original)
        for fd, capture in captures:
            capture.seek(0)
            data = capture.read()
            capture.close()
            if not data:
                continue
            kept = [line for line in data.splitlines(keepends=True)
                    if regex is None or not regex.match(line.decode('utf-8', 'replace'))]
            if kept:
                os.write(fd, b''.join(kept))
