"""Planning method ``'optimized'``: the paper's rings, cut into positioner sectors (ROS-free).

Importing this module registers ``'optimized'`` in
:data:`casescan_planner.core.plan.METHODS`; the entry point with a cell is
:func:`optimize_plan`.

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
that keeps the flange above the scanner (:func:`~.reach.mount_equivalent_poses`; the field
is symmetric under that turn), so the plan is executable as it stands.

Constraints are checked on the finished plan with the simulator's own models
(:class:`~.cell_check.CellModels`: IK continuous along the path, collisions, tracker line
of sight at every sampled scan pose and during every positioner turn and transit move,
:func:`verify_plan`); a ring whose samples fail has
its window narrowed on the failing side and is planned again. The objective, coverage, is
confirmed with :func:`~.coverage_estimate.estimate_coverage` by the caller or by
the coverage study, :mod:`casescan_bringup.coverage_study`.

Frames: plan poses in the workpiece frame; ``psi`` and yaw about the workpiece axis, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from casescan_planner.core import plan as planmod
from casescan_planner.core import transforms as tf
from casescan_planner.core.field import max_deflection
from casescan_planner.core.kinds import APPROACH, RETREAT
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlanningError

from casescan_scanner_sim.core.cell import CellLayout, default_cell, pose_view_azimuth
from casescan_scanner_sim.core.cell_check import CellMasks, CellModels, cell_masks
from casescan_scanner_sim.core.motion import program_duration
from casescan_scanner_sim.core.plan_samples import ScanSamples, motion_samples
from casescan_scanner_sim.core.reach import mount_equivalent_poses

METHOD = 'optimized'


@dataclass(frozen=True)
class OptimizeOptions:
    """Options of :func:`optimize_plan` (SI units).

    :param gamma_margin: subtracted from the field model's gamma_max of each ring, rad.
    :param window_step: resolution of the presentation-azimuth scan, rad.
    :param window_margin: kept free at each end of the window, rad.
    :param target_margin: targets needed beyond the tracker's ``min_targets`` in the
        window scan (robustness along the moves).
    :param max_sector: largest sector, rad (caps the positioner turn).
    :param sample_step: spacing of the verified poses along the moves, m.
    :param iterations: re-planning rounds when the verification fails.
    :param sector_modes: candidate sectorings, tried in turn; the plan with the shortest
        simulated program wins: ``'side'`` turns the positioner at every posture adjustment
        (the robot repeats one world move; the turn overlaps the adjustment in the robot
        program), ``'sector'`` keeps the yaw over as many sides as the window holds.
    :param extra_sides_outer: polygon sides added to every outer ring beyond the field
        model's count ``ceil(2 pi / (gamma_max - gamma_margin))``; the deflection angle
        becomes ``2 pi / n``. More sides overlap neighbouring fields more (about one
        posture adjustment of simulated time per side, the scan length shrinks slightly).
    :param extra_sides_inner: the same for the inner rings.
    :param standoff_outer: viewing distance of the outer rings along the wall normal, m,
        inside the scanner's band; 0 = the scanner's standoff (0.30 m).
    :param standoff_inner: the same for the inner rings. A shorter distance concentrates
        the points on a smaller field (density ~ 1 / AW^2) and moves the inner path
        outward, so an inner wall point stays longer in the field: about
        ``(R - AW) / (R AW)`` times more points per area for wall radius ``R``. The field
        model's gamma_max, the presentation windows and the verification use it.
        Default 0.27 m: on the paper casing the inner wall goes from 99.74 % (0.30 m) to
        99.99 % in the full simulation (99.98 % with a 0.2 s trigger lag) for 14.6 s more
        program time (622.9 s, paper method 667.4 s); the measured trade-off of these
        options is in ``docs/coverage_study.md``.
    :param standoff_fallback: when no verified plan (or no presentation window) exists
        with ``standoff_outer`` / ``standoff_inner``, plan again with the scanner's
        standoff on every ring (the report's ``standoffs`` say which was used).
    """

    gamma_margin: float = math.radians(0.05)
    window_step: float = math.radians(5.0)
    window_margin: float = math.radians(2.5)
    target_margin: int = 1
    max_sector: float = math.radians(90.0)
    sample_step: float = 0.03
    iterations: int = 4
    sector_modes: Tuple[str, ...] = ('side', 'sector')
    extra_sides_outer: int = 0
    extra_sides_inner: int = 0
    standoff_outer: float = 0.0
    standoff_inner: float = 0.27
    standoff_fallback: bool = True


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


def _base_yaw(layout: CellLayout) -> float:
    W0 = layout.world_from_workpiece(0.0)
    return math.atan2(W0[1, 0], W0[0, 0])


def presentation_window(spec: planmod.RingSpec, gamma: float, cone_angle: float,
                        scanner: ScannerModel, models: CellModels, opts: OptimizeOptions,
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
    :param models: cell models.
    :param opts: options.
    :returns: ``((psi_lo, psi_hi) or None, flip)``.
    """
    from casescan_scanner_sim.core.executor import tool0_in_base
    lay, world, tracker, kin = models.layout, models.world, models.tracker, models.kin
    _, pos, rot, _ = planmod.build_ring(spec, gamma, cone_angle, scanner, 0, 0)
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    T[:, :3, :3] = rot[:3]
    T[:, :3, 3] = pos[[0, 1, -2]]
    T[2, :3, :3] = rot[0]
    T[2, :3, 3] = pos[0] - (pos[1] - pos[0])          # other end of side 0
    az = float(pose_view_azimuth(T[:1])[0])
    base = _base_yaw(lay)
    need = int(tracker.min_targets) + int(opts.target_margin)
    psis = np.arange(-math.pi, math.pi, opts.window_step)
    ok = np.zeros(len(psis), dtype=bool)
    flip_votes = 0
    for j, psi in enumerate(psis):
        yaw = psi - base - az
        P, flip = mount_equivalent_poses(T, lay, np.full(3, yaw))
        good = True
        for k in range(3):
            sols = kin.inverse(tool0_in_base(lay, P[k], yaw))
            found = False
            for q in sols:
                world.set_positioner_yaw(yaw)
                world.set_joints(q)
                if world.check_collisions(0.0):
                    continue
                if tracker.visibility(world.scanner_pose(), world).n_visible >= need:
                    found = True
                    break
            if not found:
                good = False
                break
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
                layout: CellLayout) -> np.ndarray:
    """Positioner yaw per pose from the ring sectors (continuous, unwrapped)."""
    base = _base_yaw(layout)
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


