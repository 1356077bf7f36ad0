"""Wall thickness measured from the outer and inner points, compared with the design.

Per cell of the unrolled (theta, z) map: the median radius of the outer points minus the
median radius of the inner points, times cos(beta), is the wall thickness along the wall
normal (the two walls are parallel generatrices of the cone). The design value of the cell is
the median of ``design_thickness`` at its measured points, so chemical-milling pockets and
ribs are part of the comparison. Cells whose points see different design thicknesses straddle
a feature edge; they are reported but left out of the edge-free statistics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .coverage import cell_index, map_edges
from .design import DesignCasing, thickness_at


def group_median(keys: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """Median of ``values`` per integer key in [0, size); NaN for absent keys (vectorised)."""
    out = np.full(size, np.nan)
    if len(keys) == 0:
        return out
    order = np.lexsort((values, keys))
    k, v = keys[order], values[order]
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    counts = np.diff(np.r_[starts, len(k)])
    lo = starts + (counts - 1) // 2
    hi = starts + counts // 2
    out[k[starts]] = 0.5 * (v[lo] + v[hi])
    return out


def _group_range(keys: np.ndarray, values: np.ndarray, size: int) -> np.ndarray:
    """Return max - min of ``values`` per key; 0 for absent keys."""
    hi = np.full(size, -np.inf)
    lo = np.full(size, np.inf)
    np.maximum.at(hi, keys, values)
    np.minimum.at(lo, keys, values)
    out = hi - lo
    out[~np.isfinite(out)] = 0.0
    return out


def deviation_stats(values: np.ndarray) -> dict[str, Any]:
    """Summarise thickness deviations of map cells (NaN cells left out).

    :param values: deviations, m, any shape.
    :returns: ``cells``, ``mean_m``, ``std_m``, ``p95_abs_m`` and ``max_abs_m`` (None when no
        cell has a value).
    """
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return {'cells': 0, 'mean_m': None, 'std_m': None, 'p95_abs_m': None,
                'max_abs_m': None}
    a = np.abs(values)
    return {'cells': int(len(values)), 'mean_m': float(values.mean()),
            'std_m': float(values.std()), 'p95_abs_m': float(np.percentile(a, 95)),
            'max_abs_m': float(a.max())}


@dataclass
class ThicknessMap:
    """Measured and design wall thickness per map cell, m (NaN where a wall is missing).

    :ivar measured: (n_z, n_theta) measured thickness.
    :ivar design: (n_z, n_theta) design thickness.
    :ivar deviation: measured - design.
    :ivar edge: (n_z, n_theta) bool, cell straddles a feature edge.
    :ivar theta_edges: rad.
    :ivar z_edges: m.
    """

    measured: np.ndarray
    design: np.ndarray
    deviation: np.ndarray
    edge: np.ndarray
    theta_edges: np.ndarray
    z_edges: np.ndarray

    def summary(self) -> dict[str, Any]:
        """Error statistics over all measured cells and over the cells off feature edges."""
        valid = np.isfinite(self.deviation)
        total = int(np.isfinite(self.design).sum())
        return {
            'cell_size_deg': float(np.degrees(self.theta_edges[1] - self.theta_edges[0])),
            'cell_size_z_m': float(self.z_edges[1] - self.z_edges[0]),
            'cells_with_both_walls': int(valid.sum()),
            'cells_with_a_wall': total,
            'all_cells': deviation_stats(self.deviation[valid]),
            'off_feature_edges': deviation_stats(self.deviation[valid & ~self.edge]),
            'measured_min_m': float(np.nanmin(self.measured)) if valid.any() else None,
            'measured_max_m': float(np.nanmax(self.measured)) if valid.any() else None,
        }


def wall_thickness(outer: np.ndarray, inner: np.ndarray, casing: DesignCasing,
                   cell: float = 0.005, edge_tolerance: float = 1e-6) -> ThicknessMap:
    """Thickness map from the points of the two walls.

    :param outer: (N, 3) points on the outer wall, workpiece frame, m.
    :param inner: (M, 3) points on the inner wall, m.
    :param casing: design casing.
    :param cell: map cell size, m (about, along the arc at mid-height and along z).
    :param edge_tolerance: a cell whose points' design thickness spans more than this is a
        feature-edge cell, m.
    :returns: the map.
    """
    theta_edges, z_edges = map_edges(casing, cell)
    n_theta, n_z = len(theta_edges) - 1, len(z_edges) - 1
    size = n_theta * n_z
    cos_b = math.cos(casing.cone_angle)
    medians = []
    designs = []
    ranges = np.zeros(size)
    for pts in (np.asarray(outer, float).reshape(-1, 3), np.asarray(inner, float).reshape(-1, 3)):
        theta = np.mod(np.arctan2(pts[:, 1], pts[:, 0]), 2 * math.pi)
        row, col = cell_index(theta, pts[:, 2], theta_edges, z_edges)
        key = row * n_theta + col
        r = np.hypot(pts[:, 0], pts[:, 1])
        # Radii referred to z at the cell's centre row would mix the slope in: remove it.
        z_centre = 0.5 * (z_edges[row] + z_edges[row + 1])
        r_ref = r - (pts[:, 2] - z_centre) * math.tan(casing.cone_angle)
        medians.append(group_median(key, r_ref, size))
        t = thickness_at(casing, theta, pts[:, 2]) if len(pts) else np.zeros(0)
        designs.append(group_median(key, t, size))
        if len(pts):
            ranges = np.maximum(ranges, _group_range(key, t, size))
    measured = (medians[0] - medians[1]) * cos_b
    design = np.where(np.isfinite(designs[0]), designs[0], designs[1])
    both = np.isfinite(designs[0]) & np.isfinite(designs[1])
    edge = (ranges > edge_tolerance) | (both & (np.abs(designs[0] - designs[1]) > edge_tolerance))
    shape = (n_z, n_theta)
    return ThicknessMap(measured=measured.reshape(shape), design=design.reshape(shape),
                        deviation=(measured - design).reshape(shape), edge=edge.reshape(shape),
                        theta_edges=theta_edges, z_edges=z_edges)
