"""Paper vs model vs optimized: coverage, path, postures, time, tracking, collisions.

``python -m casescan_bringup.coverage_study [--full] [--tradeoff] [--spacing M] [--out DIR]``
plans the paper's casing (features on, outer + inner walls) with the methods ``'paper'``
(Table 4), ``'model'`` (Eq. 10 bound) and ``'optimized'``
(:mod:`casescan_scanner_sim.core.optimize`) in the default cell, estimates each plan's
coverage with :mod:`casescan_scanner_sim.core.coverage_estimate` (``--full`` also runs the
frame-by-frame :class:`~casescan_scanner_sim.core.executor.ScanExecutor` and measures the
recorded points with the report's reconstruction rate, :func:`run_executor`),
prints the table and writes ``docs/coverage_study.md`` and ``docs/img/coverage_study.png``.
``--tradeoff`` adds the full-simulation coverage against time of ``'optimized'`` over
:data:`TRADEOFF_CONFIGS` and :data:`TRADEOFF_DELAYS` (:func:`tradeoff`,
``docs/img/coverage_tradeoff.png``).

Plans without a positioner yaw run with the casing fixed (``fixed``) and with the
turntable presenting every side to the robot (``follow``,
:func:`~casescan_scanner_sim.core.cell.positioner_yaw_facing`), as the simulator node would.

A study tool over the whole stack (planner, simulator core, the report's coverage), so it
lives in casescan_bringup, which depends on all of them; the simulator settings of its full
runs are those of the demo session, read from ``config/scanner_sim.yaml``
(:func:`demo_sim_parameters`).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import yaml

from casescan_planner.core.kinds import SURFACES
from casescan_scanner_sim.core import coverage_estimate as ce
from casescan_scanner_sim.core.cell_check import SimCellCheck
from casescan_scanner_sim.core.motion import program_duration
from casescan_scanner_sim.core.occlusion import RingOcclusion, ring_occlusion, \
    tracker_in_workpiece
from casescan_scanner_sim.core.plan_samples import plan_yaw

from casescan_bringup.errors import SessionError
from casescan_bringup.session import share_dir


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
    :param models: :class:`~casescan_scanner_sim.core.cell_check.SimCellCheck` of the layout.
    :param full: run the executor too.
    :param full_spacing: design-sample spacing of the executor's coverage, m.
    :returns: the row.
    """
    planned = replace(plan, positioner_yaw=np.asarray(yaw, dtype=float))
    est = ce.estimate_coverage(planned, models, grid)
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


#: The simulator parameters of the demo session that :func:`run_executor` follows.
DEMO_SIM_PARAMETERS: Tuple[str, ...] = ('casing.mesh_spacing', 'collision_margin',
                                        'collision_stride', 'tracker_stride', 'point_rate',
                                        'seed', 'noise', 'unreachable')


def demo_sim_parameters(path: Optional[Path] = None) -> Dict[str, Any]:
    """Read :data:`DEMO_SIM_PARAMETERS` from the demo session's simulator parameter file.

    :param path: the ``scanner_sim.yaml`` (default: the one in casescan_bringup's config
        directory, :func:`casescan_bringup.session.share_dir`).
    :returns: parameter name (dotted, as the node declares it) -> value.
    :raises SessionError: when the file has no ``casescan_scanner_sim`` section or lacks one
        of the parameters.
    """
    path = Path(path) if path else share_dir() / 'scanner_sim.yaml'
    document = yaml.safe_load(path.read_text()) or {}
    sections = [v['ros__parameters'] for k, v in document.items()
                if str(k).endswith('casescan_scanner_sim') and 'ros__parameters' in v]
    if not sections:
        raise SessionError(f'{path}: no casescan_scanner_sim ros__parameters section')
    flat: Dict[str, Any] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict):
            for key, item in value.items():
                walk(f'{prefix}{key}.', item)
        else:
            flat[prefix[:-1]] = value

    walk('', sections[0])
    missing = [name for name in DEMO_SIM_PARAMETERS if name not in flat]
    if missing:
        raise SessionError(f'{path}: the simulator parameters {missing} are missing')
    return {name: flat[name] for name in DEMO_SIM_PARAMETERS}