def verify_plan(plan: Any, models: CellModels, step: float = 0.03
                ) -> Tuple[bool, List[Tuple[int, str]], ScanSamples, CellMasks, np.ndarray]:
    """Check a plan with explicit yaw against the cell: reach, contacts, tracking on scans.

    :param plan: plan with ``positioner_yaw``.
    :param models: cell models.
    :param step: sample spacing, m.
    :returns: ``(ok, failures, samples, masks, is_scan)``; failures ``(pose index,
        reason)``, one per pose.
    """
    yaw = np.asarray(plan.positioner_yaw, float)
    samples, is_scan = motion_samples(plan, yaw, step)
    masks = cell_masks(samples, models.layout, models.world, models.tracker, models.kin)
    bad = ~masks.robot_ok | (is_scan & ~masks.tracked)
    failures: List[Tuple[int, str]] = []
    seen = set()
    for k in np.flatnonzero(bad):
        i = int(samples.pose_index[k])
        if i not in seen:
            seen.add(i)
            failures.append((i, masks.reasons[k] or 'untracked'))
    return not failures, failures, samples, masks, is_scan


def _build(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
           specs: List[planmod.RingSpec], gammas: List[float], bounds: List[float],
           sectors: Dict[int, RingSectors], layout: CellLayout,
           standoffs: Optional[List[float]] = None) -> planmod.ScanPlan:
    plan = planmod.assemble_plan(casing, scanner, options, specs, gammas, bounds, METHOD,
                                 standoffs=standoffs)
    yaw = _assign_yaw(plan, sectors, layout)
    quat = _apply_flips(plan, sectors)
    turns = int(np.count_nonzero(np.abs(np.diff(yaw)) > 1e-9))
    note = (f'optimized: {turns} positioner turns, sectors per ring '
            f'{[sectors[r.index].sectors for r in plan.rings]}')
    return replace(plan, positioner_yaw=yaw, quaternions=quat, notes=plan.notes + (note,))


