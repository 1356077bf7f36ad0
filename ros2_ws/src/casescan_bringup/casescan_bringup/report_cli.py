"""``casescan-report BAG_DIR``: the coverage and wall-thickness report of a recorded session.

Needs no ROS: the bag is read with rosbags (a bag left unclosed by a killed recorder is
recovered first). Writes ``summary.json``, ``report.md``, PNG figures and ``points.ply``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Optional, Sequence, TextIO

from .core.report import summary_rows
from .errors import BringupError
from .session_bag import report_from_bag


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'not a number: {text!r}') from None
    if not (value > 0 and value < float('inf')):
        raise argparse.ArgumentTypeError(f'must be a finite number > 0, got {text}')
    return value


def parser() -> argparse.ArgumentParser:
    """Command-line parser of the report."""
    p = argparse.ArgumentParser(prog='casescan-report', description=__doc__.split('\n')[0])
    p.add_argument('bag', type=Path, help='rosbag2 directory of the session')
    p.add_argument('--out', type=Path, default=None,
                   help='output directory (default: <bag>/../report)')
    p.add_argument('--spacing', type=_positive, default=0.001,
                   help='design surface sample spacing, m (default 0.001)')
    p.add_argument('--tolerance', type=_positive, default=0.001,
                   help='a sample is covered with a measured point this close, m (default 0.001)')
    p.add_argument('--cell', type=_positive, default=0.005,
                   help='map cell size for uncovered regions and thickness, m (default 0.005)')
    p.add_argument('--no-ply', action='store_true', help='do not export the merged point cloud')
    return p


def print_table(rows: Sequence[tuple[str, str]], stream: Optional[TextIO] = None) -> None:
    """Print (quantity, value) rows as an aligned two-column table (default: stdout)."""
    stream = stream if stream is not None else sys.stdout
    width = max((len(k) for k, _ in rows), default=0)
    for key, value in rows:
        print(f'  {key:<{width}}  {value}', file=stream)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the report; 0 on success, 1 with a message on stderr on failure."""
    args = parser().parse_args(argv)
    try:
        report, files = report_from_bag(args.bag, args.out, spacing=args.spacing,
                                        tolerance=args.tolerance, cell=args.cell,
                                        ply=not args.no_ply)
    except BringupError as exc:
        print(f'casescan-report: error: {exc}', file=sys.stderr)
        return 1
    print_table(summary_rows(report.summary))
    print(f"report: {files['markdown']}")
    for name, path in files.items():
        if name != 'markdown':
            print(f'  {name}: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
