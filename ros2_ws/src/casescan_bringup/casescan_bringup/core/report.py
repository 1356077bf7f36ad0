"""The scan session report: coverage, wall thickness and timing of measured points.

:func:`build_report` works from arrays and core types (measured points, the design casing,
optionally the :class:`casescan_planner.core.plan.ScanPlan` and status records), so that
tests and other tools can feed it directly; :func:`write_report` writes ``summary.json``,
``report.md``, PNG figures and the merged point cloud ``points.ply``. Reading a session
bag into these inputs is :mod:`casescan_bringup.session_bag` (``report_from_bag``).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from casescan_planner.core.kinds import RING_SURFACES, SURFACES
from casescan_planner.core.plan import ScanPlan

from ..errors import ReportError
from . import figures
from .coverage import INNER, OUTER, STRAY, WallCoverage, classify_points, wall_coverage
from .design import DesignCasing
from .heatmap import heat_maps, write_heat_maps
from .report_html import report_html
from .surfaces import SectionReport, design_surface_of, section_report
from .thickness import ThicknessMap, wall_thickness


@dataclass
class SessionReport:
    """The computed report.

    :ivar walls: coverage per wall (``'outer'``, ``'inner'``).
    :ivar thickness: thickness map, or None when one wall has no points.
    :ivar summary: JSON-ready summary of everything.
    """

    casing: DesignCasing
    points: np.ndarray
    labels: np.ndarray
    walls: dict[str, WallCoverage]
    thickness: Optional[ThicknessMap]
    summary: dict[str, Any]
    plan: Optional[ScanPlan] = None
    intensity: Optional[np.ndarray] = None
    sections: Optional[SectionReport] = None


def planned_per_section(casing: Any) -> bool:
    """Whether a casing's report is made per section on its design surface.

    A mesh casing (design surface: the mesh) or a section list (its profile) is; the paper's
    parametric cone keeps its analytic walls and milled-feature map.

    :param casing: the casing.
    :returns: True for the per-section report.
    """
    from casescan_planner.core.casing import ConeCasing
    return getattr(casing, 'profile', None) is not None and not isinstance(casing, ConeCasing)


def build_report(points: np.ndarray, casing: DesignCasing, *, plan: Optional[ScanPlan] = None,
                 status: Sequence[dict[str, Any]] = (), io_events: Sequence[dict] = (),
                 spacing: float = 0.001, tolerance: float = 0.001, cell: float = 0.005,
                 surfaces: Sequence[str] = SURFACES,
                 extra: Optional[dict[str, Any]] = None) -> SessionReport:
    """Compute coverage, density, uncovered regions, wall thickness and timing from arrays.

    :param points: (N, 3) measured points, workpiece frame, m.
    :param casing: design casing.
    :param plan: the plan (for path figure and planned time), optional.
    :param status: sim/status records (see :func:`casescan_bringup.session_bag.load_session`),
        optional.
    :param io_events: io/events records, optional.
    :param spacing: design sample spacing, m.
    :param tolerance: coverage distance, m.
    :param cell: map cell size for regions and thickness, m.
    :param surfaces: walls to evaluate.
    :param extra: more entries for the summary (e.g. bag facts).
    :raises ReportError: for bad parameters.
    """
    for name, value in (('spacing', spacing), ('tolerance', tolerance), ('cell', cell)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ReportError(f'{name} must be a finite number > 0 m, got {value!r}')
    bad = [s for s in surfaces if s not in SURFACES]
    if bad or not surfaces:
        raise ReportError(f'surfaces must be some of {SURFACES}, got {list(surfaces)}')
    t0 = time.perf_counter()
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if planned_per_section(casing):
        return _section_build(points, casing, plan=plan, status=status, io_events=io_events,
                              spacing=spacing, tolerance=tolerance, cell=cell, extra=extra,
                              t0=t0)
    labels = classify_points(points, casing)
    walls: dict[str, WallCoverage] = {}
    for surface in surfaces:
        lab = OUTER if surface == 'outer' else INNER
        walls[surface] = wall_coverage(points[labels == lab], casing, surface, spacing,
                                       tolerance, cell)
    outer_pts, inner_pts = points[labels == OUTER], points[labels == INNER]
    tmap = wall_thickness(outer_pts, inner_pts, casing, cell) \
        if len(outer_pts) and len(inner_pts) else None
    # the simulator goes on publishing idle status (state 0) after a goal: the execution's
    # figures are those of its last non-idle status
    summary: dict[str, Any] = {
        'parameters': {'spacing_m': spacing, 'tolerance_m': tolerance, 'cell_m': cell},
        'casing': {'height_m': casing.height, 'cone_angle_rad': casing.cone_angle,
                   'bottom_outer_radius_m': float(casing.outer_radius(0.0)),
                   'model': type(casing).__name__},
        'points': {'total': int(len(points)), 'outer': int(len(outer_pts)),
                   'inner': int(len(inner_pts)), 'stray': int((labels == STRAY).sum())},
        'coverage': {s: w.summary() for s, w in walls.items()},
        'thickness': tmap.summary() if tmap is not None else None,
    }
    _finish_summary(summary, plan, status, io_events, extra, t0)
    return SessionReport(casing=casing, points=points, labels=labels, walls=walls,
                         thickness=tmap, summary=summary, plan=plan)


def _finish_summary(summary: dict[str, Any], plan: Optional[ScanPlan],
                    status: Sequence[dict[str, Any]], io_events: Sequence[dict],
                    extra: Optional[dict[str, Any]], t0: float) -> None:
    """Add the session's timing, simulator, I/O and plan entries and ``extra`` to a summary."""
    timing, sim = _timing(plan, status)
    summary['timing'] = timing
    summary['simulation'] = sim
    summary['io'] = {'transitions': len(io_events),
                     'faults': sum(1 for e in io_events if e.get('fault'))}
    if plan is not None:
        summary['plan'] = _plan_summary(plan)
    if extra:
        summary.update(extra)
    summary['compute_time_s'] = time.perf_counter() - t0


