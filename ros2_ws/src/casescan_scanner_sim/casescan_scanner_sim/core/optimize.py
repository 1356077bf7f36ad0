"""Planning method ``'optimized'``: the paper's rings, cut into positioner sectors (ROS-free).

:class:`OptimizedMethod` is registered under the planner's entry-point group
``casescan_planner.methods`` (``setup.py``); its options are :class:`OptimizeOptions`
(planner parameters ``optimized.<option>``). It plans for the cell a
:class:`~casescan_planner.core.cell_check.CellCheck` describes (the simulator's is
:class:`~.cell_check.SimCellCheck`); :func:`optimize_plan` is the same with a report.

Idea. The casing is a body of revolution, so a ring pose seen from the cell depends only on
the world azimuth ``psi`` at which the turntable presents its wall patch (the patch azimuth
in the workpiece frame plus the positioner yaw). For every ring the method measures the
*window* of presentation azimuths where the robot reaches the ring's poses without contact
and the tracker sees at least ``min_targets + target_margin`` targets
(:func:`presentation_window`). Each ring is then cut into sectors of consecutive polygon
sides whose patches fit in the window; the positioner yaw is constant over a sector (the
scan moves are plain linear moves in the world) and turns by the sector's angle during the
posture adjustment between two sectors. Fewer, larger sectors mean fewer and shorter
positioner turns than turning at every adjustment (``'follow'``).

Ring geometry: the paper's layout with overlap compensation (Eq. 3, 11, 16, 17; the field
covers both rims), the deflection angle of each ring the field model's bound (Eq. 10,
whole-fan band check) minus ``gamma_margin`` - fewer postures and a shorter path than the
paper's printed angles (``extra_sides_*`` add sides). The inner rings are viewed from
``standoff_inner`` (0.27 m by default instead of the scanner's 0.30 m): the inner wall
passes through the field about five times faster than the outer one, and at the nominal
standoff the points of a 60,000 points/s scan leave holes at the side centres; the
shorter distance packs the points densely enough (``docs/coverage_study.md``). Inner-wall
poses are turned by 180 deg about the viewing axis where
that keeps the flange above the scanner (``CellCheck.mount_equivalent``; the field
is symmetric under that turn), so the plan is executable as it stands.

Constraints are checked on the finished plan by the cell check
(:meth:`~casescan_planner.core.cell_check.CellCheck.verify_plan`: IK continuous along the
path, collisions, tracker line of sight at every sampled scan pose and during every
positioner turn and transit move); a ring whose samples fail has
its window narrowed on the failing side and is planned again. The objective, coverage, is
confirmed with :func:`~.coverage_estimate.estimate_coverage` by the caller or by
the coverage study, :mod:`casescan_bringup.coverage_study`.

Frames: plan poses in the workpiece frame; ``psi`` and yaw about the workpiece axis, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Dict, List, Optional, Tuple, Type

import numpy as np

from casescan_planner.core import plan as planmod
from casescan_planner.core import transforms as tf
from casescan_planner.core.cell_check import CellCheck
from casescan_planner.core.field import max_deflection
from casescan_planner.core.kinds import APPROACH, RETREAT
from casescan_planner.core.method_options import MethodOptions, option
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlanningError

from casescan_planner.core.cell import pose_view_azimuth

METHOD = 'optimized'


@dataclass(frozen=True)
class OptimizeOptions(MethodOptions):
    """Options of method ``'optimized'`` (SI units; each declared with its unit and range).

    The inner rings' default viewing distance of 0.27 m: on the paper casing the inner wall
    goes from 99.74 % (0.30 m) to 99.99 % in the full simulation (99.98 % with a 0.2 s
    trigger lag) for 14.6 s more program time (622.9 s, paper method 667.4 s); the
    measured trade-off of these options is in ``docs/coverage_study.md``.
    """

    gamma_margin: float = option(
        math.radians(0.05), unit='rad', range=(0.0, math.radians(20.0)),
        description="Subtracted from the field model's gamma_max of each ring")
    window_step: float = option(
        math.radians(5.0), unit='rad', range=(math.radians(0.5), math.radians(45.0)),
        description='Resolution of the presentation-azimuth scan')
    window_margin: float = option(
        math.radians(2.5), unit='rad', range=(0.0, math.radians(45.0)),
        description='Kept free at each end of a presentation window')
    target_margin: int = option(
        1, range=(0, 20),
        description="Targets needed beyond the tracker's min_targets in the window scan "
                    '(robustness along the moves)')
    max_sector: float = option(
        math.radians(90.0), unit='rad', range=(math.radians(1.0), 2.0 * math.pi),
        description='Largest sector (caps the positioner turn)')
    sample_step: float = option(
        0.03, unit='m', range=(0.001, 0.5),
        description='Spacing of the verified poses along the moves')
    iterations: int = option(
        4, range=(1, 20), description='Re-planning rounds when the verification fails')
    sector_modes: Tuple[str, ...] = option(
        ('side', 'sector'), choices=('side', 'sector'), min_items=1,
        description="Candidate sectorings, tried in turn; the plan with the shortest "
                    "simulated program wins: 'side' turns the positioner at every posture "
                    "adjustment, 'sector' keeps the yaw over as many sides as the window "
                    'holds')
    extra_sides_outer: int = option(
        0, range=(0, 100),
        description="Polygon sides added to every outer ring beyond the field model's "
                    'count ceil(2 pi / (gamma_max - gamma_margin)); gamma becomes 2 pi / n')
    extra_sides_inner: int = option(
        0, range=(0, 100), description='The same for the inner rings')
    standoff_outer: float = option(
        0.0, unit='m', range=(0.0, 5.0),
        description="Viewing distance of the outer rings along the wall normal (0 = the "
                    "scanner's standoff), inside the scanner's band")
    standoff_inner: float = option(
        0.27, unit='m', range=(0.0, 5.0),
        description='The same for the inner rings (a shorter distance packs the points of '
                    'the inner wall, which passes the field faster, densely enough)')
    standoff_fallback: bool = option(
        True, description='When no verified plan (or no presentation window) exists with '
                          "these standoffs, plan again with the scanner's standoff on "
                          'every ring')


@dataclass
class RingSectors:
    """Sectoring of one ring.

    :param ring: ring index.
    :param surface: wall.
    :param window: ``(psi_lo, psi_hi)`` presentation window, rad (world azimuth).
    :param sides_per_sector: polygon sides per sector.
    :param sectors: number of sectors (positioner turns inside the ring = sectors - 1).
    :param flip: the ring's poses are turned 180 deg about the viewing axis.
    """

    ring: int
    surface: str
    window: Tuple[float, float]
    sides_per_sector: int
    sectors: int
    flip: bool


@dataclass
class OptimizeReport:
    """What :func:`optimize_plan` decided and verified.

    :param rings: sectoring per ring.
    :param verified: every sampled pose reachable, collision-free, tracked on scan moves.
    :param failures: ``(pose index, reason)`` of the last verification (first 20).
    :param iterations: planning rounds used.
    :param positioner_turns: positioner turns in the plan.
    :param mode: the sector mode chosen (``'side'`` or ``'sector'``).
    :param duration: simulated program duration of the plan, s.
    :param standoffs: viewing distance of each ring, m (the scanner's where 0 was asked
        for, or after the fallback of ``standoff_fallback``).
    """

    rings: List[RingSectors] = field(default_factory=list)
    verified: bool = False
    failures: List[Tuple[int, str]] = field(default_factory=list)
    iterations: int = 0
    positioner_turns: int = 0
    mode: str = ''
    duration: float = 0.0
    standoffs: List[float] = field(default_factory=list)


def _ring_side_index(n: int) -> np.ndarray:
    """Side (orientation) index of each of a ring's ``2 n + 2`` poses (the last is ``n``)."""
    out = np.empty(2 * n + 2, dtype=int)
    out[0] = 0
    k = np.arange(n)
    out[2 * k + 1] = k
    out[2 * k + 2] = k + 1
    out[-1] = n
    return out


