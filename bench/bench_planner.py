"""Benchmark of the casescan planner: planning time of the paper casing and of a mesh casing.

Run: ``source setup.sh && python bench/bench_planner.py``. Prints a table; goals: paper casing
(core plan_scan, Table 4 options) < 5 ms median, 500k-triangle mesh casing (load + fit + plan)
< 2 s.
"""
import math
import os
import statistics
import sys
import tempfile
import time

from casescan_planner.core.casing import ConeCasing, MeshCasing, paper_casing
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.scanner import paper_scanner


def _median_ms(fn, runs: int) -> float:
    """Return the median wall time of ``fn()`` over ``runs`` runs, ms."""
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(times)


def main() -> int:
    """Run the benchmark and print the table."""
    scanner = paper_scanner()
    casing = paper_casing()
    rows = []
    plan_scan(casing, scanner, paper_options(4))  # warm-up (imports, caches)
    rows.append(('paper casing, Table 4 (outer), core', _median_ms(
        lambda: plan_scan(casing, scanner, paper_options(4)), 200), 5.0))
    rows.append(('paper casing, model, outer+inner, core', _median_ms(
        lambda: plan_scan(casing, scanner, PlanOptions(method='model', surfaces='both')),
        100), 5.0))
    # A featured paper-size casing meshed to about 500k triangles.
    big = ConeCasing(0.425, 0.60, math.atan(1 / 8), 0.004, features=casing.features)
    mesh = big.mesh(spacing=0.00296)  # 498,320 faces (core/cone_mesh.py)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, 'casing.stl')
        mesh.export(path)

        def mesh_job():
            mc = MeshCasing.from_file(path)
            plan_scan(mc, scanner, PlanOptions(method='model', surfaces='both'))
        rows.append((f'mesh casing {len(mesh.faces)} triangles: load + fit + plan',
                     _median_ms(mesh_job, 3), 2000.0))
    print(f'{"case":60s} {"median ms":>10s} {"goal ms":>8s}  ok')
    ok = True
    for name, ms, goal in rows:
        ok &= ms < goal
        print(f'{name:60s} {ms:10.2f} {goal:8.0f}  {"yes" if ms < goal else "NO"}')
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
