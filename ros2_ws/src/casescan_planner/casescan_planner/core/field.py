"""Laser field model of the paper (section 3.2, Eq. 5-10) and its general ray form.

All lengths in m, angles in rad. The model is planar: the horizontal section through a ring
(paper Fig. 7a). ``R`` is the wall radius of the ring, ``AW`` the standoff, ``alpha`` the
transverse fan angle, ``gamma`` the deflection angle: the scanner starts at the standard
position A (on the offset circle ``R + AW``, looking at the axis O) and translates along the
tangent with its orientation fixed until ``angle(OA, OA_1) = gamma``.

* ``A_1W_1 = (R + AW) / cos(gamma) - R`` (Eq. 10 note), ``OA_1 = (R + AW) / cos(gamma)``
  (Eq. 5), ``L = (R + AW) tan(gamma)`` (the move length of Eq. 2).
* ``A_1B_1`` / ``A_1C_1``: distances along the trailing / leading boundary rays of the fan
  to the wall (Eq. 9); ``gamma = 0`` gives the standard position of Eq. 7.

:func:`fan_distances` intersects the rays of the whole fan with the circle for the outer
(convex, scanner outside) and the inner (concave, scanner inside) wall; for the outer wall its
boundary rays equal Eq. 9 exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np

from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlanningError

#: Deflection angles are capped at half the fan angle: consecutive fans of a ring overlap by
#: at least half a fan at every posture adjustment (decisive only inside small bores).
GAMMA_CAP_FRACTION = 0.5


@dataclass(frozen=True)
class FieldGeometry:
    """Paper quantities of one deflection (Eq. 5-9), m; NaN where a ray misses the wall.

    :param gamma: deflection angle, rad.
    :param radius: wall radius R, m.
    :param oa: OA_1, distance from the scanner to the axis, m.
    :param aw: A_1W_1 = OA_1 - R, m.
    :param ab: A_1B_1, trailing boundary ray length, m.
    :param ac: A_1C_1, leading boundary ray length, m.
    :param move: L = (R + AW) tan(gamma), m.
    """

    gamma: np.ndarray
    radius: np.ndarray
    oa: np.ndarray
    aw: np.ndarray
    ab: np.ndarray
    ac: np.ndarray
    move: np.ndarray


def _near_root(oa: np.ndarray, cos_angle: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Nearer intersection distance of a ray from a point at ``oa`` from O with circle R.

    Law of cosines in triangle O A_1 B_1 (Eq. 5): ``R^2 = d^2 + OA^2 - 2 d OA cos(angle)``.

    :param oa: distances of the ray origin from O, m.
    :param cos_angle: cosine of the angle between the ray and the direction to O.
    :param radius: circle radius, m.
    :returns: distance, m; NaN where the ray misses the circle.
    """
    disc = oa * oa * cos_angle * cos_angle - oa * oa + radius * radius
    with np.errstate(invalid='ignore'):
        d = oa * cos_angle - np.sqrt(disc)
    return np.where((disc >= 0.0) & (cos_angle > 0.0), d, np.nan)


def paper_field(gamma: np.ndarray, radius: np.ndarray, standoff: float,
                fan_angle: float) -> FieldGeometry:
    """Evaluate the paper's Eq. 5-9 (outer wall) for deflection ``gamma`` at ring radius R.

    :param gamma: deflection angle(s), rad (broadcast with ``radius``).
    :param radius: wall radius R, m.
    :param standoff: AW, m.
    :param fan_angle: alpha, rad.
    :returns: :class:`FieldGeometry`.
    """
    g, r = np.broadcast_arrays(np.asarray(gamma, dtype=float), np.asarray(radius, dtype=float))
    oa = (r + standoff) / np.cos(g)
    half = 0.5 * fan_angle
    return FieldGeometry(gamma=g, radius=r, oa=oa, aw=oa - r,
                         ab=_near_root(oa, np.cos(half - g), r),
                         ac=_near_root(oa, np.cos(half + g), r),
                         move=(r + standoff) * np.tan(g))


def standard_distance(radius: float, standoff: float, fan_angle: float) -> float:
    """Eq. 7: boundary ray length AB = AC in the standard position (gamma = 0), m.

    :param radius: wall radius R, m.
    :param standoff: AW, m.
    :param fan_angle: alpha, rad.
    :returns: AB, m.
    :raises PlanningError: if the boundary ray misses the wall (fan wider than the part).
    """
    rho = radius + standoff
    c = math.cos(0.5 * fan_angle)
    disc = rho * rho * c * c - rho * rho + radius * radius
    if disc < 0.0:
        raise PlanningError(f'the fan boundary rays miss a wall of radius {radius} m at '
                            f'standoff {standoff} m')
    return rho * c - math.sqrt(disc)


