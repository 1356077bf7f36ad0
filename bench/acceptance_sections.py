"""Issue 14 acceptance, ROS-free: plan, simulate and report generated multi-section casings.

For every generated test part (:mod:`casescan_planner.core.testparts`) this script

1. builds the casing (the section list, or with ``--from-mesh`` the mesh written to an STL
   file and fitted back, :class:`~casescan_planner.core.casing.MeshCasing`),
2. plans it with a registered method (``optimized`` by default, ``plan.surfaces`` ``all``:
   both walls and the radial faces) for the default cell, timing the planning,
3. runs the plan through the simulator's frame-by-frame executor with the demo session's
   models (:func:`casescan_bringup.coverage_study.demo_sim_parameters`: Embree laser with
   stereo visibility on the casing mesh, tracker, IK, collisions),
4. reports the points with the session report (:func:`casescan_bringup.core.report.
   build_report`: coverage per surface and section on the design surface, wall thickness per
   section against the design) and writes it (``report.md``, ``summary.json``, figures) to
   ``<out>/<part>/``.

It prints one table row per part: sections, rings, postures, planned and simulated time,
planning time, coverage per surface (outer / inner / faces, over the whole surface and over
the part the plan has rings on), thickness error p95 off feature edges, collisions and
tracking losses; and writes the table to ``<out>/acceptance.md``.

Usage (after ``source setup.sh``; minutes per part on 2 cores, run it with ``nice``)::

    nice -n 10 python bench/acceptance_sections.py --out /tmp/acc [--parts cone_20deg ...]
        [--method optimized|model] [--point-rate 60000] [--from-mesh]
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np


def _fmt(v: Optional[float], scale: float = 100.0, digits: int = 2, unit: str = ' %') -> str:
    return 'n/a' if v is None else f'{scale * v:.{digits}f}{unit}'


def run_part(key: str, method: str, point_rate: Optional[float], out: Path,
             from_mesh: bool, surfaces: str) -> Dict[str, Any]:
    """Plan, simulate and report one generated part; return its table row."""
    from casescan_bringup.core.report import build_report, write_report
    from casescan_bringup.coverage_study import demo_sim_parameters
    from casescan_planner.core.casing import MeshCasing
    from casescan_planner.core.methods import make_cell_check
    from casescan_planner.core.plan import PlanOptions, plan_scan
    from casescan_planner.core.scanner import paper_scanner
    from casescan_planner.core.testparts import generated_part, write_test_parts
    from casescan_scanner_sim.core import executor as ex
    from casescan_scanner_sim.core.laser import LaserScanner

    part = generated_part(key)
    casing: Any = part.casing
    if from_mesh:
        folder = Path(tempfile.mkdtemp(prefix=f'acc_{key}_'))
        path = write_test_parts(str(folder), [key], spacing=0.01, fmt='stl')[key]
        casing = MeshCasing.from_file(path)
    scanner = paper_scanner()
    cell = make_cell_check(casing)
    try:
        t0 = time.perf_counter()
        plan = plan_scan(casing, scanner, PlanOptions(method=method, surfaces=surfaces),
                         cell_check=cell)
        t_plan = time.perf_counter() - t0
        sim = demo_sim_parameters()
        rate = float(point_rate or sim['point_rate'])
        mesh = plan.casing.mesh(float(sim['casing.mesh_spacing']))
        laser = LaserScanner(mesh, plan.scanner or scanner)
        options = ex.ExecutorOptions(
            seed=int(sim['seed']), unreachable=str(sim['unreachable']),
            noise=bool(sim['noise']), point_rate=rate,
            collision_margin=float(sim['collision_margin']),
            collision_stride=int(sim['collision_stride']),
            tracker_stride=int(sim['tracker_stride']))
        t1 = time.perf_counter()
        try:
            run = ex.ScanExecutor(plan, cell.layout, laser, cell.tracker, cell.kin, cell.world,
                                  options=options)
            chunks = [f.points for f in run.frames() if len(f.points)]
        finally:
            laser.close()
        t_sim = time.perf_counter() - t1
    finally:
        cell.close()
    pts = np.concatenate(chunks).astype(float) if chunks else np.zeros((0, 3))
    st = run.stats
    status = [{'state': 2, 'sim_time': float(st.simulated_duration),
               'tracking_losses': int(st.tracking_losses), 'collisions': len(st.collisions),
               'unreachable': len(st.unreachable), 'message': str(st.state)}]
    t2 = time.perf_counter()
    rep = build_report(pts, casing, plan=plan, status=status, spacing=0.002, tolerance=0.001,
                       cell=0.005, extra={'acceptance': {'part': key, 'method': method,
                                                         'point_rate': rate,
                                                         'planning_time_s': t_plan,
                                                         'simulation_wall_s': t_sim}})
    folder = out / key
    folder.mkdir(parents=True, exist_ok=True)
    t_rep = time.perf_counter() - t2
    s = rep.summary
    cov = s.get('coverage', {})
    th = (s.get('thickness') or {}).get('sections') or {}
    p95 = [t['off_feature_edges']['p95_abs_m'] for t in th.values()
           if t['off_feature_edges'].get('p95_abs_m') is not None]
    row = {
        'part': key, 'casing': type(casing).__name__,
        'sections': len(casing.profile.sections), 'rings': len(plan.rings),
        'postures': int(plan.posture_count), 'planned_s': float(plan.estimated_duration),
        'simulated_s': float(st.simulated_duration), 'planning_s': t_plan,
        'simulation_wall_s': t_sim, 'report_s': t_rep, 'points': int(len(pts)),
        'coverage': {w: (c['reconstruction_rate'], c.get('planned_rate'))
                     for w, c in cov.items()},
        'thickness_p95_max_m': max(p95) if p95 else None,
        'collisions': len(st.collisions), 'tracking_losses': int(st.tracking_losses),
        'unreachable': len(st.unreachable), 'left_out': list(plan.left_out),
    }
    (folder / 'acceptance_row.json').write_text(json.dumps(row, indent=1))
    write_report(rep, folder, ply=False)
    return row


def closing_table(rows: Sequence[Dict[str, Any]]) -> str:
    """Return the closing-note table (Markdown)."""
    lines = ['| part | casing | sections | rings | postures | planned [s] | simulated [s] | '
             'planning [s] | outer | inner | faces | thickness p95 [µm] | collisions | '
             'tracking losses |', '|' + '---|' * 14]
    for r in rows:
        def cov(w: str) -> str:
            c = r['coverage'].get(w)
            if c is None:
                return 'n/a'
            whole, planned = c
            return _fmt(whole) + ('' if planned is None else f' ({_fmt(planned)} planned)')
        lines.append(f"| {r['part']} | {r['casing']} | {r['sections']} | {r['rings']} | "
                     f"{r['postures']} | {r['planned_s']:.1f} | {r['simulated_s']:.1f} | "
                     f"{r['planning_s']:.1f} | {cov('outer')} | {cov('inner')} | "
                     f"{cov('face')} | {_fmt(r['thickness_p95_max_m'], 1e6, 1, '')} | "
                     f"{r['collisions']} | {r['tracking_losses']} |")
    return '\n'.join(lines) + '\n'


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the acceptance on the chosen parts; exit 0 when every part ran."""
    from casescan_planner.core.testparts import PART_NAMES
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', type=Path, required=True)
    p.add_argument('--parts', nargs='*', default=list(PART_NAMES), choices=PART_NAMES)
    p.add_argument('--method', default='optimized')
    p.add_argument('--surfaces', default='all')
    p.add_argument('--point-rate', type=float, default=None)
    p.add_argument('--from-mesh', action='store_true',
                   help='plan the STL mesh of each part (fitted back) instead of its section list')
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows: List[Dict[str, Any]] = []
    failed = 0
    for key in args.parts:
        t = time.perf_counter()
        try:
            rows.append(run_part(key, args.method, args.point_rate, args.out, args.from_mesh,
                                 args.surfaces))
        except Exception as exc:                    # report and go on with the next part
            failed += 1
            print(f'{key}: FAILED after {time.perf_counter() - t:.0f} s: '
                  f'{type(exc).__name__}: {exc}', flush=True)
            continue
        print(closing_table(rows[-1:]).splitlines()[-1], flush=True)
        print(f'  left out: {rows[-1]["left_out"]}', flush=True)
    text = closing_table(rows)
    (args.out / 'acceptance.md').write_text(text)
    print(text)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