def optimize_plan(casing: Any, scanner: ScannerModel, layout: Optional[CellLayout] = None,
                  options: Optional[planmod.PlanOptions] = None,
                  opts: Optional[OptimizeOptions] = None,
                  models: Optional[CellModels] = None,
                  report: Optional[OptimizeReport] = None) -> planmod.ScanPlan:
    """Plan rings with positioner sectors for a cell (see the module docstring).

    :param casing: ``ConeCasing`` or ``MeshCasing``.
    :param scanner: scanner model.
    :param layout: cell layout (default :func:`~.cell.default_cell`).
    :param options: planner options (``surfaces``, ``speed``, ``adjust_time``,
        compensation, approach distances); the method field is ignored.
    :param opts: optimisation options.
    :param models: prebuilt cell models for this casing and layout (optional).
    :param report: filled with the decisions and the verification when given.
    :returns: the plan, ``method = 'optimized'``, ``positioner_yaw`` set for every pose.
    :raises PlanningError: when a ring has no feasible presentation azimuth in the cell.
    """
    layout = layout or default_cell()
    options = replace(options or planmod.PlanOptions(surfaces='both'), method=METHOD)
    opts = opts or OptimizeOptions()
    for mode in opts.sector_modes:
        if mode not in ('side', 'sector'):
            raise PlanningError(f"sector_modes must hold 'side' and/or 'sector', got {mode!r}")
    own = models is None
    models = models or CellModels(casing, layout)
    try:
        specs, _ = planmod.ring_specs(casing, scanner, options)
        _ring_scanners(specs, scanner, opts)            # bad options raise, no fallback
        _ring_gammas(specs, [math.radians(1.0)] * len(specs), opts)
        candidates = [opts]
        if opts.standoff_fallback and (opts.standoff_outer or opts.standoff_inner):
            candidates.append(replace(opts, standoff_outer=0.0, standoff_inner=0.0))
        for k, cand in enumerate(candidates):
            last = k == len(candidates) - 1
            try:
                plan, rep = _plan_standoffs(casing, scanner, options, cand, models, specs)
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
    finally:
        if own:
            models.close()


def _plan_standoffs(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
                    opts: OptimizeOptions, models: CellModels, specs: List[planmod.RingSpec]
                    ) -> Tuple[planmod.ScanPlan, OptimizeReport]:
    """Plan every sector mode with the standoffs of ``opts``; the best plan and its report.

    :param casing: casing.
    :param scanner: scanner.
    :param options: planner options.
    :param opts: optimisation options (their standoffs, extra sides, sector modes).
    :param models: cell models.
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
                                           models, opts)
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
        plan = _optimize_mode(casing, scanner, options, opts, models, specs, gammas,
                              bounds, windows, mode, rep, standoffs)
        duration = program_duration(plan)
        key = (0 if rep.verified else 1, duration)
        if best is None or key < (0 if best[2].verified else 1, best[0]):
            best = (duration, plan, rep)
    assert best is not None
    return best[1], best[2]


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
    :raises PlanningError: on a negative number of extra sides.
    """
    out = []
    for spec, b in zip(specs, bounds):
        extra = int(opts.extra_sides_outer if spec.surface == 'outer'
                    else opts.extra_sides_inner)
        if extra < 0:
            raise PlanningError(f'extra_sides_{spec.surface} must be >= 0, got {extra}')
        g = max(b - opts.gamma_margin, math.radians(0.5))
        if extra:
            g = 2.0 * math.pi / (planmod.ceil_count(2.0 * math.pi / g) + extra)
        out.append(g)
    return out


def _optimize_mode(casing: Any, scanner: ScannerModel, options: planmod.PlanOptions,
                   opts: OptimizeOptions, models: CellModels, specs: List[planmod.RingSpec],
                   gammas: List[float], bounds: List[float],
                   windows: List[Tuple[Tuple[float, float], bool]], mode: str,
                   report: OptimizeReport, standoffs: Optional[List[float]] = None
                   ) -> planmod.ScanPlan:
    """Sector the rings in one mode, build, verify and narrow failing windows."""
    layout = models.layout
    sectors: Dict[int, RingSectors] = {}
    for k, ((window, flip), g) in enumerate(zip(windows, gammas)):
        n = planmod.ceil_count(2.0 * math.pi / g)
        per, count = _sector_plan(n, window, opts, mode)
        sectors[k] = RingSectors(k, specs[k].surface, window, per, count, flip)
    plan = _build(casing, scanner, options, specs, gammas, bounds, sectors, layout, standoffs)
    for it in range(1, opts.iterations + 1):
        report.iterations = it
        ok, failures, _, _, _ = verify_plan(plan, models, opts.sample_step)
        report.failures = failures[:20]
        report.verified = ok
        if ok:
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
        plan = _build(casing, scanner, options, specs, gammas, bounds, sectors, layout,
                      standoffs)
    report.rings = [sectors[k] for k in sorted(sectors)]
    report.positioner_turns = int(np.count_nonzero(np.abs(np.diff(plan.positioner_yaw))
                                                   > 1e-9))
    report.mode = mode
    report.duration = program_duration(plan)
    return plan


def _method_optimized(casing: Any, scanner: ScannerModel,
                      options: planmod.PlanOptions) -> planmod.ScanPlan:
    """Registry entry: :func:`optimize_plan` in the default cell."""
    return optimize_plan(casing, scanner, default_cell(), options)


def register() -> None:
    """Register ``'optimized'`` in the planner's method registry (idempotent)."""
    planmod.register_method(METHOD, _method_optimized)


register()

__all__ = ['OptimizeOptions', 'OptimizeReport', 'RingSectors',
           'optimize_plan', 'presentation_window', 'verify_plan',
           'register', 'METHOD']
