"""Planning time of the method 'optimized' (prints a table; no assertions).

Run: ``source setup.sh && python bench/bench_optimize.py``.
"""
import math
import time

from casescan_planner.core.casing import casing_from_parameters, paper_casing
from casescan_planner.core.plan import PlanOptions
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import optimize as op
from casescan_scanner_sim.core.cell import default_cell


def main() -> None:
    """Time optimize_plan on three casings with the default and the fast options."""
    scanner = paper_scanner()
    layout = default_cell()
    fast = op.OptimizeOptions(window_step=math.radians(15.0), sector_modes=('side',),
                              sample_step=0.08, iterations=2)
    casings = [('paper', paper_casing(with_features=True)),
               ('R0 0.40 H 0.45 b 4',
                casing_from_parameters(0.40, 0.45, math.radians(4.0), 0.004, with_features=True)),
               ('R0 0.46 H 0.70 b 10',
                casing_from_parameters(0.46, 0.70, math.radians(10.0), 0.004,
                                       with_features=True))]
    print('| casing | options | time s | poses | postures | turns | mode | verified |')
    print('|---|---|---|---|---|---|---|---|')
    for name, casing in casings:
        for label, opts in (('default', op.OptimizeOptions()), ('fast', fast)):
            rep = op.OptimizeReport()
            t0 = time.perf_counter()
            plan = op.optimize_plan(casing, scanner, layout, PlanOptions(surfaces='both'),
                                    opts=opts, report=rep)
            dt = time.perf_counter() - t0
            print(f'| {name} | {label} | {dt:.1f} | {len(plan)} | {plan.posture_count} | '
                  f'{rep.positioner_turns} | {rep.mode} | {rep.verified} |')


if __name__ == '__main__':
    main()
