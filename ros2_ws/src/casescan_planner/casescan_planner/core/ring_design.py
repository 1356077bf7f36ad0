"""Rings of every section of a casing: standoff and pitch per ring, face rings, refusals.

The casing is its wall profile (:mod:`.profile`). Every conical or cylindrical segment of
the outer and the inner wall gets the paper's rings (Eq. 2-18) with that segment's signed
half-angle ``beta``; every radial face (flange faces, steps, end rims) gets face rings, the
scanner looking along the axis over the annulus. What the scanner cannot reach is left out
by section name with the reason (:class:`LeftOut`); the rest is planned.

**Wall rings: standoff and pitch chosen for time (Eq. 18).** A segment of slant length
``L`` is scanned by ``k`` rings whose field centres are spread evenly along it, at
``s_i = (2 i - 1) L / (2 k)`` from its bottom (the paper's overlap compensation, Eq. 16-17:
the repeated area is shared by all rings), so the pitch is ``L / k``. Ring ``i`` is viewed
along the wall normal from a standoff ``AW_i`` of its own. The field grows with the
standoff (``field_size``: ``h(AW) = field_height AW / standoff``), and the rings must
overlap by the fraction ``ring_overlap`` of the field: ``(1 - ring_overlap) h(AW_i) >=
L / k``. The time of a segment is Eq. 18 over its rings,
``T = sum_i (S_i / v + n_i t) + (k - 1) (L / k) / v`` with the polygon's scan length
``S_i = 2 n_i rho_i tan(pi / n_i)``, ``rho_i = R_i +/- AW_i cos(beta)`` and
``n_i = ceil(2 pi / (gamma_max(R_i, AW_i) - margin))`` (Eq. 4, 10 via
:func:`~.field.max_deflection`). A ring is feasible at ``AW`` when

* the fan stays in the band (``gamma_max`` exists and exceeds the margin by 0.5 deg),
* the vertical sector stays in the band at the side ends (``(AW + sag) / cos(theta / 2)
  <= standoff_max``, ``AW - sag >= standoff_min``, ``sag = rho (1 / cos(pi / n) - 1)``),
* the scanner body keeps its clearance from the part and the support at the tangent
  point and at a vertex (:class:`~.meridian.Meridian`), and an inner ring's path radius is
  at least ``min_inner_path_radius``,
* the lines of sight from the scanner to the ring's part of the segment (meridian plane)
  reach it first,
* the mean point density ``point_rate / (u h)`` (``u = v R / rho``: the speed at which the
  wall passes through the field) is at least ``min_point_density``.

For a given ``k`` the rings are independent (the rises are ``L / k`` each), so each ring
takes its own best ``AW``. On an interval of ``AW`` where ``n`` and feasibility do not
change, ``T_i`` is linear in ``rho``, i.e. monotone in ``AW`` (outer: increasing, inner:
decreasing), so its minimum lies at an end of such an interval. The optimiser evaluates
``n`` and feasibility on a 0.5 mm grid of ``AW``, refines every change between two grid
points by bisection (to 1e-7 m) and takes the best interval end; then the best ``k`` from
``ceil(L / ((1 - overlap) h(AW_hi)))`` up. ``test_core_ring_design`` checks it against a
brute-force search on a much finer grid. ``ring_standoff = 'fixed'`` is the paper's model
instead: the scanner's standoff on every ring and Eq. 11 rings (``ceil(L / h)``, with or
without the compensation).

**Standoff range.** By default ``[standoff_min / cos(theta / 2), standoff_max cos(theta /
2)]``: every ray of the vertical sector on a flat wall then has depth and length inside
the band (0.2207-0.3625 m for the paper's scanner); ``plan.standoff_range`` narrows it.

**Face rings.** An annulus ``[r_in, r_out]`` of a face at ``z_f`` is seen from the open
side of the face, the view tilted in the meridian plane by ``tilt`` from the face normal
(0 = along the axis; a tilt lets the scanner body clear a wall next to the face and see
into the corner under an overhang). The footprint of the field on the face
(:func:`~.field.face_footprint`) and the deflection bound of
:func:`~.field.face_deflection` (coverage of the annulus at the ends of each polygon
side) give ``n``; tilt, standoff and the footprint's radial position are searched on a grid
(2 deg, 5 mm, 4 positions) for the smallest Eq. 18 time under the same body, sight and
density constraints. A face wider than one footprint gets concentric face rings. The
bottom end face (the ``-z`` face at the part's base) is where the part stands on the
fixture: it is left out.

**Partly reachable walls.** When no layout exists for a whole segment (e.g. an inner wall
whose bore narrows below the size of the scanner body), the reachable part is found (the
ring centres that have some feasible standoff, the largest run of them) and planned alone;
the rest is left out with the constraint that failed there.

Units m, rad, s; meridian plane ``(r, z)`` of the workpiece frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core.field import (GAMMA_CAP_FRACTION, face_deflection, face_footprint,
                                         field_size, max_deflection, max_deflection_many)
from casescan_planner.core.meridian import Meridian
from casescan_planner.core.profile import ProfileSegment, WallProfile
from casescan_planner.core.rings import ceil_count
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlanningError

#: Grid spacing of the standoff search for wall rings, m.
AW_STEP = 0.0005
#: Smallest deflection a ring may use, rad (as methods 'model' and 'optimized').
MIN_GAMMA = math.radians(0.5)
#: Margin kept from the vertical band limits in the wall-ring feasibility test, m.
BAND_MARGIN = 0.001
#: Tilts, standoff step and footprint positions of the face-ring search.
FACE_TILTS = np.radians(np.arange(-60.0, 60.0 + 1e-9, 2.0))
FACE_AW_STEP = 0.005
FACE_FOOT_POSITIONS = 4
#: Most concentric face rings per face.
MAX_FACE_RINGS = 6
#: Wall rings per segment at most (the ring-count search stops there).
MAX_SEGMENT_RINGS = 60

#: Names of the constraints, for the reasons of :class:`LeftOut`.
WHY = {'band': 'the laser field leaves the standoff band',
       'body': 'the scanner body does not fit (it would touch the part or its support)',
       'radius': 'the scanner path would come nearer the axis than min_inner_path_radius',
       'sight': 'other parts of the casing hide it from the scanner',
       'density': 'the points would be sparser than min_point_density',
       'support': 'the part stands on it (the fixture holds the base)',
       'footprint': 'the field cannot cover the annulus from any tilt and standoff'}


@dataclass(frozen=True)
class RingDesign:
    """One ring of a section: what it looks at and from where.

    :param surface: ``'outer'``, ``'inner'`` or ``'face'``.
    :param segment: profile segment index.
    :param section: section name.
    :param target: ``(r, z)`` field centre on the surface, m.
    :param normal: ``(n_r, n_z)`` material normal of the surface.
    :param view: ``(d_r, d_z)`` viewing direction (unit), meridian plane at azimuth 0.
    :param standoff: viewing distance AW from the scanner to ``target`` along ``view``, m.
    :param beta: the segment's signed half-angle, rad (faces: pi / 2).
    :param gamma_max: largest deflection of the field model for this ring, rad.
    :param postures: polygon sides with the margin, ``ceil(2 pi / (gamma_max - margin))``.
    :param pitch: extent of the surface this ring covers (along the generatrix; faces:
        radially), m.
    :param time: Eq. 18 time of the ring alone, ``S / v + n t``, s.
    """

    surface: str
    segment: int
    section: str
    target: Tuple[float, float]
    normal: Tuple[float, float]
    view: Tuple[float, float]
    standoff: float
    beta: float
    gamma_max: float
    postures: int
    pitch: float
    time: float

    @property
    def scanner_point(self) -> Tuple[float, float]:
        """``(r, z)`` of the scanner TCP at the ring's tangent point, m."""
        return (self.target[0] - self.standoff * self.view[0],
                self.target[1] - self.standoff * self.view[1])