class DelayedTrigger:
    """Scanner trigger that rises ``delay`` s of simulated time after each triggered move starts.

    Stands for the I/O round trip of the ROS session (the io node raises
    ``io/scanner/trigger`` after the robot's scan output, so the first part of every scan
    move goes unmeasured); falls with the plan's flag.

    :param delay: lag of the rising edge, s (simulated time), >= 0.
    """

    def __init__(self, delay: float) -> None:
        """Store the delay."""
        self.delay = float(delay)
        self._segment = -1
        self._start = 0.0

    def __call__(self, sample: Any) -> bool:
        """Trigger state for one motion sample (``segment``, ``t``, ``trigger``)."""
        if not sample.trigger:
            self._segment = -1
            return False
        if int(sample.segment) != self._segment:
            self._segment, self._start = int(sample.segment), float(sample.t)
        return float(sample.t) - self._start >= self.delay


def run_executor(plan: Any, layout: Any, models: Any, spacing: float = 0.001,
                 keep_walls: bool = False, trigger_delay: float = 0.0) -> Dict[str, Any]:
    """Run the frame-by-frame executor and measure its points like the session report.

    Same models as the demo session (:func:`demo_sim_parameters`: Embree laser with stereo-camera
    visibility on the casing mesh, unreachable poses skipped, noise on), no ROS and no
    bag: the points of the frames (workpiece frame) are classified and measured with
    :func:`casescan_bringup.core.coverage.classify_points` and
    :func:`~casescan_bringup.core.coverage.wall_coverage` as in the report.

    :param plan: plan with ``positioner_yaw``.
    :param layout: cell layout.
    :param models: cell models (world, tracker, kinematics).
    :param spacing: design-sample spacing, m.
    :param keep_walls: also return the :class:`~casescan_bringup.core.coverage.WallCoverage`
        per wall (per-sample coverage, for the miss analysis) under ``walls``.
    :param trigger_delay: lag of the trigger at the start of every scan move, s
        (:class:`DelayedTrigger`; 0 = the plan's trigger flags).
    :returns: ``rate`` per wall, ``tracking_losses``, ``collisions``, ``unreachable``,
        ``simulated`` s, ``state``, ``wall_time`` s, ``points``, ``skipped`` (skipped scan
        moves) and with ``keep_walls`` ``walls``.
    """
    from casescan_bringup.core.coverage import INNER, OUTER, classify_points, wall_coverage
    from casescan_planner.core.scanner import paper_scanner
    from casescan_scanner_sim.core import executor as ex
    from casescan_scanner_sim.core.laser import LaserScanner
    sim = demo_sim_parameters()
    casing = plan.casing
    mesh = casing.mesh(float(sim['casing.mesh_spacing']))
    laser = LaserScanner(mesh, plan.scanner or paper_scanner())
    t0 = time.time()
    options = ex.ExecutorOptions(
        seed=int(sim['seed']), unreachable=str(sim['unreachable']),
        noise=bool(sim['noise']), point_rate=float(sim['point_rate']),
        collision_margin=float(sim['collision_margin']),
        collision_stride=int(sim['collision_stride']),
        tracker_stride=int(sim['tracker_stride']))
    try:
        trigger: Any = DelayedTrigger(trigger_delay) if trigger_delay > 0.0 else 'plan'
        run = ex.ScanExecutor(plan, layout, laser, models.tracker, models.kin, models.world,
                              options=options, trigger_source=trigger)
        chunks = [f.points for f in run.frames() if len(f.points)]
    finally:
        laser.close()
    pts = np.concatenate(chunks).astype(float) if chunks else np.zeros((0, 3))
    labels = classify_points(pts, casing)
    rates, walls = {}, {}
    for surface, lab in (('outer', OUTER), ('inner', INNER)):
        walls[surface] = wall_coverage(pts[labels == lab], casing, surface, spacing=spacing)
        rates[surface] = walls[surface].rate
    st = run.stats
    out = dict(rate=rates, tracking_losses=int(st.tracking_losses),
               collisions=len(st.collisions), unreachable=len(st.unreachable),
               simulated=float(st.simulated_duration), state=st.state,
               wall_time=time.time() - t0, points=int(st.points),
               skipped=len(st.skipped_scan_moves))
    if keep_walls:
        out['walls'] = walls
    return out


#: Configurations of the trade-off study: ``(label, OptimizeOptions overrides)``; every
#: configuration sets the inner options explicitly, so it does not follow the defaults.
TRADEOFF_CONFIGS: Tuple[Tuple[str, Dict[str, Any]], ...] = (
    ('AW in 0.30 (before)', dict(standoff_inner=0.0, extra_sides_inner=0)),
    ('AW in 0.30, inner +2 sides', dict(standoff_inner=0.0, extra_sides_inner=2)),
    ('AW in 0.27', dict(standoff_inner=0.27, extra_sides_inner=0)),
    ('AW in 0.25', dict(standoff_inner=0.25, extra_sides_inner=0)),
    ('AW in 0.23', dict(standoff_inner=0.23, extra_sides_inner=0)),
)
#: Trigger lags of the trade-off study, s: the plan's flags and an I/O-like round trip.
TRADEOFF_DELAYS: Tuple[float, ...] = (0.0, 0.2)