def _timing(plan: Optional[ScanPlan], status: Sequence[dict[str, Any]]
            ) -> tuple[dict[str, Any], dict[str, Any]]:
    """Planned and simulated time, and the simulator's figures of its last run."""
    # the simulator goes on publishing idle status (state 0) after a goal: the execution's
    # figures are those of its last non-idle status
    running = [s for s in status if s.get('state', 0) != 0]
    last = running[-1] if running else (status[-1] if status else {})
    timing = {
        'planned_s': plan.estimated_duration if plan else None,
        'simulated_s': max((s['sim_time'] for s in status), default=None),
    }
    if timing['planned_s'] and timing['simulated_s']:
        timing['simulated_over_planned'] = timing['simulated_s'] / timing['planned_s']
    sim = {k: last.get(k) for k in ('tracking_losses', 'collisions', 'unreachable', 'state',
                                    'message', 'pose_index', 'pose_count')}
    return timing, sim


def _plan_summary(plan: ScanPlan) -> dict[str, Any]:
    """Return the plan's part of the summary."""
    return {'method': plan.method, 'rings': len(plan.rings), 'poses': int(len(plan.positions)),
            'postures': plan.posture_count, 'scan_length_m': plan.scan_length,
            'rise_length_m': plan.rise_length, 'path_length_m': plan.path_length,
            'estimated_duration_s': plan.estimated_duration,
            'left_out': list(plan.left_out),
            'ring_list': [asdict(r) for r in plan.rings]}


def _section_build(points: np.ndarray, casing: Any, *, plan: Optional[ScanPlan],
                   status: Sequence[dict[str, Any]], io_events: Sequence[dict],
                   spacing: float, tolerance: float, cell: float,
                   extra: Optional[dict[str, Any]], t0: float) -> SessionReport:
    """:func:`build_report` of a casing planned per section (:mod:`.surfaces`)."""
    design, thickness = design_surface_of(casing, spacing)
    rep = section_report(points, design, plan=plan,
                         scanner=plan.scanner if plan is not None else None,
                         thickness=thickness, tolerance=tolerance, cell=cell)
    sec = rep.summary()
    prof = design.profile
    labels = rep.labels if rep.labels is not None else np.full(len(points), -1)
    walls_of = np.array([s.wall for s in prof.segments] + ['stray'])
    point_walls = walls_of[np.where(labels >= 0, labels, len(prof.segments))]
    summary: dict[str, Any] = {
        'parameters': {'spacing_m': spacing, 'tolerance_m': tolerance, 'cell_m': cell},
        'casing': {'name': str(getattr(casing, 'name', '')), 'height_m': prof.height,
                   'model': type(casing).__name__,
                   'sections': [s.describe(prof) for s in prof.sections],
                   'file': str(getattr(casing, 'path', '') or '')},
        'points': {'total': int(len(points)),
                   **{w: int(np.sum(point_walls == w)) for w in ('outer', 'inner', 'face')},
                   'stray': int(np.sum(labels < 0))},
        **sec,
    }
    _finish_summary(summary, plan, status, io_events, extra, t0)
    return SessionReport(casing=casing, points=points, labels=labels, walls={},
                         thickness=None, summary=summary, plan=plan, sections=rep)


