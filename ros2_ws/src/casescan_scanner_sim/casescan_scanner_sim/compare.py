"""Paper vs model vs optimized: coverage, path, postures, time, tracking, collisions.

``python -m casescan_scanner_sim.compare [--full] [--spacing M] [--out DIR]`` plans the
paper's casing (features on, outer + inner walls) with the methods ``'paper'`` (Table 4),
``'model'`` (Eq. 10 bound) and ``'optimized'`` (:mod:`.core.optimize`) in the default cell,
estimates each plan's coverage with :mod:`.core.coverage_estimate` (``--full`` also runs
the frame-by-frame :class:`~.core.executor.ScanExecutor` and measures the recorded points
with the report's reconstruction rate), prints the table and writes
``docs/coverage_study.md`` and ``docs/img/coverage_study.png``.

Plans without a positioner yaw run with the casing fixed (``fixed``) and with the
turntable presenting every side to the robot (``follow``,
:func:`~.core.cell.positioner_yaw_facing`), as the simulator node would.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from casescan_scanner_sim.core import coverage_estimate as ce


@dataclass
class Row:
    """One line of the comparison.

    :param name: method and positioner mode.
    :param rate: estimated reconstruction rate per wall.
    :param rate_los: the same over the samples some line of sight reaches.
    :param losses: per wall, share lost per cause.
    :param path: Q, m.
    :param postures: N.
    :param planned: T of Eq. 18, s.
    :param simulated: duration of the robot program, s.
    :param tracking_losses: tracked -> untracked transitions along the scan moves.
    :param collisions: sampled poses in contact.
    :param unreachable: sampled poses without IK.
    :param full: executor results (``--full``): rate per wall, tracking losses,
        collisions, simulated duration.
    :param ring_stats: per ring pose statistics.
    :param by_ring: per wall, losses per ring height band.
    """

    name: str
    rate: Dict[str, float]
    rate_los: Dict[str, float]
    losses: Dict[str, Dict[str, float]]
    path: float
    postures: int
    planned: float
    simulated: float
    tracking_losses: int
    collisions: int
    unreachable: int
    full: Optional[Dict[str, Any]] = None
    ring_stats: List[Dict[str, Any]] = field(default_factory=list)
    by_ring: Dict[str, List[Dict[str, float]]] = field(default_factory=dict)


def _transitions(ok: np.ndarray, ring: np.ndarray) -> int:
    """Count True -> False transitions within rings."""
    n = 0
    for r in np.unique(ring):
        m = ok[ring == r]
        n += int(np.count_nonzero(m[:-1] & ~m[1:])) + (0 if m[0] else 1)
    return n


def _band_edges(plan: Any, surface: str, height: float) -> List[float]:
    hs = sorted(r.height for r in plan.rings if r.surface == surface)
    if not hs:
        return [0.0, height]
    mids = [0.5 * (a + b) for a, b in zip(hs[:-1], hs[1:])]
    return [0.0] + mids + [height + 1e-9]


def evaluate(name: str, plan: Any, yaw: np.ndarray, layout: Any, grid: ce.SurfaceGrid,
             models: Any, full: bool = False, full_spacing: float = 0.001) -> Row:
    """Estimate (and with ``full`` simulate) one plan.

    :param name: row name.
    :param plan: core scan plan.
    :param yaw: positioner yaw per pose, rad.
    :param layout: cell layout.
    :param grid: surface grid.
    :param models: :class:`~.core.optimize.CellModels`.
    :param full: run the executor too.
    :param full_spacing: design-sample spacing of the executor's coverage, m.
    :returns: the row.
    """
    from casescan_scanner_sim.core.optimize import program_duration
    planned = replace(plan, positioner_yaw=np.asarray(yaw, dtype=float))
    est = ce.estimate_coverage(planned, layout, grid, models.world, models.tracker,
                               models.kin)
    levels = {s: w.level for s, w in est.walls.items()}
    excl = ce.line_of_sight_exclusion(grid, levels)
    for s, w in est.walls.items():
        w.excluded = excl[s]
    m = est.masks
    height = float(getattr(plan.casing, 'height'))
    row = Row(name=name,
              rate={s: w.rate for s, w in est.walls.items()},
              rate_los={s: w.rate_reachable for s, w in est.walls.items()},
              losses={s: w.losses() for s, w in est.walls.items()},
              path=float(plan.path_length), postures=int(plan.posture_count),
              planned=float(plan.estimated_duration), simulated=program_duration(planned),
              tracking_losses=_transitions(m.tracked | ~m.robot_ok, est.samples.ring),
              collisions=int(np.count_nonzero(m.reachable & ~m.collision_free)),
              unreachable=int(np.count_nonzero(~m.reachable)), ring_stats=est.ring_stats,
              by_ring={s: w.losses_by_band(_band_edges(plan, s, height))
                       for s, w in est.walls.items()})
    if full:
        row.full = run_executor(planned, layout, models, full_spacing)
    return row


def run_executor(plan: Any, layout: Any, models: Any, spacing: float = 0.001
                 ) -> Dict[str, Any]:
    """Run the frame-by-frame executor and measure its points like the session report.

    :param plan: plan with ``positioner_yaw``.
    :param layout: cell layout.
    :param models: cell models (world, tracker, kinematics).
    :param spacing: design-sample spacing, m.
    :returns: ``rate`` per wall, ``tracking_losses``, ``collisions``, ``unreachable``,
        ``simulated`` s, ``state``, ``wall_time`` s.
    """
    from casescan_bringup.core.coverage import INNER, OUTER, classify_points, wall_coverage
    from casescan_planner.core.scanner import paper_scanner
    from casescan_scanner_sim.core import executor as ex
    from casescan_scanner_sim.core.laser import LaserScanner
    casing = plan.casing
    mesh = casing.mesh(0.005) if callable(getattr(casing, 'mesh', None)) else casing.mesh
    laser = LaserScanner(mesh, plan.scanner or paper_scanner())
    t0 = time.time()
    run = ex.ScanExecutor(plan, layout, laser, models.tracker, models.kin, models.world,
                          options=ex.ExecutorOptions(seed=1, abort_on_unreachable=False))
    chunks = [f.points for f in run.frames() if len(f.points)]
    laser.close()
    pts = np.concatenate(chunks).astype(float) if chunks else np.zeros((0, 3))
    labels = classify_points(pts, casing)
    rates = {}
    for surface, lab in (('outer', OUTER), ('inner', INNER)):
        rates[surface] = wall_coverage(pts[labels == lab], casing, surface,
                                       spacing=spacing).rate
    st = run.stats
    return dict(rate=rates, tracking_losses=int(st.tracking_losses),
                collisions=len(st.collisions), unreachable=len(st.unreachable),
                simulated=float(st.simulated_duration), state=st.state,
                wall_time=time.time() - t0, points=int(st.points))


def first_estimate(plan: Any, layout: Any, mesh: Any) -> List[ce.RingOcclusion]:
    """Issue's first estimate in a cell: casing fixed at yaw 0, tracker of the layout.

    :param plan: core scan plan.
    :param layout: cell.
    :param mesh: casing mesh.
    :returns: per ring.
    """
    return ce.ring_occlusion(plan, mesh, ce.tracker_in_workpiece(layout, 0.0))


def compare(full: bool = False, spacing: float = 0.002, layout: Any = None,
            casing: Any = None) -> Dict[str, Any]:
    """Plan and evaluate paper, model and optimized (see the module docstring).

    :param full: also run the executor for each plan.
    :param spacing: sample spacing of the estimate, m.
    :param layout: cell (default :func:`~.core.cell.default_cell`).
    :param casing: casing (default the paper's, features on).
    :returns: ``rows``, ``first`` (first estimate), ``optimize`` (report), timings.
    """
    from casescan_planner.core.casing import paper_casing
    from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
    from casescan_planner.core.scanner import paper_scanner
    from casescan_scanner_sim.core import optimize as op
    from casescan_scanner_sim.core.cell import default_cell
    layout = layout or default_cell()
    casing = casing or paper_casing(with_features=True)
    scanner = paper_scanner()
    models = op.CellModels(casing, layout)
    try:
        grid = ce.SurfaceGrid(casing, scanner, spacing=spacing)
        paper = plan_scan(casing, scanner, paper_options(4, surfaces='both'))
        model = plan_scan(casing, scanner, PlanOptions(method='model', surfaces='both'))
        t0 = time.time()
        rep = op.OptimizeReport()
        opt = op.optimize_plan(casing, scanner, layout, PlanOptions(surfaces='both'),
                               models=models, report=rep)
        t_opt = time.time() - t0
        rows = [
            evaluate('paper, casing fixed', paper, ce.plan_yaw(paper, layout, 'fixed'), layout,
                     grid, models, full),
            evaluate('paper, follow', paper, ce.plan_yaw(paper, layout, 'follow'), layout,
                     grid, models, full),
            evaluate('model, follow', model, ce.plan_yaw(model, layout, 'follow'), layout,
                     grid, models, full),
            evaluate('optimized', opt, opt.positioner_yaw, layout, grid, models, full),
        ]
        first = first_estimate(paper, layout, casing.mesh(0.005))
    finally:
        models.close()
    return dict(rows=rows, first=first, optimize=rep, optimize_time=t_opt, spacing=spacing,
                plan=opt)


def _pct(x: float) -> str:
    return f'{100.0 * x:.2f}'


def table(rows: Sequence[Row]) -> str:
    """Markdown table of the rows.

    :param rows: comparison rows.
    :returns: text.
    """
    full = any(r.full for r in rows)
    head = ['plan', 'outer %', 'inner %', 'outer % (LOS)', 'inner % (LOS)', 'Q m', 'N',
            'T planned s', 'T simulated s', 'tracking losses', 'contacts', 'unreachable']
    if full:
        head += ['sim outer %', 'sim inner %', 'sim tracking losses', 'sim collisions',
                 'sim unreachable', 'sim time s']
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        cells = [r.name, _pct(r.rate['outer']), _pct(r.rate['inner']),
                 _pct(r.rate_los['outer']), _pct(r.rate_los['inner']), f'{r.path:.3f}',
                 str(r.postures), f'{r.planned:.1f}', f'{r.simulated:.1f}',
                 str(r.tracking_losses), str(r.collisions), str(r.unreachable)]
        if full:
            f = r.full or {}
            rate = f.get('rate', {})
            cells += [_pct(rate.get('outer', 0.0)), _pct(rate.get('inner', 0.0)),
                      str(f.get('tracking_losses', '')), str(f.get('collisions', '')),
                      str(f.get('unreachable', '')), f"{f.get('simulated', 0.0):.1f}"]
        out.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(out)


def losses_table(rows: Sequence[Row]) -> str:
    """Markdown table: share of each wall lost per cause, per row and ring band."""
    out = ['| plan | wall | band z (m) | covered % | field % | shadow % | robot % | '
           'tracker % | no line of sight % |', '|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        for s, bands in r.by_ring.items():
            for b in bands:
                out.append(f"| {r.name} | {s} | {b['z0']:.2f}-{min(b['z1'], 9.99):.2f} | "
                           f"{_pct(b['rate'])} | {_pct(b['field'])} | {_pct(b['shadow'])} | "
                           f"{_pct(b['robot'])} | {_pct(b['tracker'])} | "
                           f"{_pct(b['excluded'])} |")
    return '\n'.join(out)


def ring_table(rows: Sequence[Row]) -> str:
    """Markdown table: per ring, shares of the sampled scan poses that fail and why."""
    out = ['| plan | ring | wall | poses | unreachable % | contact % | untracked % | '
           'main reason |', '|---|---|---|---|---|---|---|---|']
    for r in rows:
        for s in r.ring_stats:
            out.append(f"| {r.name} | {s['ring']} | {s['surface']} | {s['poses']} | "
                       f"{_pct(s['unreachable'])} | {_pct(s['colliding'])} | "
                       f"{_pct(s['untracked'])} | {s['reason'] or '-'} |")
    return '\n'.join(out)


def write_png(rows: Sequence[Row], path: str) -> str:
    """Bar chart of the estimated coverage per wall (and simulated with ``--full``).

    :param rows: comparison rows.
    :param path: PNG file.
    :returns: the path.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    x = np.arange(len(rows))
    w = 0.2
    walls = (('outer', 'outer (estimate)'), ('inner', 'inner (estimate)'))
    for k, (s, lab) in enumerate(walls):
        ax.bar(x + (k - 1.5) * w, [100 * r.rate[s] for r in rows], w, label=lab)
    if any(r.full for r in rows):
        for k, s in enumerate(('outer', 'inner')):
            ax.bar(x + (k + 0.5) * w, [100 * (r.full or {}).get('rate', {}).get(s, 0.0)
                                       for r in rows], w, label=f'{s} (executor)')
    ax.axhline(99.5, color='k', lw=0.8, ls='--', label='goal 99.5 %')
    ax.set_xticks(x)
    ax.set_xticklabels([r.name for r in rows], fontsize=8)
    ax.set_ylabel('reconstruction rate, %')
    ax.set_ylim(0, 102)
    ax.legend(fontsize=7, loc='lower right')
    ax.set_title('Paper casing with features, default cell')
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown(result: Dict[str, Any], png_name: str) -> str:
    """Render the study as Markdown.

    :param result: :func:`compare` result.
    :param png_name: PNG path relative to the Markdown file.
    :returns: text.
    """
    rows = result['rows']
    rep = result['optimize']
    first = result['first']
    lines = ['# Coverage study: paper vs model vs optimized', '',
             'Generated by `python -m casescan_scanner_sim.compare'
             + (' --full' if any(r.full for r in rows) else '') + '`; do not edit by hand.',
             '', 'Paper casing with features (4 mm wall, 2 mm pockets, ribs, 4 bosses), outer '
             'and inner walls, default cell (`default_cell()`). Coverage = share of the '
             f"design surface sampled every {result['spacing'] * 1000:.0f} mm that the "
             'fast estimate (`casescan_scanner_sim.core.coverage_estimate`) finds measured '
             'from a reachable, collision-free, tracked scan pose; "LOS" excludes the '
             'samples no line of sight can reach (reported as "no line of sight").',
             '', '## First estimate (issue 8)', '',
             'Straight lines from the tracker to the scanner positions along each ring of '
             "the paper's plan (casing fixed), against the casing mesh only:", '',
             '| ring | wall | scanner z (m) | positions | hidden % |', '|---|---|---|---|---|']
    for o in first:
        lines.append(f'| {o.ring} | {o.surface} | {o.scanner_height:.3f} | {o.positions} | '
                     f'{_pct(o.hidden)} |')
    lines += ['', '## Comparison', '', table(rows), '', f'![coverage]({png_name})', '',
              f"Optimized plan: mode `{rep.mode}`, {rep.positioner_turns} positioner turns, "
              f"verified = {rep.verified} (every sampled pose of every move reachable "
              'without contact, tracked on the scan moves), planning time '
              f"{result['optimize_time']:.1f} s. Presentation windows (world azimuth, deg):",
              '']
    for s in rep.rings:
        lines.append(f'- ring {s.ring} ({s.surface}): {math.degrees(s.window[0]):.0f} to '
                     f'{math.degrees(s.window[1]):.0f}, {s.sectors} sectors of '
                     f'{s.sides_per_sector} side(s), view flip {s.flip}')
    lines += ['', '## Where coverage is lost (estimate, share of each band)', '',
              losses_table(rows), '', '## Scan poses that fail, per ring', '',
              ring_table(rows), '']
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Command line entry point.

    :param argv: arguments (default ``sys.argv[1:]``).
    :returns: exit code.
    """
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--full', action='store_true', help='also run the frame-by-frame executor')
    ap.add_argument('--spacing', type=float, default=0.002, help='estimate sample spacing, m')
    ap.add_argument('--out', default='', help='docs directory (default: the repository docs/)')
    args = ap.parse_args(argv)
    if not (0.0005 <= args.spacing <= 0.01):
        print('--spacing must be in [0.0005, 0.01] m', file=sys.stderr)
        return 2
    result = compare(full=args.full, spacing=args.spacing)
    print(table(result['rows']))
    here = os.path.dirname(os.path.realpath(__file__))
    out = args.out or os.path.join(here, '..', '..', '..', '..', 'docs')
    out = os.path.abspath(out)
    png = write_png(result['rows'], os.path.join(out, 'img', 'coverage_study.png'))
    md = os.path.join(out, 'coverage_study.md')
    with open(md, 'w', encoding='utf-8') as fh:
        fh.write(markdown(result, 'img/coverage_study.png'))
    print(f'wrote {md} and {png}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