@dataclass(frozen=True)
class LeftOut:
    """A surface (or part of one) the plan leaves out, and why.

    :param section: section name.
    :param surface: ``'outer'``, ``'inner'`` or ``'face'``.
    :param segment: profile segment index.
    :param extent: where, e.g. ``'z 0.000-0.214 m'``.
    :param reason: why it cannot be scanned.
    """

    section: str
    surface: str
    segment: int
    extent: str
    reason: str

    def describe(self) -> str:
        """One line: section, surface, extent and reason."""
        what = 'face' if self.surface == 'face' else f'{self.surface} wall'
        return f'{self.section} ({what}, {self.extent}) left out: {self.reason}'


@dataclass(frozen=True)
class RingSet:
    """The designed rings of a casing and what was left out.

    :param rings: ring designs, in no particular order (the plan orders them).
    :param left_out: surfaces not planned.
    """

    rings: Tuple[RingDesign, ...]
    left_out: Tuple[LeftOut, ...]


@dataclass(frozen=True)
class DesignSettings:
    """Everything the ring design needs besides the profile and the scanner.

    :param walls: walls to plan, some of ``('outer', 'inner')``.
    :param faces: plan face rings.
    :param mode: ``'optimal'`` (standoff and pitch for Eq. 18) or ``'fixed'`` (the
        scanner's standoff, Eq. 11 rings).
    :param standoff_range: ``(lo, hi)`` of wall and face standoffs, m.
    :param fixed_standoffs: ``{'outer': AW, 'inner': AW}`` that override the choice for a
        wall (0 or absent: chosen).
    :param overlap: fraction of the field height neighbouring rings share (and face
        footprints give up at each end).
    :param margin: subtracted from gamma_max, rad.
    :param speed: v, m/s.
    :param adjust_time: t, s.
    :param min_density: points per m^2 at least (0: no limit).
    :param min_inner_path_radius: m.
    :param compensate: fixed mode: spread the rings evenly (Eq. 16-17).
    """

    walls: Tuple[str, ...] = ('outer', 'inner')
    faces: bool = True
    mode: str = 'optimal'
    standoff_range: Tuple[float, float] = (0.0, 0.0)
    fixed_standoffs: Tuple[Tuple[str, float], ...] = ()
    overlap: float = 0.1
    margin: float = 0.0
    speed: float = 0.04
    adjust_time: float = 0.5
    min_density: float = 0.0
    min_inner_path_radius: float = 0.05
    compensate: bool = True