def min_boundary_distance(standoff: float, field_width: float) -> float:
    """Eq. 8: the smallest boundary ray length of the paper, ``sqrt(AW^2 + (w/2)^2)``, m.

    :param standoff: AW, m.
    :param field_width: transverse field width at AW, m.
    :returns: A_1B_1min, m (0.325 m for the paper's scanner).
    """
    return math.hypot(standoff, 0.5 * field_width)


def fan_distances(gamma: float, radius: float, standoff: float, fan_angle: float,
                  surface: str = 'outer', rays: int = 33) -> np.ndarray:
    """Ray lengths from the scanner to the wall over the transverse fan after deflection.

    Planar model: the scanner starts on the offset circle (``R + AW`` outside the outer wall,
    ``R - AW`` inside the inner wall) looking along the wall normal, and translates along the
    tangent by ``(R +/- AW) tan(gamma)`` with fixed orientation.

    :param gamma: deflection angle(s), rad, scalar or ``(G,)``.
    :param radius: wall radius R, m.
    :param standoff: AW, m.
    :param fan_angle: alpha, rad.
    :param surface: ``'outer'`` or ``'inner'``.
    :param rays: number of rays across the fan, from the trailing to the leading edge.
    :returns: ``(rays,)`` (or ``(G, rays)``) distances, m; NaN where a ray misses the wall.
    :raises PlanningError: on an unknown surface or an inner offset circle of radius <= 0.
    """
    if surface == 'outer':
        rho = radius + standoff
        view = -1.0
    elif surface == 'inner':
        rho = radius - standoff
        view = 1.0
        if rho <= 0.0:
            raise PlanningError(f'inner wall radius {radius:.4f} m is not larger than the '
                                f'standoff {standoff} m: the scanner does not fit inside')
    else:
        raise PlanningError(f"surface must be 'outer' or 'inner', got {surface!r}")
    g = np.asarray(gamma, dtype=float)
    px = rho
    py = rho * np.tan(g)[..., None]
    # Ray angle phi > 0 turns toward +y (the direction of travel, the leading edge).
    phi = np.linspace(-0.5 * fan_angle, 0.5 * fan_angle, rays)
    dx = view * np.cos(phi)
    dy = np.sin(phi)
    b = px * dx + py * dy
    c = px * px + py * py - radius * radius
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    if surface == 'outer':
        s = -b - sq
        ok = (disc >= 0.0) & (s > 0.0)
    else:
        s = -b + sq
        ok = disc >= 0.0
    return np.where(ok, s, np.nan)


def band_ok(distances: np.ndarray, scanner: ScannerModel) -> bool:
    """Whether every ray hits the wall within ``[standoff_min, standoff_max]``.

    :param distances: ray lengths, m (NaN = miss).
    :param scanner: scanner model.
    :returns: True if all rays hit inside the band.
    """
    d = np.asarray(distances)
    return bool(np.all(np.isfinite(d)) and np.all(d >= scanner.standoff_min - 1e-12)
                and np.all(d <= scanner.standoff_max + 1e-12))


def gamma_eq10(radius: float, scanner: ScannerModel) -> float:
    """Eq. 10 solved numerically: the gamma at which A_1C_1 reaches ``standoff_max``.

    Eq. 10 reads ``gamma = arccos[((R + A_1W_1)^2 + AC^2 - R^2) / (2 (R + A_1W_1) AC)] -
    alpha/2`` with ``R + A_1W_1 = (R + AW) / cos(gamma)``: gamma appears on both sides, so it
    is solved as the root of ``A_1C_1(gamma) - AC_max`` (bracketed, Brent).

    :param radius: wall radius R, m.
    :param scanner: scanner model (AW, alpha, AC_max = standoff_max).
    :returns: gamma, rad.
    :raises PlanningError: if A_1C_1 exceeds the bound already at gamma = 0.
    """
    from scipy.optimize import brentq

    aw, alpha, ac_max = scanner.standoff, scanner.fan_angle, scanner.standoff_max

    def f(g: float) -> float:
        # Scalar form of Eq. 9 (A_1C_1) for speed; equals paper_field(g, ...).ac.
        oa = (radius + aw) / math.cos(g)
        cos_a = math.cos(0.5 * alpha + g)
        disc = oa * oa * cos_a * cos_a - oa * oa + radius * radius
        if disc < 0.0 or cos_a <= 0.0:
            return 9.0 * ac_max
        return oa * cos_a - math.sqrt(disc) - ac_max

    if f(0.0) >= 0.0:
        raise PlanningError(f'at ring radius {radius:.4f} m the fan boundary ray is already '
                            f'{float(paper_field(0.0, radius, aw, alpha).ac):.4f} m long at '
                            f'gamma = 0 (> standoff_max {ac_max} m): no deflection possible')
    hi = math.radians(1.0)
    while f(hi) < 0.0:
        hi += math.radians(1.0)
        if hi > 0.5 * math.pi - 0.5 * alpha:
            return hi
    return float(brentq(f, hi - math.radians(1.0), hi, xtol=1e-12))