def presentation_window(spec: planmod.RingSpec, gamma: float, cone_angle: float,
                        scanner: ScannerModel, cell: CellCheck, opts: OptimizeOptions,
                        ) -> Tuple[Optional[Tuple[float, float]], bool]:
    """Presentation azimuths (world) at which a ring's side-0 poses are feasible.

    Tested per ``psi`` (``window_step`` apart over the full turn): the side's tangent pose
    and both vertex poses have an IK solution without contact (margin 0) where the tracker
    sees ``min_targets + target_margin`` targets. The largest circular run of feasible
    ``psi`` is returned.

    :param spec: ring.
    :param gamma: deflection angle, rad.
    :param cone_angle: beta, rad.
    :param scanner: scanner.
    :param cell: the cell check.
    :param opts: options.
    :returns: ``((psi_lo, psi_hi) or None, flip)``.
    """
    _, pos, rot, _ = planmod.build_ring(spec, gamma, cone_angle, scanner, 0, 0)
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[:, :3, :3] = rot[:3]
    T[:, :3, 3] = pos[[0, 1, -2]]
    T[2, :3, :3] = rot[0]
    T[2, :3, 3] = pos[0] - (pos[1] - pos[0])          # other end of side 0
    az = float(pose_view_azimuth(T[:1])[0])
    base = cell.workpiece_azimuth()
    need = int(cell.min_targets) + int(opts.target_margin)
    psis = np.arange(-math.pi, math.pi, opts.window_step)
    ok = np.zeros(len(psis), dtype=bool)
    flip_votes = 0
    for j, psi in enumerate(psis):
        yaw = psi - base - az
        P, flip = cell.mount_equivalent(T, np.full(3, yaw))
        # pose by pose: the first infeasible one decides
        good = all(cell.pose_feasible(P[k:k + 1], np.full(1, yaw), need)[0]
                   for k in range(3))
        ok[j] = good
        if good and flip[0]:
            flip_votes += 1
    if not ok.any():
        return None, False
    if ok.all():
        return (-math.pi, math.pi), flip_votes > 0
    # largest circular run of True
    start = int(np.argmin(ok))                  # a False index: runs do not wrap past it
    order = np.roll(np.arange(len(ok)), -start)
    best, cur, best_end = 0, 0, 0
    for m, idx in enumerate(order):
        cur = cur + 1 if ok[idx] else 0
        if cur > best:
            best, best_end = cur, m
    first = order[best_end - best + 1]
    lo = float(psis[first])
    hi = lo + (best - 1) * opts.window_step
    return (lo, hi), flip_votes > best // 2


