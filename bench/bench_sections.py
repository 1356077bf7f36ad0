"""Planning time per generated multi-section casing (issue 14: ``optimized`` <= 30 s, 2 cores).

For every generated test part (:mod:`casescan_planner.core.testparts`) and every method asked
for, the part is planned (``plan.surfaces`` ``all``: both walls and the radial faces; the
default cell's check for ``optimized``) and the wall time of ``plan_scan`` is printed beside
the plan's size, side by side in one run: sections, rings, postures, the planned time (Eq. 18)
and what was left out. The goal is the issue's: ``optimized`` within 30 s per part on the
project's 2-core machine; the table says how far each part is from it.

    source setup.sh && nice -n 10 python bench/bench_sections.py [--parts ...]
        [--methods model optimized] [--from-mesh]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from typing import Any, List, Optional, Sequence

#: Issue 14's planning-time goal of ``optimized`` per casing, s.
GOAL_S = 30.0


def plan_part(key: str, method: str, from_mesh: bool) -> List[Any]:
    """Plan one part with one method; return its table row."""
    from casescan_planner.core.casing import MeshCasing
    from casescan_planner.core.methods import get_method, make_cell_check
    from casescan_planner.core.plan import PlanOptions, plan_scan
    from casescan_planner.core.scanner import paper_scanner
    from casescan_planner.core.testparts import generated_part, write_test_parts

    casing: Any = generated_part(key).casing
    t_load = 0.0
    if from_mesh:
        path = write_test_parts(tempfile.mkdtemp(prefix=f'bench_{key}_'), [key],
                                spacing=0.01)[key]
        t = time.perf_counter()
        casing = MeshCasing.from_file(path)
        t_load = time.perf_counter() - t
    cell = make_cell_check(casing) if get_method(method).needs_cell else None
    try:
        t = time.perf_counter()
        plan = plan_scan(casing, paper_scanner(), PlanOptions(method=method, surfaces='all'),
                         cell_check=cell)
        dt = time.perf_counter() - t
    finally:
        if cell is not None:
            cell.close()
    goal = f'{dt / GOAL_S:.2f}' if method == 'optimized' else '-'
    return [key, method, len(casing.profile.sections), len(plan.rings), plan.posture_count,
            f'{plan.estimated_duration:.1f}', f'{t_load:.1f}', f'{dt:.1f}', goal,
            len(plan.left_out)]


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Print the table; exit 1 when a part could not be planned."""
    from casescan_planner.core.testparts import PART_NAMES
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--parts', nargs='*', default=list(PART_NAMES), choices=PART_NAMES)
    p.add_argument('--methods', nargs='*', default=['model', 'optimized'])
    p.add_argument('--from-mesh', action='store_true',
                   help='plan the fitted STL mesh of each part instead of its section list')
    args = p.parse_args(argv)
    head = ['part', 'method', 'sections', 'rings', 'postures', 'planned T [s]',
            'mesh fit [s]', 'planning [s]', f'/ {GOAL_S:g} s goal', 'left out']
    print('| ' + ' | '.join(head) + ' |\n|' + '---|' * len(head), flush=True)
    failed = 0
    for key in args.parts:
        for method in args.methods:
            try:
                row = plan_part(key, method, args.from_mesh)
            except Exception as exc:                # report and go on
                failed += 1
                print(f'| {key} | {method} | FAILED: {type(exc).__name__}: {exc} |', flush=True)
                continue
            print('| ' + ' | '.join(str(v) for v in row) + ' |', flush=True)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