def write_ply(path: Path, points: np.ndarray, intensity: Optional[np.ndarray] = None) -> Path:
    """Write a binary little-endian PLY point cloud (x, y, z float32 [, intensity float32]).

    :returns: ``path``.
    """
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    names = ['x', 'y', 'z']
    cols = [points[:, 0], points[:, 1], points[:, 2]]
    if intensity is not None and len(intensity) == len(points):
        names.append('intensity')
        cols.append(np.asarray(intensity, dtype=np.float32))
    rec = np.empty(len(points), dtype=[(n, '<f4') for n in names])
    for n, c in zip(names, cols):
        rec[n] = c
    header = ('ply\nformat binary_little_endian 1.0\ncomment casescan merged point cloud, '
              f'workpiece frame, m\nelement vertex {len(points)}\n'
              + ''.join(f'property float {n}\n' for n in names) + 'end_header\n')
    with open(path, 'wb') as out:
        out.write(header.encode('ascii'))
        out.write(rec.tobytes())
    return Path(path)


def _fmt(value: Any, scale: float = 1.0, digits: int = 2, unit: str = '') -> str:
    if value is None:
        return 'n/a'
    return f'{value * scale:.{digits}f}{unit}'


def summary_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    """Return the session summary table as (quantity, value) rows."""
    plan = summary.get('plan') or {}
    cov = summary.get('coverage', {})
    th = (summary.get('thickness') or {}).get('off_feature_edges') or {}
    sim = summary.get('simulation', {})
    timing = summary.get('timing', {})
    rows = [
        ('rings', str(plan.get('rings', 'n/a'))),
        ('postures', str(plan.get('postures', 'n/a'))),
        ('path length', _fmt(plan.get('path_length_m'), 1, 3, ' m')),
        ('planned time', _fmt(timing.get('planned_s'), 1, 1, ' s')),
        ('simulated time', _fmt(timing.get('simulated_s'), 1, 1, ' s')),
        ('points', str(summary.get('points', {}).get('total', 0))),
    ]
    for s in RING_SURFACES:
        if s in cov:
            text = _fmt(cov[s]['reconstruction_rate'], 100, 2, ' %')
            if cov[s].get('planned_rate') is not None:
                text += f" (planned part {_fmt(cov[s]['planned_rate'], 100, 2, ' %')})"
            rows.append((f'reconstruction rate {s}' + (' faces' if s == 'face' else ''),
                         text))
    rows += [
        ('thickness error mean / p95 / max', ' / '.join(
            _fmt(th.get(k), 1e6, 1, ' µm') for k in ('mean_m', 'p95_abs_m', 'max_abs_m'))),
        ('tracking losses', str(sim.get('tracking_losses', 'n/a'))),
        ('collisions', str(sim.get('collisions', 'n/a'))),
    ]
    return rows


def markdown(summary: dict[str, Any], figure_names: Sequence[str]) -> str:
    """Return the Markdown report text."""
    lines = ['# casescan scan session report', '']
    if summary.get('bag'):
        lines += [f"Bag: `{summary['bag'].get('path')}`", '']
    lines += ['| quantity | value |', '|---|---|']
    lines += [f'| {k} | {v} |' for k, v in summary_rows(summary)]
    if 'design_surface' in summary:
        lines += _section_lines(summary)
    else:
        lines += _cone_lines(summary)
    t = summary['timing']
    lines += ['', '## Time', '', f"Planned (Eq. 18): {_fmt(t.get('planned_s'), 1, 2, ' s')}; "
              f"simulated: {_fmt(t.get('simulated_s'), 1, 2, ' s')}."]
    if summary.get('bag'):
        b = summary['bag']
        lines += ['', '## Bag', '', '| topic | messages |', '|---|---|']
        lines += [f'| {k} | {v} |' for k, v in sorted(b.get('topic_counts', {}).items())]
        if b.get('malformed_clouds'):
            lines += ['', f"Malformed point clouds skipped: {b['malformed_clouds']}."]
        if b.get('recovered'):
            lines += ['', 'The bag was not closed (recorder killed) and was recovered; '
                      f"{b.get('recovery_lost_bytes', 0)} bytes after the last flushed chunk "
                      'were lost.']
    lines += _session_lines(summary)
    lines += ['', '## Figures', ''] + [f'![{n}]({n})' for n in figure_names]
    heat = summary.get('heatmaps')
    if heat:
        names = [n for k, n in (summary.get('files') or {}).items() if 'heatmap' in k]
        lines += ['', '## Heat maps on the part', '',
                  'The casing mesh coloured by coverage and by thickness deviation (measured - '
                  f"design, ±{heat['thickness_deviation']['limit_m'] * 1e6:g} µm), each vertex "
                  'with the value of its map cell: ' + ', '.join(f'`{n}`' for n in names)
                  + '; an interactive 3D view in `report.html`.']
    return '\n'.join(lines) + '\n'