def max_deflection(radius: float, scanner: ScannerModel, surface: str = 'outer') -> float:
    """Largest deflection angle gamma keeping every fan ray in the standoff band.

    Outer wall: the paper's Eq. 10 bound (A_1C_1 <= standoff_max), further limited by the
    whole-fan check of :func:`fan_distances` (all rays in ``[standoff_min, standoff_max]``,
    which also covers A_1B_1 >= standoff_min). Inner wall: the same whole-fan check for the
    concave wall. Both are capped at ``GAMMA_CAP_FRACTION * fan_angle``. Solved by a 0.05 deg
    scan for the first infeasible angle and bisection to 1e-10 rad.

    :param radius: wall radius R of the ring, m.
    :param scanner: scanner model.
    :param surface: ``'outer'`` or ``'inner'``.
    :returns: gamma_max, rad.
    :raises PlanningError: if even gamma = 0 violates the band.
    """
    cap = GAMMA_CAP_FRACTION * scanner.fan_angle

    def feasible(g: float) -> bool:
        d = fan_distances(g, radius, scanner.standoff, scanner.fan_angle, surface)
        return band_ok(d, scanner)

    if not feasible(0.0):
        d = fan_distances(0.0, radius, scanner.standoff, scanner.fan_angle, surface)
        raise PlanningError(
            f'{surface} wall radius {radius:.4f} m: the laser fan leaves the '
            f'{scanner.standoff_min}-{scanner.standoff_max} m band already in the standard '
            f'position (ray lengths {np.nanmin(d):.4f}-{np.nanmax(d):.4f} m, misses: '
            f'{int(np.sum(~np.isfinite(d)))})')
    upper = cap
    if surface == 'outer':
        upper = min(cap, gamma_eq10(radius, scanner))
    step = math.radians(0.05)
    grid = np.append(np.arange(step, upper, step), upper)
    d = fan_distances(grid, radius, scanner.standoff, scanner.fan_angle, surface)
    good = (np.all(np.isfinite(d), axis=1) & np.all(d >= scanner.standoff_min - 1e-12, axis=1)
            & np.all(d <= scanner.standoff_max + 1e-12, axis=1))
    if bool(np.all(good)):
        return float(upper)
    k = int(np.argmin(good))
    lo = float(grid[k - 1]) if k > 0 else 0.0
    hi = float(grid[k])
    while hi - lo > 1e-10:
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            lo = mid
        else:
            hi = mid
    return lo


# ---------------------------------------------------------------- standoff and faces
def field_size(scanner: ScannerModel, standoff: float) -> Tuple[float, float]:
    """Transverse width and vertical height of the field at viewing distance ``standoff``.

    The field is a pyramid with its apex at the scanner TCP, so both sizes scale linearly
    with the viewing distance from the scanner's values at its own standoff (0.25 m x
    0.275 m at 0.30 m): ``w(AW) = field_width AW / standoff``, same for the height. The
    height is the ring pitch of a wall viewed from ``AW`` (paper Eq. 3, 11 at 0.30 m).

    :param scanner: scanner model.
    :param standoff: viewing distance AW, m, > 0.
    :returns: ``(width, height)``, m.
    """
    k = float(standoff) / scanner.standoff
    return scanner.field_width * k, scanner.field_height * k


