#!/usr/bin/env python3
"""Benchmark: memory (RSS) of the simulator with a large mesh casing.

For each mesh size (the paper casing with features meshed to about ``--triangles``, default
the node's own 5 mm mesh and about 500,000 triangles) a fresh child process does what
``scanner_sim_node`` does with ``casing.mesh_file``: loads the STL through
``casing_from_parameters``, builds the PyBullet world (``SimWorld``) and the Embree laser,
plans the casing (method ``model``, outer and inner walls) and simulates ``--sim-seconds``
of the session at the scanner's full 480,000 points/s. The child reads its resident set
(``VmRSS``) and peak (``VmHWM``) from ``/proc/self/status`` after every stage; the table
prints them side by side for the mesh sizes (goal: peak < 1.5 GB with 500k triangles).

    source setup.sh && python bench/bench_memory.py [--triangles 209000 500000]
        [--sim-seconds 20]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from typing import Dict, List

CHILD = r'''
import json, sys, time
def rss():
    out = {}
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(('VmRSS:', 'VmHWM:')):
                out[line.split(':')[0]] = int(line.split()[1]) / 1024.0
    return out
stages = [('python + imports', None)]
import numpy as np
from casescan_planner.core.casing import casing_from_parameters
from casescan_planner.core.plan import PlanOptions, plan_scan
from casescan_planner.core.scanner import paper_scanner
from casescan_scanner_sim.core import executor as ex
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.core.kinematics import OPWKinematics
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.core.world import SimWorld
path, sim_seconds = sys.argv[1], float(sys.argv[2])
rows = [('imports', rss(), 0.0)]
t0 = time.perf_counter()
casing = casing_from_parameters(0.425, 0.60, 0.0, 0.004, mesh_file=path)
mesh = casing.mesh()
rows.append(('mesh loaded + cone fit', rss(), time.perf_counter() - t0))
layout = default_cell()
t0 = time.perf_counter()
world = SimWorld(layout, mesh)
rows.append(('PyBullet world', rss(), time.perf_counter() - t0))
t0 = time.perf_counter()
laser = LaserScanner(mesh, paper_scanner())
rows.append(('Embree laser', rss(), time.perf_counter() - t0))
t0 = time.perf_counter()
plan = plan_scan(casing, paper_scanner(), PlanOptions(method='model', surfaces='both'))
rows.append(('plan (model, both walls)', rss(), time.perf_counter() - t0))
options = ex.ExecutorOptions(point_rate=480000.0, seed=1, unreachable='skip',
                             positioner_mode='follow')
runner = ex.ScanExecutor(plan, layout, laser, TrackerModel.from_cell(layout),
                         OPWKinematics(), world, options=options)
t0 = time.perf_counter()
points = 0
for fr in runner.frames():
    points += fr.points.shape[0]
    if fr.sim_time >= sim_seconds:
        break
rows.append((f'{sim_seconds:.0f} s simulated at 480k points/s ({points / 1e6:.1f} M points)',
             rss(), time.perf_counter() - t0))
print(json.dumps({'faces': int(len(mesh.faces)), 'rows': rows}))
'''


def mesh_file(target: int, folder: str) -> str:
    """Write the paper casing with features meshed to about ``target`` triangles as STL."""
    from bench_laser import mesh_near
    from casescan_planner.core.casing import paper_casing
    mesh, _ = mesh_near(paper_casing(with_features=True), target)
    path = os.path.join(folder, f'casing_{len(mesh.faces)}.stl')
    mesh.export(path)
    return path


def main(argv: List[str] = None) -> int:
    """Measure every mesh size in its own process and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--triangles', type=int, nargs='+', default=[208710, 500000])
    ap.add_argument('--sim-seconds', type=float, default=20.0)
    args = ap.parse_args(argv)
    results: List[Dict] = []
    with tempfile.TemporaryDirectory(prefix='casescan_mem_') as tmp:
        for target in args.triangles:
            path = mesh_file(target, tmp)
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, '-c', CHILD, path, str(args.sim_seconds)],
                                 capture_output=True, text=True)
            if out.returncode != 0:
                print(out.stderr[-3000:], file=sys.stderr)
                return 1
            res = json.loads(out.stdout.strip().splitlines()[-1])
            res['wall'] = time.perf_counter() - t0
            res['stl_mb'] = os.path.getsize(path) / 2 ** 20
            results.append(res)
    print('simulator memory (child process per mesh: load STL, world, laser, plan, simulate);'
          ' MiB, peak = VmHWM; goal: peak < 1536 MiB with a 500k-triangle casing')
    head = f'{"stage":<48}' + ''.join(f'{str(r["faces"]) + " tri RSS":>16}{"peak":>8}{"s":>7}'
                                      for r in results)
    print(head)
    for i, (stage, _, _) in enumerate(results[0]['rows']):
        line = f'{stage if len(stage) <= 48 else stage[:45] + "...":<48}'
        for r in results:
            _, mem, dt = r['rows'][i]
            line += f'{mem["VmRSS"]:16.0f}{mem["VmHWM"]:8.0f}{dt:7.2f}'
        print(line)
    for r in results:
        peak = r['rows'][-1][1]['VmHWM']
        print(f'{r["faces"]} triangles: STL {r["stl_mb"]:.0f} MiB, peak {peak:.0f} MiB, '
              f'child wall {r["wall"]:.1f} s')
    if len(results) > 1:
        a, b = results[0], results[-1]
        print(f'peak ratio {b["faces"]} / {a["faces"]} triangles: '
              f'{b["rows"][-1][1]["VmHWM"] / a["rows"][-1][1]["VmHWM"]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
