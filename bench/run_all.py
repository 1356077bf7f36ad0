"""Run the whole casescan benchmark suite and print each benchmark's table (``make bench``).

Every benchmark prints its figures and the ratios measured side by side in the same run. The
goals they are measured against are those of issue 7 (planning, laser frames, whole session,
PointCloud2 transport, memory). Each benchmark runs as its own process, so one failing does not
hide the others; the exit code is non-zero when any failed.

    source setup.sh && python bench/run_all.py [--quick] [--only NAME ...]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: (name, script, arguments for a full run, arguments for --quick)
BENCHES = [
    ('planner', 'bench_planner.py', [], []),
    ('kinematics', 'bench_kinematics.py', [], []),
    ('laser', 'bench_laser.py', [], ['--quick', '--repeat', '3']),
    ('session', 'bench_session.py', [], ['--rates', '60000', '--max-sim-time', '120']),
    ('recorder', 'bench_recorder.py', ['--seconds', '20'], ['--seconds', '5']),
    ('graph', 'bench_graph.py', [], ['--rows', 'full-rate', '--fraction', '0.1',
                                     '--repeat', '1']),
    ('optimize', 'bench_optimize.py', [], []),
    ('sections', 'bench_sections.py', [], ['--parts', 'cone_20deg', '--methods', 'model']),
    ('memory', 'bench_memory.py', [], ['--sim-seconds', '5']),
]


def main() -> int:
    """Run the selected benchmarks one after another; print a closing overview."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--quick', action='store_true', help='shorter runs of each benchmark')
    parser.add_argument('--only', nargs='+', choices=[b[0] for b in BENCHES],
                        help='run only these benchmarks')
    args = parser.parse_args()
    overview = []
    for name, script, full, quick in BENCHES:
        if args.only and name not in args.only:
            continue
        print(f'\n===== {name} ({script}) =====', flush=True)
        start = time.monotonic()
        code = subprocess.call([sys.executable, str(HERE / script)]
                               + (quick if args.quick else full))
        overview.append((name, code, time.monotonic() - start))
    print('\n===== overview =====')
    print(f'{"benchmark":<12} {"exit":>4} {"wall s":>8}')
    for name, code, wall in overview:
        print(f'{name:<12} {code:>4} {wall:>8.1f}')
    return 0 if all(code == 0 for _, code, _ in overview) else 1


if __name__ == '__main__':
    sys.exit(main())