def _fan_many(gamma: np.ndarray, radius: float, standoffs: np.ndarray, fan_angle: float,
              surface: str, rays: int = 33) -> np.ndarray:
    """:func:`fan_distances` for several standoffs at once.

    :param gamma: ``(G,)`` deflection angles shared by every standoff, or ``(A, G)`` angles
        per standoff, rad.
    :param radius: wall radius R, m.
    :param standoffs: ``(A,)`` viewing distances, m (inner: each below ``radius``).
    :param fan_angle: alpha, rad.
    :param surface: ``'outer'`` or ``'inner'``.
    :param rays: rays across the fan.
    :returns: ``(A, G, rays)`` distances, m; NaN where a ray misses.
    """
    aw = np.asarray(standoffs, dtype=float)[:, None, None]
    rho = radius + aw if surface == 'outer' else radius - aw
    view = -1.0 if surface == 'outer' else 1.0
    g = np.asarray(gamma, dtype=float)
    g = g[None, :, None] if g.ndim == 1 else g[:, :, None]
    py = rho * np.tan(g)
    phi = np.linspace(-0.5 * fan_angle, 0.5 * fan_angle, rays)
    dx, dy = view * np.cos(phi), np.sin(phi)
    b = rho * dx + py * dy
    c = rho * rho + py * py - radius * radius
    disc = b * b - c
    sq = np.sqrt(np.maximum(disc, 0.0))
    if surface == 'outer':
        s = -b - sq
        ok = (disc >= 0.0) & (s > 0.0)
    else:
        s = -b + sq
        ok = disc >= 0.0
    return np.where(ok, s, np.nan)