def standoff_limits(scanner: ScannerModel, requested: Tuple[float, float] = (0.0, 0.0)
                    ) -> Tuple[float, float]:
    """Return the standoff range of the ring design (module docstring), m.

    :param scanner: scanner model.
    :param requested: ``(lo, hi)``; a 0 takes the derived end.
    :returns: ``(lo, hi)``.
    :raises PlanningError: when the range is empty or outside the scanner's band.
    """
    half = 0.5 * scanner.sector_angle
    lo = scanner.standoff_min / math.cos(half)
    hi = scanner.standoff_max * math.cos(half)
    lo = float(requested[0]) or lo
    hi = float(requested[1]) or hi
    if not scanner.standoff_min <= lo < hi <= scanner.standoff_max:
        raise PlanningError(
            f'plan.standoff_range must lie inside the scanner band [{scanner.standoff_min}, '
            f'{scanner.standoff_max}] m with lo < hi, got [{lo:.4f}, {hi:.4f}] m (with the '
            f'sector angle {math.degrees(scanner.sector_angle):.1f} deg the widest usable '
            f'range is [{scanner.standoff_min / math.cos(half):.4f}, '
            f'{scanner.standoff_max * math.cos(half):.4f}] m)')
    return lo, hi


def _polygon_time(n: np.ndarray, rho: np.ndarray, speed: float, adjust: float) -> np.ndarray:
    """Eq. 18 time of polygon rings: ``2 n rho tan(pi / n) / v + n t``, s."""
    n = np.asarray(n, dtype=float)
    return 2.0 * n * rho * np.tan(np.pi / n) / speed + n * adjust


def _frame(view: Tuple[float, float], phi: float) -> np.ndarray:
    """Scanner orientation at azimuth ``phi`` looking along the meridian ``view``."""
    er = np.array([math.cos(phi), math.sin(phi), 0.0])
    et = np.array([-math.sin(phi), math.cos(phi), 0.0])
    z = view[0] * er + np.array([0.0, 0.0, view[1]])
    return np.column_stack([et, np.cross(z, et), z])


def ring_test_poses(scanner_point: Tuple[float, float], view: Tuple[float, float], n: int
                    ) -> Tuple[np.ndarray, np.ndarray]:
    """Return the tangent pose and the first vertex pose of a ring (clearance tests).

    :param scanner_point: ``(rho, z_s)`` of the scanner at the tangent point, m.
    :param view: viewing direction ``(d_r, d_z)``.
    :param n: polygon sides.
    :returns: ``(positions (2, 3), rotations (2, 3, 3))``.
    """
    rho, zs = scanner_point
    half = math.pi / n
    R = _frame(view, 0.0)
    pos = np.array([[rho, 0.0, zs], [rho, rho * math.tan(half), zs]])
    return pos, np.stack([R, R])


