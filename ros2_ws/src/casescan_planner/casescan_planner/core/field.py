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