def _band_rows(d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Whether every ray of the last axis hits inside ``[lo, hi]`` (with 1e-12 slack)."""
    return (np.all(np.isfinite(d), axis=-1) & np.all(d >= lo - 1e-12, axis=-1)
            & np.all(d <= hi + 1e-12, axis=-1))


def max_deflection_many(radius: float, scanner: ScannerModel, surface: str,
                        standoffs: np.ndarray, chunk: int = 64,
                        grid_step: float = 0.25) -> np.ndarray:
    """:func:`max_deflection` of one wall radius for many viewing distances (vectorised).

    The same rule, step by step: NaN where even gamma = 0 leaves the band; the upper end is
    the cap (``GAMMA_CAP_FRACTION * fan_angle``), for the outer wall lowered to the root of
    Eq. 10 (the leading boundary ray, A_1C_1 = ``standoff_max``, by bisection); the first
    infeasible angle of a ``grid_step`` grid is refined by bisection to 1e-10 rad. With the
    default 0.25 deg (five times the scalar function's 0.05 deg: the band test is monotone
    in gamma over such steps) it agrees with :func:`max_deflection` to 1e-9 rad
    (``test_core_ring_design``).

    :param radius: wall radius R of the ring, m.
    :param scanner: scanner model (its band and fan angle; its standoff is ignored).
    :param surface: ``'outer'`` or ``'inner'``.
    :param standoffs: ``(A,)`` viewing distances, m.
    :param chunk: standoffs per vectorised block (memory).
    :param grid_step: step of the first scan over gamma, deg.
    :returns: ``(A,)`` gamma_max, rad; NaN where no deflection is feasible (inner: also where
        the standoff is not below the wall radius).
    :raises PlanningError: on an unknown surface.
    """
    if surface not in ('outer', 'inner'):
        raise PlanningError(f"surface must be 'outer' or 'inner', got {surface!r}")
    aw_all = np.atleast_1d(np.asarray(standoffs, dtype=float))
    out = np.full(aw_all.shape, np.nan)
    lo_b, hi_b = scanner.standoff_min, scanner.standoff_max
    alpha = scanner.fan_angle
    cap = GAMMA_CAP_FRACTION * alpha
    step = math.radians(grid_step)
    base = np.arange(step, cap, step)
    for start in range(0, aw_all.size, chunk):
        aw = aw_all[start:start + chunk]
        valid = np.isfinite(aw) & (aw > 0.0)
        if surface == 'inner':
            valid &= aw < radius
        res = np.full(aw.shape, np.nan)
        if not valid.any():
            out[start:start + chunk] = res
            continue
        idx = np.flatnonzero(valid)
        a = aw[idx]
        ok0 = _band_rows(_fan_many(np.zeros(1), radius, a, alpha, surface)[:, 0], lo_b, hi_b)
        idx, a = idx[ok0], a[ok0]
        if idx.size == 0:
            out[start:start + chunk] = res
            continue
        upper = np.full(a.shape, cap)
        if surface == 'outer':
            # Eq. 10: the leading boundary ray A_1C_1 reaches standoff_max (A_1C_1 grows
            # with gamma); NaN (a miss) counts as beyond the band.
            def lead(g: np.ndarray, aa: np.ndarray) -> np.ndarray:
                oa = (radius + aa) / np.cos(g)
                cos_a = np.cos(0.5 * alpha + g)
                disc = oa * oa * cos_a * cos_a - oa * oa + radius * radius
                with np.errstate(invalid='ignore'):
                    d = oa * cos_a - np.sqrt(disc)
                return np.where((disc >= 0.0) & (cos_a > 0.0), d, 9.0 * hi_b) - hi_b

            over = lead(np.full(a.shape, cap), a) >= 0.0
            glo, ghi = np.zeros(a.shape), np.full(a.shape, cap)
            for _ in range(48):
                mid = 0.5 * (glo + ghi)
                bad = lead(mid, a) >= 0.0
                ghi = np.where(bad, mid, ghi)
                glo = np.where(bad, glo, mid)
            upper = np.where(over, 0.5 * (glo + ghi), cap)
        grid = base
        d = _fan_many(grid, radius, a, alpha, surface)                 # (A, G, rays)
        good = _band_rows(d, lo_b, hi_b)                              # (A, G)
        inside = grid[None, :] < upper[:, None]
        bad = ~good & inside
        first = np.where(bad.any(axis=1), np.argmax(bad, axis=1), -1)
        # the upper end itself is the last point of the scan
        at_upper = _band_rows(_fan_many(upper[:, None], radius, a, alpha, surface)[:, 0],
                              lo_b, hi_b)
        g_res = upper.copy()
        need = (first >= 0) | ~at_upper
        if need.any():
            k = first[need]
            below = np.where(inside[need], grid[None, :], -np.inf).max(axis=1)
            lo = np.where(k > 0, grid[np.maximum(k - 1, 0)],
                          np.where(k == 0, 0.0, np.maximum(below, 0.0)))
            hi = np.where(k >= 0, grid[np.maximum(k, 0)], upper[need])
            an = a[need]
            while np.any(hi - lo > 1e-10):
                mid = 0.5 * (lo + hi)
                feas = _band_rows(_fan_many(mid[:, None], radius, an, alpha, surface)[:, 0],
                                  lo_b, hi_b)
                lo = np.where(feas, mid, lo)
                hi = np.where(feas, hi, mid)
            g_res[need] = lo
        res[idx] = g_res
        out[start:start + chunk] = res
    return out


@dataclass(frozen=True)
class FaceFootprint:
    """Where the field of a face ring lies on the face plane (meridian section).

    Offsets are radial, on the face, from the foot point of the central ray; positive
    away from the axis. Every ray of the vertical sector hits the plane inside the band.

    :param y_lo: inner end of the footprint used for coverage, m.
    :param y_hi: outer end, m.
    :param half_width: smallest transverse half width of the footprint, m (the transverse
        field at the shortest ray of the sector).
    :param depth: perpendicular distance from the scanner to the face plane, m.
    :param offset: radial offset of the scanner from the foot point, m (``-AW sin(tilt)``).
    """

    y_lo: float
    y_hi: float
    half_width: float
    depth: float
    offset: float


def face_footprint(scanner: ScannerModel, standoff: float, tilt: float,
                   margin: float = 0.0, rays: int = 41) -> 'FaceFootprint | None':
    """Footprint of the field on a radial face viewed from ``standoff`` with a tilt.

    Meridian plane, face on the line ``z = 0`` with the scanner on its open side; the view
    direction leans by ``tilt`` from the face normal (``tilt > 0``: the view points away
    from the axis, the scanner sits nearer the axis than the foot point). A ray of the
    vertical sector at angle ``a`` from the view hits the face at the radial offset
    ``AW (cos(tilt) tan(tilt + a) - sin(tilt))`` after ``AW cos(tilt) / cos(tilt + a)``.
    The coverage footprint is the span of the rays within the field height of the ring
    pitch (``field_size``: half angle ``atan(h / (2 AW))``), shrunk by ``margin`` of its
    length at both ends; the pose is usable only when every ray of the whole sector
    (``sector_angle``) is inside the band (length in ``[standoff_min, standoff_max]``,
    depth along the view at least ``standoff_min``).

    :param scanner: scanner model.
    :param standoff: viewing distance AW along the view to the foot point, m.
    :param tilt: view tilt from the face normal, rad, ``|tilt| < 80 deg``.
    :param margin: fraction of the footprint length given up at each end, in [0, 0.45].
    :param rays: rays across the sector.
    :returns: the footprint, or None when a ray leaves the band or grazes the face.
    """
    aw, psi = float(standoff), float(tilt)
    half_h = math.atan(0.5 * field_size(scanner, aw)[1] / aw)
    a = np.linspace(-0.5 * scanner.sector_angle, 0.5 * scanner.sector_angle, rays)
    c = np.cos(psi + a)
    if np.any(c <= 1e-6):
        return None
    t = aw * math.cos(psi) / c
    depth_along = t * np.cos(a)
    if np.any(t < scanner.standoff_min - 1e-12) or np.any(t > scanner.standoff_max + 1e-12) \
            or np.any(depth_along < scanner.standoff_min - 1e-12):
        return None

    def y(angle: float) -> float:
        return aw * (math.cos(psi) * math.tan(psi + angle) - math.sin(psi))

    y0, y1 = y(-half_h), y(half_h)
    span = y1 - y0
    y0, y1 = y0 + margin * span, y1 - margin * span
    # the transverse fan at the shortest ray of the used part of the sector
    t_used = aw * math.cos(psi) / np.cos(psi + np.linspace(-half_h, half_h, rays))
    half_w = float(t_used.min()) * 0.5 * scanner.field_width / scanner.standoff
    return FaceFootprint(y_lo=float(y0), y_hi=float(y1), half_width=half_w,
                         depth=aw * math.cos(psi), offset=-aw * math.sin(psi))


def face_deflection(r_in: float, r_out: float, foot_radius: float, footprint: FaceFootprint,
                    path_radius: float, cap: float) -> float:
    """Largest deflection angle of a face ring that keeps the annulus covered.

    On a flat face every ray of the field keeps its length along a side, so the band does
    not limit the deflection; the field's coverage of the annulus does. Along a side of the
    ring's polygon (tangent at the side's middle, azimuth 0) the footprint moves rigidly
    along the tangent and covers, in the side's frame, the radial strip ``[foot + y_lo,
    foot + y_hi]`` (``foot`` = foot radius of the central ray) over the side's length plus
    the footprint's half width at each end. The side serves the annulus wedge
    ``|phi| <= pi / n``; a point at radius ``r`` and azimuth ``phi`` lies at ``r cos(phi)``
    across and ``r sin(phi)`` along the side. So the wedge is covered when

    * ``r_out <= foot + y_hi`` (the outer edge at the side's middle),
    * ``r_in cos(pi / n) >= foot + y_lo`` (the inner edge at the side's ends, the wedge
      boundary: the binding condition),
    * ``r_out sin(pi / n) <= path_radius tan(pi / n) + half_width`` (the outer edge at the
      wedge boundary still within the swept length).

    The bound is ``2 x`` for the largest ``x = pi / n`` meeting all three, capped at
    ``cap``; ``test_core_ring_design`` checks it against a ray cast of the ring's poses.

    :param r_in: inner radius of the annulus, m.
    :param r_out: outer radius, m.
    :param foot_radius: radius of the central ray's foot point on the face, m.
    :param footprint: the footprint (:func:`face_footprint`).
    :param path_radius: radius of the scanner's offset circle (the polygon's inscribed
        circle), m.
    :param cap: largest deflection allowed, rad.
    :returns: gamma_max, rad; NaN when the footprint cannot cover the annulus.
    """
    lo, hi = foot_radius + footprint.y_lo, foot_radius + footprint.y_hi
    if r_out > hi + 1e-12 or r_in <= 0.0 or lo >= r_in:
        return math.nan
    x1 = math.acos(max(-1.0, lo / r_in)) if lo > 0.0 else 0.5 * math.pi
    x_max = min(x1, 0.5 * cap, math.pi / 3.0)

    def ok(x: float) -> bool:
        return r_out * math.sin(x) <= path_radius * math.tan(x) + footprint.half_width + 1e-12

    if not ok(x_max):
        lo_x, hi_x = 0.0, x_max
        while hi_x - lo_x > 1e-12:
            mid = 0.5 * (lo_x + hi_x)
            if ok(mid):
                lo_x = mid
            else:
                hi_x = mid
        x_max = lo_x
    return 2.0 * x_max if x_max > 0.0 else math.nan