def tradeoff(configs: Sequence[Tuple[str, Dict[str, Any]]] = TRADEOFF_CONFIGS,
             delays: Sequence[float] = TRADEOFF_DELAYS, spacing: float = 0.002,
             layout: Any = None, casing: Any = None) -> List[Dict[str, Any]]:
    """Coverage against time of method ``'optimized'`` over option configurations.

    Every configuration is planned
    (:func:`~casescan_scanner_sim.core.optimize.optimize_plan` with the defaults overridden
    by the configuration), verified, estimated
    (:func:`~casescan_scanner_sim.core.coverage_estimate.estimate_coverage`) and run in the
    full simulation (:func:`run_executor`) once per trigger lag of ``delays``.

    :param configs: ``(label, OptimizeOptions overrides)``.
    :param delays: trigger lags of the full simulation, s.
    :param spacing: sample spacing of the estimate, m.
    :param layout: cell (default :func:`~casescan_scanner_sim.core.cell.default_cell`).
    :param casing: casing (default the paper's, features on).
    :returns: one dict per configuration: ``label``, ``options`` (the overrides), ``path``
        m, ``postures``, ``simulated`` (program duration) s, ``verified``, ``turns``,
        ``estimate`` (rate per wall) and ``full`` (``{delay: run_executor result}``).
    """
    from casescan_planner.core.casing import paper_casing
    from casescan_planner.core.plan import PlanOptions
    from casescan_planner.core.scanner import paper_scanner
    from casescan_scanner_sim.core import optimize as op
    from casescan_scanner_sim.core.cell import default_cell
    layout = layout or default_cell()
    casing = casing or paper_casing(with_features=True)
    scanner = paper_scanner()
    models = SimCellCheck(casing, layout)
    out: List[Dict[str, Any]] = []
    try:
        grid = ce.SurfaceGrid(casing, scanner, spacing=spacing)
        for label, overrides in configs:
            rep = op.OptimizeReport()
            plan = op.optimize_plan(casing, scanner, models, PlanOptions(surfaces='both'),
                                    opts=replace(op.OptimizeOptions(), **overrides),
                                    report=rep)
            est = ce.estimate_coverage(plan, models, grid)
            row: Dict[str, Any] = dict(
                label=label, options=dict(overrides), path=float(plan.path_length),
                postures=int(plan.posture_count), simulated=program_duration(plan),
                verified=bool(rep.verified), turns=int(rep.positioner_turns),
                estimate={s: w.rate for s, w in est.walls.items()}, full={})
            for d in delays:
                row['full'][float(d)] = run_executor(plan, layout, models,
                                                     trigger_delay=float(d))
                f = row['full'][float(d)]
                print(f"{label}, lag {d:.2f} s: outer {_pct(f['rate']['outer'])} %, inner "
                      f"{_pct(f['rate']['inner'])} %, {f['simulated']:.1f} s", flush=True)
            out.append(row)
    finally:
        models.close()
    return out


def save_tradeoff(rows: Sequence[Dict[str, Any]], path: str) -> str:
    """Write :func:`tradeoff` rows as JSON (lags as strings).

    :param rows: trade-off rows.
    :param path: JSON file.
    :returns: the path.
    """
    import json
    data = [dict(r, full={f'{d:g}': f for d, f in r['full'].items()}) for r in rows]
    os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
    with open(path, 'w', encoding='utf-8') as fh:
        json.dump({'tradeoff': data}, fh, indent=1)
    return path


def load_tradeoff(path: str) -> List[Dict[str, Any]]:
    """Read rows written by :func:`save_tradeoff`.

    :param path: JSON file.
    :returns: trade-off rows (lags as floats).
    """
    import json
    with open(path, encoding='utf-8') as fh:
        data = json.load(fh)['tradeoff']
    return [dict(r, full={float(d): f for d, f in r['full'].items()}) for r in data]


