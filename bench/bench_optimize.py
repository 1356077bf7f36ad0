"""Planning time of the method 'optimized' (prints a table; no assertions).

Run: ``source setup.sh && python bench/bench_optimize.py`` (``--quick``: the paper casing
with the fast options only). The cell check of the default cell is built once per casing
(its PyBullet world holds the casing) and shared by both option sets, as a caller of
``plan_scan(..., cell_check=...)`` would.
"""
import argparse
import math
import time

from casescan_planner.core.casing import casing_from_parameters, paper_casing
from casescan_planner.core.plan import PlanOptions
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import optimize as op
from casescan_scanner_sim.core.cell_check import SimCellCheck


def main() -> None:
    """Time optimize_plan on three casings with the default and the fast options."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true',
                    help='the paper casing with the fast options only')
    args = ap.parse_args()
    scanner = paper_scanner()
    fast = op.OptimizeOptions(window_step=math.radians(15.0), sector_modes=('side',),
                              sample_step=0.08, iterations=2)
    casings = [('paper', paper_casing(with_features=True))]
    if not args.quick:
        casings += [('R0 0.40 H 0.45 b 4',
                     casing_from_parameters(0.40, 0.45, math.radians(4.0), 0.004,
                                            with_features=True)),
                    ('R0 0.46 H 0.70 b 10',
                     casing_from_parameters(0.46, 0.70, math.radians(10.0), 0.004,
                                            with_features=True))]
    runs = [('fast', fast)] if args.quick else [('default', op.OptimizeOptions()),
                                                ('fast', fast)]
    print('| casing | options | time s | poses | postures | turns | mode | verified |')
    print('|---|---|---|---|---|---|---|---|')
    for name, casing in casings:
        cell = SimCellCheck(casing)
        try:
            for label, opts in runs:
                rep = op.OptimizeReport()
                t0 = time.perf_counter()
                plan = op.optimize_plan(casing, scanner, cell, PlanOptions(surfaces='both'),
                                        opts=opts, report=rep)
                dt = time.perf_counter() - t0
                print(f'| {name} | {label} | {dt:.1f} | {len(plan)} | {plan.posture_count} | '
                      f'{rep.positioner_turns} | {rep.mode} | {rep.verified} |', flush=True)
        finally:
            cell.close()


if __name__ == '__main__':
    main()