class RingDesigner:
    """Designs the rings of one profile for one scanner (see the module docstring).

    :param profile: the wall section.
    :param scanner: scanner model (its standoff is the fixed mode's; band, fans, rate).
    :param settings: design settings.
    :param meridian: obstacles and body (default: built from the profile).
    """

    def __init__(self, profile: WallProfile, scanner: ScannerModel, settings: DesignSettings,
                 meridian: Optional[Meridian] = None) -> None:
        """Keep the inputs and derive the standoff range."""
        self.profile = profile
        self.scanner = scanner
        self.settings = settings
        self.meridian = meridian or Meridian(profile)
        self.aw_lo, self.aw_hi = standoff_limits(scanner, settings.standoff_range)
        self.fixed = dict(settings.fixed_standoffs)
        for wall, aw in self.fixed.items():
            if aw and not self.aw_lo - 1e-12 <= aw <= self.aw_hi + 1e-12 \
                    and not (settings.mode == 'fixed' and aw == scanner.standoff):
                raise PlanningError(f'standoff_{wall} {aw} m lies outside the standoff '
                                    f'range [{self.aw_lo:.4f}, {self.aw_hi:.4f}] m')
        self._cap = GAMMA_CAP_FRACTION * scanner.fan_angle

    # ------------------------------------------------------------------ all
    def design(self) -> RingSet:
        """Design the rings of every requested surface.

        :returns: the rings and what was left out.
        """
        rings: List[RingDesign] = []
        left: List[LeftOut] = []
        for wall in self.settings.walls:
            for seg in self.profile.segments_of(wall):
                r, lo = self.wall_rings(seg)
                rings += r
                left += lo
        if self.settings.faces:
            for seg in self.profile.segments_of('face'):
                r, lo = self.face_rings(seg)
                rings += r
                left += lo
        return RingSet(tuple(rings), tuple(left))

    def _section(self, seg: ProfileSegment) -> str:
        return self.profile.section_of(seg.index).name

    # ------------------------------------------------------------------ walls
    def _ring_geometry(self, seg: ProfileSegment, s: float) -> Tuple[np.ndarray, float]:
        """Target point and radius of a ring at slant position ``s`` of a wall segment."""
        (r0, z0), beta = seg.bottom, seg.beta
        target = np.array([r0 + s * math.sin(beta), z0 + s * math.cos(beta)])
        return target, float(target[0])

    def evaluate(self, seg: ProfileSegment, s: float, aws: np.ndarray,
                 band_only: bool = False) -> Dict[str, np.ndarray]:
        """Feasibility and time of a wall ring at slant position ``s`` for standoffs ``aws``.

        :param seg: a cone or cylinder segment.
        :param s: slant position of the field centre from the segment's bottom, m.
        :param aws: ``(A,)`` standoffs, m.
        :param band_only: skip the body, sight and density tests.
        :returns: arrays ``gamma``, ``n`` (0 where infeasible), ``rho``, ``time`` (inf where
            infeasible) and one bool array per constraint of :data:`WHY` (True = met).
        """
        st = self.settings
        sc = self.scanner
        aws = np.asarray(aws, dtype=float)
        target, R = self._ring_geometry(seg, s)
        beta = seg.beta
        view = (-seg.normal[0], -seg.normal[1])
        sign = 1.0 if seg.wall == 'outer' else -1.0
        rho = R + sign * aws * math.cos(beta)
        gamma = max_deflection_many(R, sc, seg.wall, aws)
        ok_band = np.isfinite(gamma) & (gamma - st.margin >= MIN_GAMMA)
        n = np.zeros(aws.shape, dtype=np.int64)
        n[ok_band] = np.ceil(2.0 * np.pi / (gamma[ok_band] - st.margin) - 1e-9).astype(np.int64)
        n[ok_band] = np.maximum(n[ok_band], 3)
        safe_n = np.maximum(n, 3)
        sag = np.abs(rho) * (1.0 / np.cos(np.pi / safe_n) - 1.0)
        half = 0.5 * sc.sector_angle
        ok_band &= ((aws + sag) / math.cos(half) <= sc.standoff_max - BAND_MARGIN) \
            & (aws - sag >= sc.standoff_min + BAND_MARGIN)
        ok_radius = rho >= (st.min_inner_path_radius if seg.wall == 'inner' else 1e-6)
        h = field_size(sc, 1.0)[1] * aws
        out = {'gamma': gamma, 'rho': rho, 'band': ok_band, 'radius': ok_radius,
               'pitch': h}
        ok = ok_band & ok_radius
        if not band_only:
            u = st.speed * R / np.maximum(rho, 1e-9)
            density = sc.point_rate / (u * h)
            ok_density = density >= st.min_density if st.min_density > 0 else \
                np.ones(aws.shape, bool)
            ok_body = np.zeros(aws.shape, dtype=bool)
            ok_sight = np.zeros(aws.shape, dtype=bool)
            idx = np.flatnonzero(ok)
            if idx.size:
                zs = target[1] - aws[idx] * view[1]
                rr = rho[idx]
                half_step = np.pi / n[idx]
                R0 = _frame(view, 0.0)
                P = np.zeros((idx.size, 2, 3))
                P[:, :, 0] = rr[:, None]
                P[:, 1, 1] = rr * np.tan(half_step)
                P[:, :, 2] = zs[:, None]
                Rm = np.broadcast_to(R0, (2 * idx.size, 3, 3))
                clear = self.meridian.poses_clear(P.reshape(-1, 3), Rm)
                ok_body[idx] = clear.reshape(-1, 2).all(axis=1)
                lo_s = np.clip(s - 0.5 * h[idx], 0.0, seg.length)
                hi_s = np.clip(s + 0.5 * h[idx], 0.0, seg.length)
                d = np.array([math.sin(beta), math.cos(beta)])
                b0 = np.asarray(seg.bottom)
                u = np.linspace(0.0, 1.0, 5)
                sl = lo_s[:, None] + u[None, :] * (hi_s - lo_s)[:, None]        # (K, 5)
                pts = b0 + sl[..., None] * d                                   # (K, 5, 2)
                eye = np.repeat(np.column_stack([rr, zs])[:, None, :], 5, axis=1)
                seen = self.meridian.sees(eye.reshape(-1, 2), pts.reshape(-1, 2), seg.index)
                ok_sight[idx] = seen.reshape(-1, 5).all(axis=1)
            out.update(body=ok_body, sight=ok_sight, density=ok_density)
            ok = ok & ok_body & ok_sight & ok_density
        n = np.where(ok, n, 0)
        time = np.where(ok, _polygon_time(np.maximum(n, 3), rho, st.speed, st.adjust_time),
                        np.inf)
        out.update(n=n, time=time, ok=ok)
        return out

    def _best_standoff(self, seg: ProfileSegment, s: float, aw_min: float,
                       aw_max: float) -> Optional[Tuple[float, int, float]]:
        """Best standoff of one wall ring in ``[aw_min, aw_max]`` (module docstring).

        :returns: ``(AW, n, time)`` or None when no standoff is feasible.
        """
        if aw_min > aw_max + 1e-12:
            return None
        count = max(2, int(math.ceil((aw_max - aw_min) / AW_STEP)) + 1)
        grid = np.linspace(aw_min, aw_max, count)
        ev = self.evaluate(seg, s, grid)
        key = np.where(ev['ok'], ev['n'], -1)
        cand = [i for i in range(count) if key[i] > 0]
        if not cand:
            return None
        points = [float(grid[i]) for i in cand]
        # refine the changes of n / feasibility between neighbours by bisection where an
        # interval end there could beat the best grid point: within one grid step T moves by
        # at most its slope in AW, 2 n tan(pi / n) / v (cos(beta) <= 1) times the step
        t_best = float(np.min(ev['time']))
        n_safe = np.maximum(ev['n'], 3).astype(float)
        slope = 2.0 * n_safe * np.tan(np.pi / n_safe) / self.settings.speed

        def state(aw: float) -> int:
            e = self.evaluate(seg, s, np.array([aw]))
            return int(e['n'][0]) if e['ok'][0] else -1

        step = float(grid[1] - grid[0]) if count > 1 else 0.0
        for i in range(count - 1):
            if key[i] == key[i + 1]:
                continue
            t_near = min(float(ev['time'][i]), float(ev['time'][i + 1]))
            reach = 1.05 * step * max(float(slope[i]), float(slope[i + 1])) \
                + self.settings.adjust_time
            if not t_near - reach < t_best:
                continue
            lo, hi = float(grid[i]), float(grid[i + 1])
            k_lo = int(key[i])
            while hi - lo > 1e-7:
                mid = 0.5 * (lo + hi)
                if state(mid) == k_lo:
                    lo = mid
                else:
                    hi = mid
            for aw in (lo, hi):
                if state(aw) > 0:
                    points.append(aw)
        pts = np.array(sorted(set(points)))
        ev = self.evaluate(seg, s, pts)
        if not ev['ok'].any():
            return None
        i = int(np.argmin(ev['time']))
        return float(pts[i]), int(ev['n'][i]), float(ev['time'][i])

    def _layout(self, seg: ProfileSegment, s0: float, s1: float, wall_aw: float
                ) -> Optional[Tuple[List[Tuple[float, float, int, float]], float]]:
        """Best ring count and standoffs for the slant range ``[s0, s1]`` of a segment.

        :param wall_aw: fixed standoff of this wall (0: chosen).
        :returns: ``([(s, AW, n, time)], total time)`` or None.
        """
        st = self.settings
        L = s1 - s0
        h_unit = field_size(self.scanner, 1.0)[1]
        keep = 1.0 - st.overlap
        if st.mode == 'fixed':
            aw = wall_aw or self.scanner.standoff
            h = h_unit * aw
            k = ceil_count(L / h)
            if st.compensate:
                centres = [s0 + (2 * i - 1) * L / (2 * k) for i in range(1, k + 1)]
            else:
                centres = [s0 + (2 * i - 1) * 0.5 * h for i in range(1, k + 1)]
            out = []
            for c in centres:
                e = self.evaluate(seg, c, np.array([aw]))
                if not e['ok'][0]:
                    return None
                out.append((c, aw, int(e['n'][0]), float(e['time'][0])))
            total = sum(o[3] for o in out) + (k - 1) * (L / k) / st.speed
            return out, total
        hi = wall_aw or self.aw_hi
        lo = wall_aw or self.aw_lo
        k_min = max(1, ceil_count(L / (keep * h_unit * hi)))
        best: Optional[Tuple[List[Tuple[float, float, int, float]], float]] = None
        for k in range(k_min, MAX_SEGMENT_RINGS + 1):
            pitch = L / k
            aw_min = max(lo, pitch / (keep * h_unit))
            rise = (k - 1) * pitch / st.speed
            if best is not None and rise >= best[1]:
                break
            rings = []
            total = rise
            for i in range(1, k + 1):
                c = s0 + (2 * i - 1) * L / (2 * k)
                pick = self._best_standoff(seg, c, aw_min, hi)
                if pick is None:
                    rings = []
                    break
                rings.append((c, pick[0], pick[1], pick[2]))
                total += pick[2]
                if best is not None and total >= best[1]:
                    break
            if rings and len(rings) == k and (best is None or total < best[1]):
                best = (rings, total)
            # every ring at the bottom of the range already: more rings cannot help
            if aw_min <= lo + 1e-12 and best is not None:
                break
        return best

    def _why(self, seg: ProfileSegment, s: float) -> str:
        """Return why no standoff is feasible at a ring centre (the failing constraint)."""
        _, R = self._ring_geometry(seg, min(max(s, 0.0), seg.length))
        need = self.aw_lo * math.cos(seg.beta) + self.settings.min_inner_path_radius
        if seg.wall == 'inner' and R < need:
            return (f'the bore (r {R:.3f} m there) is too narrow for the scanner: a ring '
                    f'needs r >= {need:.3f} m (nearest standoff {self.aw_lo:.3f} m along the '
                    f'wall normal + min_inner_path_radius '
                    f'{self.settings.min_inner_path_radius} m)')
        grid = np.linspace(self.aw_lo, self.aw_hi, 41)
        ev = self.evaluate(seg, s, grid)
        g = ev['gamma'][np.isfinite(ev['gamma'])]
        margin = self.settings.margin
        if g.size and np.all(g - margin < MIN_GAMMA):
            return (f'the deflection margin {math.degrees(margin):.3f} deg leaves less than '
                    f'0.5 deg (gamma_max is at most {math.degrees(float(g.max())):.3f} deg '
                    'there)')
        for name in ('band', 'radius', 'body', 'sight', 'density'):
            if name in ev and not ev[name].any():
                return WHY[name]
        return WHY['band']

    def wall_rings(self, seg: ProfileSegment) -> Tuple[List[RingDesign], List[LeftOut]]:
        """Rings of one wall segment, and the parts left out.

        :param seg: cone or cylinder segment of the outer or inner wall.
        :returns: ``(rings, left_out)``.
        """
        L = seg.length
        wall_aw = float(self.fixed.get(seg.wall, 0.0) or 0.0)
        layout = self._layout(seg, 0.0, L, wall_aw)
        s0, s1 = 0.0, L
        left: List[LeftOut] = []
        if layout is None:
            # the reachable part: ring centres with some feasible standoff
            grid = np.linspace(0.0, L, max(3, int(math.ceil(L / 0.005)) + 1))
            aws = np.linspace(self.aw_lo, self.aw_hi, 41) if not wall_aw else \
                np.array([wall_aw])
            feas = np.array([bool(self.evaluate(seg, s, aws)['ok'].any()) for s in grid])
            runs, cur = [], None
            for i, f in enumerate(feas):
                if f and cur is None:
                    cur = i
                if (not f or i == len(feas) - 1) and cur is not None:
                    runs.append((cur, i if f else i - 1))
                    cur = None
            if runs:
                a, b = max(runs, key=lambda ab: ab[1] - ab[0])
                sa, sb = float(grid[a]), float(grid[b])
                h_lo = field_size(self.scanner, self.aw_lo)[1] * (1.0 - self.settings.overlap)
                s0 = max(0.0, sa - 0.5 * h_lo) if a > 0 else 0.0
                s1 = min(L, sb + 0.5 * h_lo) if b < len(grid) - 1 else L
                layout = self._layout(seg, s0, s1, wall_aw)
                # shrink toward the feasible run until a layout exists
                for _ in range(40):
                    if layout is not None or s1 - s0 <= 1e-3:
                        break
                    s0 = s0 + (sa - s0) * 0.5 if a > 0 else s0
                    s1 = s1 - (s1 - sb) * 0.5 if b < len(grid) - 1 else s1
                    if a == 0 and b == len(grid) - 1:
                        break
                    layout = self._layout(seg, s0, s1, wall_aw)
            if layout is None:
                left.append(LeftOut(self._section(seg), seg.wall, seg.index,
                                    self._extent(seg, 0.0, L), self._why(seg, 0.5 * L)))
                return [], left
            if s0 > 1e-9:
                left.append(LeftOut(self._section(seg), seg.wall, seg.index,
                                    self._extent(seg, 0.0, s0), self._why(seg, 0.0)))
            if s1 < L - 1e-9:
                left.append(LeftOut(self._section(seg), seg.wall, seg.index,
                                    self._extent(seg, s1, L), self._why(seg, L)))
        rings = []
        view = (-seg.normal[0], -seg.normal[1])
        pitch = (s1 - s0) / len(layout[0])
        for c, aw, n, t in layout[0]:
            target, _ = self._ring_geometry(seg, c)
            gmax = max_deflection(float(target[0]),
                                  self.scanner if aw == self.scanner.standoff else
                                  _at(self.scanner, aw), seg.wall)
            rings.append(RingDesign(surface=seg.wall, segment=seg.index,
                                    section=self._section(seg),
                                    target=(float(target[0]), float(target[1])),
                                    normal=seg.normal, view=view, standoff=float(aw),
                                    beta=seg.beta, gamma_max=float(gmax), postures=int(n),
                                    pitch=pitch, time=float(t)))
        return rings, left

    def _extent(self, seg: ProfileSegment, s0: float, s1: float) -> str:
        """Text of a slant range of a segment as heights (walls) or radii."""
        z0 = seg.bottom[1] + s0 * math.cos(seg.beta)
        z1 = seg.bottom[1] + s1 * math.cos(seg.beta)
        return f'z {z0:.3f}-{z1:.3f} m'

    # ------------------------------------------------------------------ faces
    def face_rings(self, seg: ProfileSegment) -> Tuple[List[RingDesign], List[LeftOut]]:
        """Face rings of one radial face (concentric when it is wider than the footprint).

        :param seg: a face segment.
        :returns: ``(rings, left_out)``.
        """
        name = self._section(seg)
        r_in, r_out = seg.r_range
        z_f = seg.start[1]
        extent = f'z {z_f:.3f} m, r {r_in:.3f}-{r_out:.3f} m'
        if seg.face_normal < 0 and z_f <= self.profile.z_min + 1e-9:
            return [], [LeftOut(name, 'face', seg.index, extent, WHY['support'])]
        why = 'footprint'
        for count in range(1, MAX_FACE_RINGS + 1):
            edges = np.linspace(r_in, r_out, count + 1)
            rings = []
            for a, b in zip(edges[:-1], edges[1:]):
                pick, why = self._face_ring(seg, float(a), float(b), name)
                if pick is None:
                    break
                rings.append(pick)
            if len(rings) == count:
                return rings, []
            if why != 'footprint':
                break
        return [], [LeftOut(name, 'face', seg.index, extent, WHY[why])]

    def _face_ring(self, seg: ProfileSegment, a: float, b: float, name: str
                   ) -> Tuple[Optional[RingDesign], str]:
        """Best face ring over the annulus ``[a, b]`` of a face (module docstring).

        :returns: ``(design or None, the failing constraint's key)``.
        """
        st = self.settings
        sc = self.scanner
        z_f = seg.start[1]
        nf = float(seg.face_normal)
        cands = []
        for psi in FACE_TILTS:
            for aw in np.arange(self.aw_lo, self.aw_hi + 1e-9, FACE_AW_STEP):
                fp = face_footprint(sc, float(aw), float(psi), margin=0.5 * st.overlap)
                if fp is None:
                    continue
                f_lo, f_hi = b - fp.y_hi, a - fp.y_lo - 1e-4
                if f_lo > f_hi:
                    continue
                for foot in np.linspace(f_lo, f_hi, FACE_FOOT_POSITIONS):
                    rho = foot + fp.offset
                    if rho < st.min_inner_path_radius:
                        continue
                    g = face_deflection(a, b, float(foot), fp, float(rho), self._cap)
                    if not math.isfinite(g) or g - st.margin < MIN_GAMMA:
                        continue
                    n = max(3, ceil_count(2.0 * math.pi / (g - st.margin)))
                    t = float(_polygon_time(np.array([n]), np.array([rho]), st.speed,
                                            st.adjust_time)[0])
                    if st.min_density > 0:
                        u = st.speed * b / rho
                        if sc.point_rate / (u * (fp.y_hi - fp.y_lo)) < st.min_density:
                            continue
                    cands.append((t, float(psi), float(aw), float(foot), float(rho), n, g,
                                  fp))
        if not cands:
            return None, 'footprint'
        cands.sort(key=lambda c: c[0])
        fails = {'body': 0, 'sight': 0}
        pts = np.column_stack([np.linspace(a, b, 5), np.full(5, z_f)])
        for t, psi, aw, foot, rho, n, g, fp in cands:
            view = (math.sin(psi), -nf * math.cos(psi))
            zs = z_f + nf * fp.depth
            if not np.all(self.meridian.sees((rho, zs), pts, seg.index)):
                fails['sight'] += 1
                continue
            P, R = ring_test_poses((rho, zs), view, n)
            if not self.meridian.poses_clear(P, R).all():
                fails['body'] += 1
                continue
            return RingDesign(surface='face', segment=seg.index, section=name,
                              target=(foot, z_f), normal=seg.normal, view=view,
                              standoff=aw, beta=0.5 * math.pi, gamma_max=float(g),
                              postures=int(n), pitch=fp.y_hi - fp.y_lo, time=t), ''
        return None, max(fails, key=lambda k: fails[k])


def _at(scanner: ScannerModel, standoff: float) -> ScannerModel:
    """Return the scanner model viewing from ``standoff`` (for the band checks)."""
    from dataclasses import replace
    if scanner.standoff_min < standoff < scanner.standoff_max:
        return replace(scanner, standoff=float(standoff))
    return scanner


def design_rings(profile: WallProfile, scanner: ScannerModel, settings: DesignSettings,
                 meridian: Optional[Meridian] = None) -> RingSet:
    """Design the rings of a casing (see the module docstring).

    :param profile: the wall section.
    :param scanner: scanner model.
    :param settings: design settings.
    :param meridian: obstacles and scanner body (default from the profile).
    :returns: the rings and what was left out.
    :raises PlanningError: on a bad standoff range.
    """
    return RingDesigner(profile, scanner, settings, meridian).design()


def section_postures(rings: Sequence[RingDesign]) -> Dict[str, int]:
    """Postures per section name.

    :param rings: ring designs.
    :returns: ``{section: postures}``.
    """
    out: Dict[str, int] = {}
    for r in rings:
        out[r.section] = out.get(r.section, 0) + r.postures
    return out