def tradeoff_table(rows: Sequence[Dict[str, Any]], paper_time: float) -> str:
    """Markdown table of :func:`tradeoff` rows (one line per configuration and lag).

    :param rows: trade-off rows.
    :param paper_time: simulated time of the paper's method, s (the bound).
    :returns: text.
    """
    head = ['configuration', 'trigger lag s', 'sim outer %', 'sim inner %', 'est. outer %',
            'est. inner %', 'T simulated s', 'within paper time', 'Q m', 'N',
            'positioner turns', 'verified', 'sim tracking losses', 'sim collisions',
            'sim unreachable', 'points M']
    out = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for r in rows:
        for d, f in sorted(r['full'].items()):
            out.append('| ' + ' | '.join([
                r['label'], f'{d:.2f}', _pct(f['rate']['outer']), _pct(f['rate']['inner']),
                _pct(r['estimate']['outer']), _pct(r['estimate']['inner']),
                f"{f['simulated']:.1f}", 'yes' if f['simulated'] <= paper_time else 'no',
                f"{r['path']:.3f}", str(r['postures']), str(r['turns']), str(r['verified']),
                str(f['tracking_losses']), str(f['collisions']), str(f['unreachable']),
                f"{f['points'] / 1e6:.1f}"]) + ' |')
    return '\n'.join(out)


