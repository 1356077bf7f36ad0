"""Texts printed at the end of a test run (tables of cases), also from pytest-xdist workers.

The main pytest process makes a folder and names it in ``CASESCAN_TEST_REPORTS`` before the
workers start (they inherit it); :func:`emit_report` writes one file there, and the main
process prints every file in its terminal summary. Without the variable (code run outside
pytest) :func:`emit_report` prints to stdout.
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Optional

ENV = 'CASESCAN_TEST_REPORTS'
_owned: Optional[Path] = None


def open_reports() -> Path:
    """Make the reports folder of this run (idempotent) and name it in the environment."""
    global _owned
    if _owned is None:
        if os.environ.get(ENV) and Path(os.environ[ENV]).is_dir():
            return Path(os.environ[ENV])   # a parent run owns it
        _owned = Path(tempfile.mkdtemp(prefix='casescan-test-reports-'))
        os.environ[ENV] = str(_owned)
    return _owned


def emit_report(name: str, text: str) -> None:
    """Hand ``text`` to the end-of-run summary under ``name`` (a later text replaces it).

    Under pytest-xdist each worker keeps its own text (its first line names the worker).

    :param name: a short name (file name characters are replaced).
    """
    folder = os.environ.get(ENV)
    if not folder or not Path(folder).is_dir():
        print(text)
        return
    safe = re.sub(r'[^\w.-]+', '_', name)
    worker = os.environ.get('PYTEST_XDIST_WORKER', '')
    if worker:  # each worker ran a part of the cases: one text per worker
        first, _, rest = text.partition('\n')
        text = f'{first} (pytest-xdist worker {worker})' + (f'\n{rest}' if rest else '')
        safe += f'.{worker}'
    (Path(folder) / f'{safe}.md').write_text(text + '\n')


def collected() -> list[str]:
    """Return the texts emitted so far, in name order."""
    folder = os.environ.get(ENV)
    if not folder or not Path(folder).is_dir():
        return []
    return [p.read_text().rstrip('\n') for p in sorted(Path(folder).glob('*.md'))]


def close_reports() -> None:
    """Remove the folder this process made (if any)."""
    global _owned
    if _owned is not None:
        shutil.rmtree(_owned, ignore_errors=True)
        if os.environ.get(ENV) == str(_owned):
            del os.environ[ENV]
        _owned = None
