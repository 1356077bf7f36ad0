"""Ring layout of the annular scan path: paper Eq. 3, 11-13 and the compensation Eq. 16-17.

Lengths in m, angles in rad, workpiece frame (z up the axis from the bottom rim).

* Eq. 11: ``m = H / (cos(beta) h)`` rings of field height ``h`` (0.275 m) cover the
  generatrix ``H / cos(beta)``; ``ceil(m)`` rings are scanned.
* Eq. 3: ring ``i`` (1-based) scans the wall line at ``H_i = (2i - 1) (h / 2) cos(beta)``
  whose radius is ``R_i = (2i - 1) (h / 2) sin(beta) + R0`` (= ``R0 + H_i tan(beta)``).
* Eq. 16-17 (overlap compensation): ``v = (ceil(m) - m) / ceil(m)``,
  ``H_iv = H_i - H_i v``, ``R_iv = R0 + H_iv tan(beta)``: the repeated area of the rounded-up
  ring count is spread over all rings, so the rings sit at ``(2i - 1) H / (2 ceil(m))``.
* Eq. 12: the rise between rings along the generatrix, ``K_i = (H_i - H_{i-1}) / cos(beta)``;
  Eq. 13 is the paper's closed form ``K = m k_1`` of their sum.

Inner rings use the same heights on the inner wall (radius ``inner_radius(H_i)``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from casescan_planner.core.scanner import ScannerModel
from casescan_planner.errors import PlanningError

#: Tolerance when rounding a ring count up (m = 3.0000000001 is 3 rings).
COUNT_TOL = 1e-9


def ceil_count(x: float) -> int:
    """``ceil(x)`` that ignores floating point noise (``ceil(60.0000000001) == 60``).

    :param x: a positive count.
    :returns: the integer count, at least 1.
    """
    return max(1, int(math.ceil(x - COUNT_TOL)))


def ring_count(height: float, cone_angle: float, field_height: float) -> float:
    """Eq. 11: the (fractional) number of rings ``m = H / (cos(beta) h)``.

    :param height: casing height H, m.
    :param cone_angle: beta, rad.
    :param field_height: vertical field height h, m.
    :returns: m (2.1988 for the paper's casing).
    """
    return height / (math.cos(cone_angle) * field_height)


def overlap_coefficient(m: float) -> float:
    """Eq. 16: the average compensation coefficient ``v = (ceil(m) - m) / ceil(m)``.

    :param m: fractional ring count of Eq. 11.
    :returns: v in [0, 1) (0.2671 for the paper's casing).
    """
    n = ceil_count(m)
    return (n - m) / n


@dataclass(frozen=True)
class RingLayout:
    """Heights and radii of the rings of one wall.

    :param m: Eq. 11 ring count (fractional).
    :param count: rings scanned, ``ceil(m)``.
    :param v: Eq. 16 coefficient (0 without compensation).
    :param compensated: whether Eq. 16-17 were applied.
    :param heights: ``(count,)`` wall line heights H_i (or H_iv), m.
    :param radii: ``(count,)`` wall radii at those heights (outer: R_i / R_iv), m.
    :param heights_uncompensated: ``(count,)`` Eq. 3 heights H_i, m.
    :param radii_uncompensated: ``(count,)`` Eq. 3 radii R_i, m (outer wall).
    :param rises: ``(count,)`` Eq. 12 rise into each ring along the generatrix, m (0 first).
    """

    m: float
    count: int
    v: float
    compensated: bool
    heights: np.ndarray
    radii: np.ndarray
    heights_uncompensated: np.ndarray
    radii_uncompensated: np.ndarray
    rises: np.ndarray

    @property
    def rise_eq13(self) -> float:
        """The paper's Eq. 13 total rise ``K = m k_1`` with ``k_1`` the first rise, m."""
        return self.m * float(self.rises[1]) if self.count > 1 else 0.0


def ring_layout(bottom_radius: float, height: float, cone_angle: float,
                scanner: ScannerModel, compensate: bool = True) -> RingLayout:
    """Ring heights and outer radii of a cone (Eq. 3, 11, 12, 16, 17).

    :param bottom_radius: R0, m.
    :param height: H, m.
    :param cone_angle: beta, rad.
    :param scanner: scanner (its ``field_height`` is the ring pitch at the standoff).
    :param compensate: apply the repeated-area compensation.
    :returns: :class:`RingLayout` of the outer wall.
    :raises PlanningError: if the ring count is absurd (> 1000).
    """
    h = scanner.field_height
    m = ring_count(height, cone_angle, h)
    count = ceil_count(m)
    if count > 1000:
        raise PlanningError(f'{count} rings needed (height {height} m, field height {h} m); '
                            'at most 1000 are supported')
    i = np.arange(1, count + 1, dtype=float)
    h_i = (2.0 * i - 1.0) * (0.5 * h) * math.cos(cone_angle)
    r_i = (2.0 * i - 1.0) * (0.5 * h) * math.sin(cone_angle) + bottom_radius
    v = overlap_coefficient(m) if compensate else 0.0
    h_c = h_i - h_i * v
    r_c = bottom_radius + h_c * math.tan(cone_angle)
    rises = np.concatenate([[0.0], np.diff(h_c) / math.cos(cone_angle)])
    return RingLayout(m=m, count=count, v=v, compensated=compensate, heights=h_c, radii=r_c,
                      heights_uncompensated=h_i, radii_uncompensated=r_i, rises=rises)