def write_tradeoff_png(rows: Sequence[Dict[str, Any]], paper_time: float, path: str) -> str:
    """Plot simulated coverage per wall against simulated time, one marker per lag.

    :param rows: trade-off rows.
    :param paper_time: the paper method's simulated time, s.
    :param path: PNG file.
    :returns: the path.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4.5))
    delays = sorted({d for r in rows for d in r['full']})
    styles = {'outer': ('tab:blue', 'o'), 'inner': ('tab:orange', 's')}
    for s, (color, marker) in styles.items():
        for k, d in enumerate(delays):
            t = [r['full'][d]['simulated'] for r in rows if d in r['full']]
            c = [100.0 * r['full'][d]['rate'][s] for r in rows if d in r['full']]
            ax.plot(t, c, color=color, marker=marker, ls='-' if k == 0 else ':',
                    mfc=color if k == 0 else 'none', label=f'{s}, trigger lag {d:.1f} s')
            if k == 0 and s == 'inner':
                for r, x, y in zip(rows, t, c):
                    ax.annotate(r['label'], (x, y), fontsize=6, xytext=(3, 3),
                                textcoords='offset points')
    ax.axhline(99.5, color='k', lw=0.8, ls='--', label='goal 99.5 %')
    ax.axvline(paper_time, color='r', lw=0.8, ls='--',
               label=f'paper method {paper_time:.1f} s')
    ax.set_xlabel('simulated time, s')
    ax.set_ylabel('reconstruction rate (full simulation), %')
    ax.set_title("Method 'optimized', paper casing with features: coverage vs time")
    ax.legend(fontsize=7, loc='lower right')
    fig.tight_layout()
    os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def first_estimate(plan: Any, layout: Any, mesh: Any) -> List[RingOcclusion]:
    """Issue's first estimate in a cell: casing fixed at yaw 0, tracker of the layout.

    :param plan: core scan plan.
    :param layout: cell.
    :param mesh: casing mesh.
    :returns: per ring.
    """
    return ring_occlusion(plan, mesh, tracker_in_workpiece(layout, 0.0))


def compare(full: bool = False, spacing: float = 0.002, layout: Any = None,
            casing: Any = None) -> Dict[str, Any]:
    """Plan and evaluate paper, model and optimized (see the module docstring).

    :param full: also run the executor for each plan.
    :param spacing: sample spacing of the estimate, m.
    :param layout: cell (default :func:`~casescan_scanner_sim.core.cell.default_cell`).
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
    models = SimCellCheck(casing, layout)
    try:
        grid = ce.SurfaceGrid(casing, scanner, spacing=spacing)
        paper = plan_scan(casing, scanner, paper_options(4, surfaces='both'))
        model = plan_scan(casing, scanner, PlanOptions(method='model', surfaces='both'))
        t0 = time.time()
        rep = op.OptimizeReport()
        opt = op.optimize_plan(casing, scanner, models, PlanOptions(surfaces='both'),
                               report=rep)
        t_opt = time.time() - t0
        rows = [
            evaluate('paper, casing fixed', paper, plan_yaw(paper, layout, 'fixed'), layout,
                     grid, models, full),
            evaluate('paper, follow', paper, plan_yaw(paper, layout, 'follow'), layout,
                     grid, models, full),
            evaluate('model, follow', model, plan_yaw(model, layout, 'follow'), layout,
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
        for k, s in enumerate(SURFACES):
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


def tradeoff_section(rows: Sequence[Dict[str, Any]], paper_time: float, png_name: str
                     ) -> List[str]:
    """Markdown lines of the trade-off section (``--tradeoff``).

    :param rows: :func:`tradeoff` rows.
    :param paper_time: the paper method's simulated time, s.
    :param png_name: plot path relative to the Markdown file.
    :returns: lines.
    """
    return ['', '## Trade-off: coverage vs time in the full simulation (issue 8)', '',
            "Method 'optimized' with the inner rings' viewing distance "
            '(`OptimizeOptions.standoff_inner`, "AW in") and added polygon sides '
            '(`extra_sides_inner`), each plan verified (`verify_plan`) and run in the full '
            'simulation (`run_executor`: executor, Embree laser with stereo-camera '
            'visibility on the 10 mm casing mesh of the demo, 60,000 points/s, measured '
            'like the session report on 1 mm design samples). Trigger lag 0 = the plan\'s '
            'trigger flags (the ROS demo since the simulator holds simulated time until the '
            'io trigger rises, `trigger_wait`); 0.2 s = the scanner trigger rising 0.2 s of '
            'simulated time after every scan move starts, which reproduces the point count '
            'of the ROS demo at `time_scale 0` with `trigger_wait: 0` (the I/O round trip): '
            'the margin for a slow trigger. Bound: the paper method\'s '
            f'{paper_time:.1f} s. The fast estimate does not model the point density, so '
            'it does not see the inner-wall losses.', '',
            tradeoff_table(rows, paper_time), '', f'![trade-off]({png_name})', '',
            'At AW 0.30 m the inner-wall misses lie at the side centres of the 17-gon '
            '(points seen from one side move only, about 75 frames at 60,000 points/s) and '
            'grow with the trigger lag; more sides barely help (the dwell per point stays '
            'the same). A shorter inner standoff concentrates the points (density ~ '
            '1 / AW^2) and moves the path outward (longer dwell), at the cost of a longer '
            'inner path. The outer wall\'s remaining misses are at the boss rims (round '
            'bosses on the 10 mm mesh) and pocket corners. The former outer loss along the '
            'longitudinal pocket edges (0.52 % of the wall, on both sides of the edge and '
            'also with the camera test off) was a mismatch between the design (pocket side '
            'edges at constant arc length) and the mesh (grid lines at constant azimuth), '
            'not a camera shadow; the pocket side edges are radial now '
            '(`casescan_planner.core.casing.Feature`).']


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
             'Generated by `python -m casescan_bringup.coverage_study'
             + (' --full' if any(r.full for r in rows) else '')
             + (' --tradeoff' if result.get('tradeoff') else '') + '`; do not edit by hand.',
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
    if result.get('tradeoff'):
        lines += tradeoff_section(result['tradeoff'], result['paper_time'],
                                  'img/coverage_tradeoff.png')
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
    ap.add_argument('--tradeoff', action='store_true',
                    help="also measure coverage vs time of 'optimized' over TRADEOFF_CONFIGS "
                         'in the full simulation (saved to docs/coverage_study.json)')
    ap.add_argument('--tradeoff-json', default='',
                    help='render the trade-off section from a saved coverage_study.json '
                         'instead of measuring it')
    args = ap.parse_args(argv)
    if not (0.0005 <= args.spacing <= 0.01):
        print('--spacing must be in [0.0005, 0.01] m', file=sys.stderr)
        return 2
    result = compare(full=args.full, spacing=args.spacing)
    print(table(result['rows']))
    here = os.path.dirname(os.path.realpath(__file__))
    out = args.out or os.path.join(here, '..', '..', '..', '..', 'docs')
    out = os.path.abspath(out)
    # the bound of issue 8: the paper method's program (the shorter of its two rows)
    result['paper_time'] = min(r.simulated for r in result['rows']
                               if r.name.startswith('paper'))
    json_path = os.path.join(out, 'coverage_study.json')
    if args.tradeoff:
        result['tradeoff'] = tradeoff(spacing=args.spacing)
        save_tradeoff(result['tradeoff'], json_path)
    elif args.tradeoff_json:
        result['tradeoff'] = load_tradeoff(args.tradeoff_json)
    if result.get('tradeoff'):
        print(tradeoff_table(result['tradeoff'], result['paper_time']))
        write_tradeoff_png(result['tradeoff'], result['paper_time'],
                           os.path.join(out, 'img', 'coverage_tradeoff.png'))
    png = write_png(result['rows'], os.path.join(out, 'img', 'coverage_study.png'))
    md = os.path.join(out, 'coverage_study.md')
    with open(md, 'w', encoding='utf-8') as fh:
        fh.write(markdown(result, 'img/coverage_study.png'))
    print(f'wrote {md} and {png}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