def _cone_lines(summary: dict[str, Any]) -> list[str]:
    """Return the coverage and thickness lines of the paper cone's report."""
    lines: list[str] = []
    p = summary['parameters']
    lines += ['', '## Coverage', '',
              f"Fraction of the design surface sampled every {p['spacing_m'] * 1e3:g} mm that "
              f"has a measured point within {p['tolerance_m'] * 1e3:g} mm.", '',
              '| wall | rate | samples | points | density [pts/cm²] | uncovered regions |',
              '|---|---|---|---|---|---|']
    for s, c in summary['coverage'].items():
        lines.append(f"| {s} | {100 * c['reconstruction_rate']:.3f} % | {c['samples']} | "
                     f"{c['points']} | {c['density_points_per_cm2']:.1f} | "
                     f"{c['uncovered_regions']} |")
    for s, c in summary['coverage'].items():
        if c['largest_uncovered_regions']:
            lines += ['', f'Largest uncovered regions, {s} wall:', '',
                      '| area [cm²] | θ from [°] | θ to [°] | z from [m] | z to [m] |',
                      '|---|---|---|---|---|']
            for r in c['largest_uncovered_regions']:
                lines.append(f"| {r['area_m2'] * 1e4:.2f} | {r['theta_start_deg']:.1f} | "
                             f"{r['theta_end_deg']:.1f} | {r['z_min_m']:.3f} | "
                             f"{r['z_max_m']:.3f} |")
    th = summary.get('thickness')
    lines += ['', '## Wall thickness', '']
    if th:
        lines += [f"Cells of {th['cell_size_deg']:.2f}° × {th['cell_size_z_m'] * 1e3:.1f} mm "
                  f"with both walls measured: {th['cells_with_both_walls']}.", '',
                  '| cells | n | mean [µm] | std [µm] | p95 abs [µm] | max abs [µm] |',
                  '|---|---|---|---|---|---|']
        for key, label in (('all_cells', 'all'), ('off_feature_edges', 'off feature edges')):
            st = th[key]
            lines.append(f"| {label} | {st['cells']} | {_fmt(st['mean_m'], 1e6, 2)} | "
                         f"{_fmt(st['std_m'], 1e6, 2)} | {_fmt(st['p95_abs_m'], 1e6, 2)} | "
                         f"{_fmt(st['max_abs_m'], 1e6, 2)} |")
    else:
        lines.append('Not computed: the outer or the inner wall has no points.')
    return lines


def _section_lines(summary: dict[str, Any]) -> list[str]:
    """Return the coverage and thickness lines of a casing planned per section."""
    p = summary['parameters']
    ds = summary['design_surface']
    lines = ['', '## Coverage', '',
             f"Design surface: the {'mesh' if ds['source'] == 'mesh' else 'wall profile'} "
             f"sampled about every {p['spacing_m'] * 1e3:g} mm ({ds['samples']} samples; "
             f"{ds['unlabelled_samples']} on feature side walls, not counted); a sample is "
             f"covered with a measured point within {p['tolerance_m'] * 1e3:g} mm. The planned "
             'part: the segments the plan has rings on, within their fields.', '',
             '| surface | rate | planned part | samples | points |', '|---|---|---|---|---|']
    for name, c in list(summary['coverage'].items()) + list(summary['sections'].items()):
        pr = c.get('planned_rate')
        lines.append(f"| {name} | {100 * c['reconstruction_rate']:.3f} % | "
                     f"{'n/a' if pr is None else f'{100 * pr:.3f} %'} | {c['samples']} | "
                     f"{c['points']} |")
    if summary.get('left_out'):
        lines += ['', 'Left out by the plan:', ''] + [f'- {t}' for t in summary['left_out']]
    th = summary.get('thickness') or {}
    lines += ['', '## Wall thickness', '',
              'Per wall section, normal to its outer wall: measured (outer minus inner points '
              'per 5 mm cell) against the design thickness there.', '',
              '| section | nominal [mm] | cells | mean [µm] | std [µm] | p95 abs [µm] | '
              'max abs [µm] |', '|---|---|---|---|---|---|---|']
    for name, t in (th.get('sections') or {}).items():
        st = t['off_feature_edges']
        lines.append(f"| {name} | {t['nominal_m'] * 1e3:.3f} | {st['cells']} | "
                     f"{_fmt(st['mean_m'], 1e6, 2)} | {_fmt(st['std_m'], 1e6, 2)} | "
                     f"{_fmt(st['p95_abs_m'], 1e6, 2)} | {_fmt(st['max_abs_m'], 1e6, 2)} |")
    if not th.get('sections'):
        lines.append('Not computed: no wall section has points on both walls.')
    return lines