def _sector_plan(n: int, window: Tuple[float, float], opts: OptimizeOptions,
                 mode: str = 'sector') -> Tuple[int, int]:
    """Sides per sector and sector count of a ring of ``n`` sides in a window."""
    if mode == 'side':
        return 1, n + 1
    step = 2.0 * math.pi / n
    width = min(window[1] - window[0] - 2.0 * opts.window_margin, opts.max_sector)
    per = max(1, int(math.floor(width / step)) + 1)
    count = int(math.ceil((n + 1) / per))
    per = int(math.ceil((n + 1) / count))       # equal sectors
    return per, count


def _assign_yaw(plan: planmod.ScanPlan, sectors: Dict[int, RingSectors],
                cell: CellCheck) -> np.ndarray:
    """Positioner yaw per pose from the ring sectors (continuous, unwrapped)."""
    base = cell.workpiece_azimuth()
    n_pose = len(plan)
    yaw = np.full(n_pose, np.nan)
    for ring in plan.rings:
        sec = sectors[ring.index]
        n = ring.postures
        sides = _ring_side_index(n)
        step = 2.0 * math.pi / n
        centre = 0.5 * (sec.window[0] + sec.window[1])
        sector_of = np.minimum(sides // sec.sides_per_sector, sec.sectors - 1)
        first = sector_of * sec.sides_per_sector
        last = np.minimum(first + sec.sides_per_sector - 1, n)
        mid = 0.5 * (first + last) * step
        # the patch of side k (outer and inner) lies at workpiece azimuth k step
        y = centre - base - mid
        yaw[ring.first_pose:ring.first_pose + ring.pose_count] = y
    # approach / retreat / transfer poses: the yaw of their ring's nearest pose
    ring_idx = np.asarray(plan.ring_index)
    for i in range(n_pose):
        if np.isnan(yaw[i]):
            r = plan.rings[int(ring_idx[i])]
            yaw[i] = yaw[r.first_pose] if i < r.first_pose else \
                yaw[r.first_pose + r.pose_count - 1]
    # inner set entered from above: turn the positioner while the scanner rests above the
    # rim near the axis (the approach pose above the first inner ring keeps the previous
    # yaw), so the turn carries it only a short way
    kinds = np.asarray(plan.kinds)
    for ring in plan.rings:
        i = ring.first_pose - 1
        if ring.surface == 'inner' and i >= 1 and kinds[i] == APPROACH \
                and kinds[i - 1] == RETREAT:
            yaw[i] = yaw[i - 1]
    # continuity: shift each pose by whole turns toward the previous one
    for i in range(1, n_pose):
        yaw[i] += 2.0 * math.pi * round((yaw[i - 1] - yaw[i]) / (2.0 * math.pi))
    return yaw


def _apply_flips(plan: planmod.ScanPlan, sectors: Dict[int, RingSectors]) -> np.ndarray:
    """Quaternions with the ring flips applied (180 deg about the viewing axis)."""
    R = tf.matrix_from_quat(plan.quaternions)
    flip = np.array([sectors[int(r)].flip for r in plan.ring_index])
    R[flip] = R[flip] @ np.diag([-1.0, -1.0, 1.0])
    return tf.quat_from_matrix(R)


def _build(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
           specs: List[planmod.RingSpec], gammas: List[float], bounds: List[float],
           sectors: Dict[int, RingSectors], cell: CellCheck,
           standoffs: Optional[List[float]] = None,
           left_out: Tuple[str, ...] = ()) -> planmod.ScanPlan:
    plan = planmod.assemble_plan(casing, scanner, options, specs, gammas, bounds, METHOD,
                                 standoffs=standoffs, left_out=left_out)
    yaw = _assign_yaw(plan, sectors, cell)
    quat = _apply_flips(plan, sectors)
    turns = int(np.count_nonzero(np.abs(np.diff(yaw)) > 1e-9))
    note = (f'optimized: {turns} positioner turns, sectors per ring '
            f'{[sectors[r.index].sectors for r in plan.rings]}')
    return replace(plan, positioner_yaw=yaw, quaternions=quat, notes=plan.notes + (note,))


def optimize_plan(casing: Any, scanner: ScannerModel, cell: CellCheck,
                  options: Optional[planmod.PlanOptions] = None,
                  opts: Optional[OptimizeOptions] = None,
                  report: Optional[OptimizeReport] = None) -> planmod.ScanPlan:
    """Plan rings with positioner sectors for a cell (see the module docstring).

    :param casing: ``ConeCasing`` or ``MeshCasing``.
    :param scanner: scanner model.
    :param cell: the cell check (for this casing).
    :param options: planner options (``surfaces``, ``speed``, ``adjust_time``,
        compensation, approach distances); the method field is ignored.
    :param opts: optimisation options.
    :param report: filled with the decisions and the verification when given.
    :returns: the plan, ``method = 'optimized'``, ``positioner_yaw`` set for every pose.
    :raises PlanningError: when a ring has no feasible presentation azimuth in the cell.
    """
    options = replace(options or planmod.PlanOptions(surfaces='both'), method=METHOD)
    opts = opts or OptimizeOptions()
    sections = planmod.uses_sections(casing, options)
    specs: List[planmod.RingSpec] = []
    if not sections:
        specs, _ = planmod.ring_specs(casing, scanner, options)
        _ring_scanners(specs, scanner, opts)            # bad options raise, no fallback
    candidates = [(options, opts)]
    if opts.standoff_fallback and (opts.standoff_outer or opts.standoff_inner or sections):
        # the scanner's standoff on every ring (sections: the paper's fixed rings)
        candidates.append((replace(options, ring_standoff='fixed') if sections else options,
                           replace(opts, standoff_outer=0.0, standoff_inner=0.0)))
    for k, (cand_options, cand) in enumerate(candidates):
        last = k == len(candidates) - 1
        try:
            if sections:
                plan, rep = _plan_sections(casing, scanner, cand_options, cand, cell)
            else:
                plan, rep = _plan_standoffs(casing, scanner, options, cand, cell, specs)
        except PlanningError:
            if last:
                raise
            continue
        if rep.verified or last:
            break
    if report is not None:
        for name in ('rings', 'verified', 'failures', 'iterations', 'positioner_turns',
                     'mode', 'duration', 'standoffs'):
            setattr(report, name, getattr(rep, name))
    return plan


def _plan_standoffs(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
                    opts: OptimizeOptions, cell: CellCheck, specs: List[planmod.RingSpec]
                    ) -> Tuple[planmod.ScanPlan, OptimizeReport]:
    """Plan every sector mode with the standoffs of ``opts``; the best plan and its report.

    :param casing: casing.
    :param scanner: scanner.
    :param options: planner options.
    :param opts: optimisation options (their standoffs, extra sides, sector modes).
    :param cell: the cell check.
    :param specs: rings.
    :returns: ``(plan, report)``: verified plans first, then the shortest program.
    :raises PlanningError: when a ring has no presentation window.
    """
    ring_scanners = _ring_scanners(specs, scanner, opts)
    standoffs = [sc.standoff for sc in ring_scanners]
    bounds = [max_deflection(s.radius, sc, s.surface) for s, sc in zip(specs, ring_scanners)]
    gammas = _ring_gammas(specs, bounds, opts)
    cone = planmod._cone_of(casing)
    windows = []
    for k, (spec, g) in enumerate(zip(specs, gammas)):
        window, flip = presentation_window(spec, g, cone.cone_angle, ring_scanners[k],
                                           cell, opts)
        if window is None:
            raise PlanningError(
                f'optimized: ring {k} ({spec.surface}, z = {spec.height:.3f} m) has no '
                'presentation azimuth where the robot reaches it without contact and the '
                'tracker sees the scanner; change the cell (robot distance, tracker '
                'placement) or the casing placement')
        windows.append((window, flip))
    best: Optional[Tuple[float, planmod.ScanPlan, OptimizeReport]] = None
    for mode in opts.sector_modes:
        rep = OptimizeReport(standoffs=list(standoffs))
        plan = _optimize_mode(casing, scanner, options, opts, cell, specs, gammas,
                              bounds, windows, mode, rep, standoffs)
        duration = cell.program_duration(plan)
        key = (0 if rep.verified else 1, duration)
        if best is None or key < (0 if best[2].verified else 1, best[0]):
            best = (duration, plan, rep)
    assert best is not None
    return best[1], best[2]


def _plan_sections(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
                   opts: OptimizeOptions, cell: CellCheck
                   ) -> Tuple[planmod.ScanPlan, OptimizeReport]:
    """:func:`_plan_standoffs` for rings per section of a wall profile.

    The rings come from the ring design (:func:`casescan_planner.core.plan.
    section_ring_specs`; ``standoff_outer`` / ``standoff_inner`` fix a wall's standoff,
    ``gamma_margin`` is its deflection margin). A ring the cell cannot present (no
    presentation window) or whose poses still fail the verification after the rounds is
    left out by section name with the reason, and the rest is planned again without it.

    :returns: ``(plan, report)``.
    :raises PlanningError: when no ring is left.
    """
    fixed = (('outer', float(opts.standoff_outer)), ('inner', float(opts.standoff_inner)))
    specs, left = planmod.section_ring_specs(casing, scanner, options,
                                             margin=opts.gamma_margin, fixed_standoffs=fixed)
    left_out = [lo.describe() for lo in left]
    where = f'the cell {cell.name!r}' if cell.name else 'the cell'
    for _ in range(3):
        keep, windows = [], []
        for spec in specs:
            sc = planmod.scanner_at_standoff(scanner, spec.standoff, f'{spec.section} ring')
            g = _ring_gammas([spec], [spec.gamma_max], opts)[0]
            window, flip = presentation_window(spec, g, 0.0, sc, cell, opts)
            if window is None:
                left_out.append(_ring_left_out(spec, f'no presentation azimuth in {where}: '
                                                     'the robot does not reach it without '
                                                     'contact while the tracker sees the '
                                                     'scanner'))
                continue
            keep.append(spec)
            windows.append((window, flip))
        specs = keep
        if not specs:
            raise PlanningError('optimized: nothing of the casing can be scanned in the cell: '
                                + '; '.join(left_out))
        bounds = [s.gamma_max for s in specs]
        gammas = _ring_gammas(specs, bounds, opts)
        best: Optional[Tuple[float, planmod.ScanPlan, OptimizeReport]] = None
        for mode in opts.sector_modes:
            rep = OptimizeReport(standoffs=[s.standoff for s in specs])
            plan = _optimize_mode(casing, scanner, options, opts, cell, specs, gammas,
                                  bounds, windows, mode, rep, None, tuple(left_out))
            duration = cell.program_duration(plan)
            key = (0 if rep.verified else 1, duration)
            if best is None or key < (0 if best[2].verified else 1, best[0]):
                best = (duration, plan, rep)
        assert best is not None
        _, plan, rep = best
        if rep.verified:
            return plan, rep
        bad = sorted({int(plan.ring_index[i]) for i, _ in rep.failures})
        why = {int(plan.ring_index[i]): reason for i, reason in rep.failures}
        for r in bad:
            left_out.append(_ring_left_out(specs[r], f'it fails in {where} ({why[r]})'))
        specs = [s for k, s in enumerate(specs) if k not in bad]
        if not specs:
            raise PlanningError('optimized: nothing of the casing can be scanned in the cell: '
                                + '; '.join(left_out))
    return plan, rep


def _ring_left_out(spec: planmod.RingSpec, reason: str) -> str:
    """Return the left-out line of one ring of a section."""
    what = 'face' if spec.surface == 'face' else f'{spec.surface} wall'
    return (f'{spec.section} ({what}, ring at z {spec.height:.3f} m, r {spec.radius:.3f} m) '
            f'left out: {reason}')


def _ring_scanners(specs: List[planmod.RingSpec], scanner: ScannerModel,
                   opts: OptimizeOptions) -> List[ScannerModel]:
    """Scanner model per ring with the ring's standoff (``standoff_outer`` / ``_inner``).

    :param specs: rings.
    :param scanner: the scanner.
    :param opts: options.
    :returns: one model per ring (``scanner`` itself where the standoff is unchanged).
    :raises PlanningError: on a standoff outside the scanner's band.
    """
    out = []
    for spec in specs:
        aw = float(opts.standoff_outer if spec.surface == 'outer' else opts.standoff_inner)
        out.append(scanner if aw == 0.0 else planmod.scanner_at_standoff(
            scanner, aw, f'standoff_{spec.surface} (0 = the scanner\'s)'))
    return out


def _ring_gammas(specs: List[planmod.RingSpec], bounds: List[float],
                 opts: OptimizeOptions) -> List[float]:
    """Deflection angle per ring: the bound minus the margin, then the extra sides.

    :param specs: rings.
    :param bounds: field-model gamma_max per ring, rad.
    :param opts: options (``gamma_margin``, ``extra_sides_outer``, ``extra_sides_inner``).
    :returns: gamma per ring, rad; ``2 pi / (n + extra)`` where sides are added.
    """
    out = []
    for spec, b in zip(specs, bounds):
        extra = int(opts.extra_sides_outer if spec.surface == 'outer'
                    else opts.extra_sides_inner)
        g = max(b - opts.gamma_margin, math.radians(0.5))
        if extra:
            g = 2.0 * math.pi / (planmod.ceil_count(2.0 * math.pi / g) + extra)
        out.append(g)
    return out


def _optimize_mode(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
                   opts: OptimizeOptions, cell: CellCheck, specs: List[planmod.RingSpec],
                   gammas: List[float], bounds: List[float],
                   windows: List[Tuple[Tuple[float, float], bool]], mode: str,
                   report: OptimizeReport, standoffs: Optional[List[float]] = None,
                   left_out: Tuple[str, ...] = ()) -> planmod.ScanPlan:
    """Sector the rings in one mode, build, verify and narrow failing windows."""
    sectors: Dict[int, RingSectors] = {}
    for k, ((window, flip), g) in enumerate(zip(windows, gammas)):
        n = planmod.ceil_count(2.0 * math.pi / g)
        per, count = _sector_plan(n, window, opts, mode)
        sectors[k] = RingSectors(k, specs[k].surface, window, per, count, flip)
    plan = _build(casing, scanner, options, specs, gammas, bounds, sectors, cell, standoffs,
                  left_out)
    for it in range(1, opts.iterations + 1):
        report.iterations = it
        check = cell.verify_plan(plan, opts.sample_step)
        failures = check.failures
        report.failures = failures[:20]
        report.verified = check.ok
        if check.ok:
            break
        # narrow the windows of the failing rings by one step on both sides
        for r in sorted({int(plan.ring_index[i]) for i, _ in failures}):
            sec = sectors[r]
            lo, hi = sec.window[0] + opts.window_step, sec.window[1] - opts.window_step
            if hi < lo:
                lo = hi = 0.5 * (sec.window[0] + sec.window[1])
            per, count = _sector_plan(plan.rings[r].postures,
                                      (lo, hi + 2.0 * opts.window_margin), opts, mode)
            sectors[r] = replace(sec, window=(lo, hi), sides_per_sector=per, sectors=count)
        plan = _build(casing, scanner, options, specs, gammas, bounds, sectors, cell,
                      standoffs, left_out)
    report.rings = [sectors[k] for k in sorted(sectors)]
    report.positioner_turns = int(np.count_nonzero(np.abs(np.diff(plan.positioner_yaw))
                                                   > 1e-9))
    report.mode = mode
    report.duration = cell.program_duration(plan)
    return plan


class OptimizedMethod:
    """Method ``'optimized'`` (see the module docstring): :func:`optimize_plan` for the cell."""

    name: ClassVar[str] = METHOD
    summary: ClassVar[str] = ("gamma_max minus a margin, rings cut into positioner sectors, "
                              'per-pose positioner yaw, verified against the cell check '
                              '(IK, collisions, tracker line of sight)')
    options_type: ClassVar[Type[MethodOptions]] = OptimizeOptions
    needs_cell: ClassVar[bool] = True
    cell_verified: ClassVar[bool] = True

    def plan(self, casing: Any, scanner: ScannerModel, plan_options: planmod.PlanOptions,
             method_options: MethodOptions, cell: Optional[CellCheck]) -> planmod.ScanPlan:
        """Plan for ``cell`` (see :class:`casescan_planner.core.methods.PlanMethod`).

        :raises PlanningError: without a cell check, or when a ring has no feasible
            presentation azimuth or the plan cannot be verified.
        """
        if cell is None:
            raise PlanningError("method 'optimized' plans for a cell and needs a cell check")
        assert isinstance(method_options, OptimizeOptions)
        report = OptimizeReport()
        plan = optimize_plan(casing, scanner, cell, plan_options, method_options, report)
        if not report.verified:
            first = ', '.join(f'pose {i}: {why}' for i, why in report.failures[:3])
            raise PlanningError(
                f"optimized: no plan verified for {cell.name} after {report.iterations} "
                f'rounds ({len(report.failures)} failing poses, e.g. {first}); change the '
                'cell or the options (optimized.window_margin, optimized.iterations)')
        return plan


__all__ = ['OptimizeOptions', 'OptimizeReport', 'RingSectors', 'OptimizedMethod',
           'optimize_plan', 'presentation_window', 'METHOD']