def _session_lines(summary: dict[str, Any]) -> list[str]:
    """Return the report lines of the session runs and of a recorder death ([] for none)."""
    lines: list[str] = []
    runs = summary.get('session_runs') or []
    lost = summary.get('recorder_lost')
    if runs:
        lines += ['', '## Session runs', '',
                  '| run | from pose | last completed pose | points | gap before, s | poses run '
                  'again | outcome |', '|---|---|---|---|---|---|---|']
        for i, row in enumerate(runs):
            again = row.get('rerun_poses')
            lines.append(f"| {i + 1} | {row['start_index']} | {row['last_completed']} | "
                         f"{row['points']} | {row.get('gap_s', '')} | "
                         f"{'' if not again else f'{again[0]}..{again[1]}'} | "
                         f"{row['outcome']} |")
    if lost is not None:
        lines += ['', f"Recorder died (exit code {lost.get('exit_code')}): the bag keeps "
                  f"{lost.get('messages_in_bag')} messages up to its last flushed chunk; later "
                  'messages are lost.']
    return lines


def write_report(report: SessionReport, out_dir: Path, ply: bool = True,
                 heat: bool = True) -> dict[str, Path]:
    """Write summary JSON, Markdown, figures, the PLY cloud and the heat maps into ``out_dir``.

    Files: ``summary.json``, ``report.md``, PNG figures, ``points.ply`` (``ply``), the heat
    maps ``coverage_heatmap.ply/.glb`` and ``thickness_heatmap.ply/.glb`` (``heat``; the
    parametric cone's report: :mod:`casescan_bringup.core.heatmap`) and the self-contained
    ``report.html`` (:mod:`casescan_bringup.core.report_html`).

    :returns: name -> path of every file written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    t0 = time.perf_counter()
    outline = report.sections.design.profile if report.sections is not None else report.casing
    if report.plan is not None and len(report.plan.positions):
        files['path_3d'] = figures.path_figure(out / 'path_3d.png', report.plan.positions,
                                               report.plan.ring_index, report.plan.trigger,
                                               outline)
    if report.sections is not None:
        files['section_coverage'] = figures.section_figure(out / 'section_coverage.png',
                                                           report.sections)
    if report.walls:
        files['coverage'] = figures.coverage_figure(out / 'coverage.png',
                                                    list(report.walls.values()))
    if report.thickness is not None:
        files['thickness'] = figures.thickness_figure(out / 'thickness.png', report.thickness)
        files['thickness_deviation'] = figures.deviation_figure(
            out / 'thickness_deviation.png', report.thickness)
    if ply:
        files['ply'] = write_ply(out / 'points.ply', report.points, report.intensity)
    figure_files = {k: p for k, p in files.items() if p.suffix == '.png'}
    maps = heat_maps(report) if heat else None
    if maps is not None:
        files.update(write_heat_maps(maps, out))
        report.summary['heatmaps'] = {**maps.scales(), 'covered_by_colour': {
            s: maps.covered_fraction_by_colour(s) for s in report.walls}}
    page = out / 'report.html'
    page.write_text(report_html(report.summary, figure_files, maps), encoding='utf-8')
    files['html'] = page
    report.summary['write_time_s'] = time.perf_counter() - t0
    report.summary['files'] = {k: v.name for k, v in files.items()}
    md = out / 'report.md'
    md.write_text(markdown(report.summary, [p.name for p in figure_files.values()]))
    files['markdown'] = md
    js = out / 'summary.json'
    js.write_text(json.dumps(report.summary, indent=2, default=float))
    files['summary'] = js
    return files


def casing_of_plan(plan: Optional[ScanPlan]) -> DesignCasing:
    """Design casing of a plan: the casing it was planned for.

    :raises ReportError: when there is no plan or the plan names no casing.
    """
    if plan is None:
        raise ReportError('the bag holds no scan_plan message: the casing geometry is unknown')
    if plan.casing is None:
        raise ReportError('the scan_plan names no casing (empty CasingGeometry): the casing '
                          'geometry is unknown')
    return plan.casing
