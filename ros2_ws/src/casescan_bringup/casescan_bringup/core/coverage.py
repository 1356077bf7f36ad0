"""Reconstruction rate of the casing walls and the regions left uncovered.

The reconstruction rate of a wall is the fraction of its design surface, sampled about
``spacing`` apart, that has a measured point within ``tolerance`` (3D distance, cKDTree).
Measured points are assigned to the outer or the inner wall by their radius relative to the
design mid-wall radius at their height; points far from the wall are counted as stray.
All in the workpiece frame (z up the casing axis), m and rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from casescan_planner.core.kinds import SURFACES

from ..errors import ReportError
from .design import DesignCasing

OUTER, INNER, STRAY = 0, 1, -1


def classify_points(points: np.ndarray, casing: DesignCasing,
                    margin: float = 0.01) -> np.ndarray:
    """Assign each measured point to the outer wall, the inner wall or neither.

    :param points: (N, 3) measured points, workpiece frame, m.
    :param casing: design casing.
    :param margin: points farther than this from the wall band (radially) or beyond the casing
        ends (axially) are stray, m.
    :returns: (N,) int8 labels: :data:`OUTER`, :data:`INNER` or :data:`STRAY`.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    z = points[:, 2]
    zc = np.clip(z, 0.0, casing.height)
    r = np.hypot(points[:, 0], points[:, 1])
    r_out = np.asarray(casing.outer_radius(zc), dtype=float)
    r_in = np.asarray(casing.inner_radius(zc), dtype=float)
    # The outer wall is where the design puts it at this (theta, z): milled pockets sit below
    # the nominal outer radius (a pocket floor of a 4 mm wall milled to 2 mm lies exactly at
    # mid-wall), bosses above it. Split halfway between the inner wall and that surface.
    theta = np.mod(np.arctan2(points[:, 1], points[:, 0]), 2.0 * np.pi)
    nominal = np.asarray(casing.design_thickness(np.zeros(1), np.zeros(1)), dtype=float)
    nominal_t = float(getattr(casing, 'wall_thickness', nominal.reshape(-1)[0]))
    radial_per_normal = (r_out - r_in) / nominal_t
    r_out_design = r_in + radial_per_normal * np.asarray(
        casing.design_thickness(theta, zc), dtype=float)
    r_split = 0.5 * (r_out_design + r_in)
    labels = np.where(r >= r_split, OUTER, INNER).astype(np.int8)
    stray = (r > np.maximum(r_out, r_out_design) + margin) | (r < r_in - margin) \
        | (z < -margin) | (z > casing.height + margin)
    labels[stray] = STRAY
    return labels


def covered_samples(samples: np.ndarray, points: np.ndarray, tolerance: float) -> np.ndarray:
    """Which design samples have a measured point within ``tolerance``.

    :param samples: (S, 3) design surface samples, m.
    :param points: (N, 3) measured points of that wall, m.
    :param tolerance: distance bound, m, > 0.
    :returns: (S,) bool.
    """
    if not (math.isfinite(tolerance) and tolerance > 0):
        raise ReportError(f'tolerance must be > 0 m, got {tolerance}')
    samples = np.asarray(samples, dtype=float).reshape(-1, 3)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or len(samples) == 0:
        return np.zeros(len(samples), dtype=bool)
    tree = cKDTree(points)
    dist, _ = tree.query(samples, k=1, distance_upper_bound=tolerance, workers=-1)
    return np.isfinite(dist)


@dataclass
class Region:
    """A connected uncovered region of a wall in the unrolled (theta, z) map.

    :ivar area: uncovered area, m^2.
    :ivar fraction: area over the wall's design area.
    :ivar theta_start: start azimuth, deg in [0, 360) (the region runs counter-clockwise).
    :ivar theta_end: end azimuth, deg in [0, 360); smaller than the start when it wraps.
    :ivar z_min: lowest height, m.
    :ivar z_max: highest height, m.
    :ivar cells: map cells in the region.
    """

    area: float
    fraction: float
    theta_start: float
    theta_end: float
    z_min: float
    z_max: float
    cells: int

    def as_dict(self) -> dict[str, float]:
        """Plain dictionary (for JSON)."""
        return {'area_m2': self.area, 'fraction': self.fraction,
                'theta_start_deg': self.theta_start, 'theta_end_deg': self.theta_end,
                'z_min_m': self.z_min, 'z_max_m': self.z_max, 'cells': self.cells}


@dataclass
class WallCoverage:
    """Coverage of one wall.

    :ivar surface: ``'outer'`` or ``'inner'``.
    :ivar rate: reconstruction rate, 0..1.
    :ivar samples: number of design samples.
    :ivar covered: (S,) bool per sample.
    :ivar sample_theta: (S,) azimuth of each sample, rad.
    :ivar sample_z: (S,) height of each sample, m.
    :ivar area: design area of the wall, m^2.
    :ivar points: measured points assigned to this wall.
    :ivar density: points per cm^2 of covered area.
    :ivar grid: (n_z, n_theta) covered fraction per map cell (NaN: no sample in the cell).
    :ivar theta_edges: (n_theta + 1,) rad.
    :ivar z_edges: (n_z + 1,) m.
    :ivar regions: uncovered regions, largest first.
    """

    surface: str
    rate: float
    samples: int
    covered: np.ndarray
    sample_theta: np.ndarray
    sample_z: np.ndarray
    area: float
    points: int
    density: float
    grid: np.ndarray
    theta_edges: np.ndarray
    z_edges: np.ndarray
    regions: list[Region] = field(default_factory=list)

    def summary(self, max_regions: int = 10) -> dict[str, Any]:
        """JSON-ready summary."""
        return {'surface': self.surface, 'reconstruction_rate': self.rate,
                'samples': self.samples, 'covered_samples': int(self.covered.sum()),
                'design_area_m2': self.area, 'points': self.points,
                'density_points_per_cm2': self.density,
                'uncovered_regions': len(self.regions),
                'largest_uncovered_regions': [r.as_dict() for r in self.regions[:max_regions]]}


def map_edges(casing: DesignCasing, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Edges of the unrolled (theta, z) map with cells about ``cell`` wide at mid-height.

    :returns: theta edges (rad, 0..2 pi) and z edges (m, 0..H).
    """
    if not (math.isfinite(cell) and cell > 0):
        raise ReportError(f'map cell size must be > 0 m, got {cell}')
    r_mid = float(np.mean([casing.outer_radius(casing.height / 2),
                           casing.inner_radius(casing.height / 2)]))
    n_theta = max(8, int(round(2 * math.pi * r_mid / cell)))
    n_z = max(2, int(round(casing.height / cell)))
    return np.linspace(0, 2 * math.pi, n_theta + 1), np.linspace(0, casing.height, n_z + 1)


def cell_index(theta: np.ndarray, z: np.ndarray, theta_edges: np.ndarray,
               z_edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map cell (row, column) of points at (theta, z); theta wrapped to [0, 2 pi)."""
    n_theta, n_z = len(theta_edges) - 1, len(z_edges) - 1
    col = np.floor(np.mod(theta, 2 * math.pi) / (2 * math.pi) * n_theta).astype(np.int64)
    row = np.floor((np.asarray(z) - z_edges[0]) / (z_edges[-1] - z_edges[0]) * n_z)
    return np.clip(row.astype(np.int64), 0, n_z - 1), np.clip(col, 0, n_theta - 1)


def _wrap_labels(labels: np.ndarray) -> np.ndarray:
    """Merge labels that touch across the theta = 0 / 2 pi seam (8-connectivity)."""
    parent = list(range(labels.max() + 1))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    first, last = labels[:, 0], labels[:, -1]
    rows = labels.shape[0]
    for i in range(rows):
        if not first[i]:
            continue
        for j in (i - 1, i, i + 1):
            if 0 <= j < rows and last[j]:
                a, b = find(int(first[i])), find(int(last[j]))
                if a != b:
                    parent[max(a, b)] = min(a, b)
    lookup = np.array([find(k) for k in range(len(parent))])
    return lookup[labels]


def _arc_extent(cols: np.ndarray, n_theta: int) -> tuple[int, int]:
    """Smallest circular run of columns holding ``cols``: (first, last) column indices."""
    occupied = np.zeros(n_theta, dtype=bool)
    occupied[cols] = True
    if occupied.all():
        return 0, n_theta - 1
    idx = np.flatnonzero(occupied)
    gaps = np.diff(np.concatenate([idx, [idx[0] + n_theta]]))
    k = int(np.argmax(gaps))
    return int(idx[(k + 1) % len(idx)]), int(idx[k])


def uncovered_regions(theta: np.ndarray, z: np.ndarray, covered: np.ndarray,
                      theta_edges: np.ndarray, z_edges: np.ndarray, sample_area: float,
                      wall_area: float) -> tuple[np.ndarray, list[Region]]:
    """Covered fraction per map cell and the connected uncovered regions.

    A cell is uncovered when fewer than half of its samples are covered. Regions are
    8-connected groups of uncovered cells, joined across the theta seam.

    :param theta: (S,) sample azimuths, rad.
    :param z: (S,) sample heights, m.
    :param covered: (S,) bool.
    :param theta_edges: map edges, rad.
    :param z_edges: map edges, m.
    :param sample_area: surface area one sample stands for, m^2.
    :param wall_area: design area of the wall, m^2.
    :returns: the (n_z, n_theta) covered fraction (NaN where no sample) and the regions,
        largest first.
    """
    n_theta, n_z = len(theta_edges) - 1, len(z_edges) - 1
    row, col = cell_index(theta, z, theta_edges, z_edges)
    flat = row * n_theta + col
    total = np.bincount(flat, minlength=n_z * n_theta).reshape(n_z, n_theta)
    hit = np.bincount(flat, weights=covered.astype(float),
                      minlength=n_z * n_theta).reshape(n_z, n_theta)
    with np.errstate(invalid='ignore', divide='ignore'):
        fraction = np.where(total > 0, hit / np.maximum(total, 1), np.nan)
    bad = (total > 0) & (fraction < 0.5)
    labels, count = ndimage.label(bad, structure=np.ones((3, 3), dtype=int))
    regions: list[Region] = []
    if count:
        labels = _wrap_labels(labels)
        missing = np.bincount(flat, weights=(~covered).astype(float),
                              minlength=n_z * n_theta).reshape(n_z, n_theta)
        ids = np.unique(labels[labels > 0])
        areas = ndimage.sum(missing, labels, ids) * sample_area
        for lab, area in zip(ids, np.atleast_1d(areas)):
            rows, cols = np.nonzero(labels == lab)
            c0, c1 = _arc_extent(cols, n_theta)
            regions.append(Region(
                area=float(area), fraction=float(area / wall_area) if wall_area else 0.0,
                theta_start=float(np.degrees(theta_edges[c0])),
                theta_end=float(np.degrees(theta_edges[c1 + 1])) % 360.0,
                z_min=float(z_edges[rows.min()]), z_max=float(z_edges[rows.max() + 1]),
                cells=int(len(rows))))
        regions.sort(key=lambda r: r.area, reverse=True)
    return fraction, regions


def wall_area(casing: DesignCasing, surface: str) -> float:
    """Lateral area of a wall of the truncated cone, m^2."""
    fn = casing.outer_radius if surface == 'outer' else casing.inner_radius
    r0, r1 = float(fn(0.0)), float(fn(casing.height))
    return math.pi * (r0 + r1) * casing.height / math.cos(casing.cone_angle)


def wall_coverage(points: np.ndarray, casing: DesignCasing, surface: str,
                  spacing: float = 0.001, tolerance: float = 0.001, cell: float = 0.005,
                  samples: Optional[Any] = None) -> WallCoverage:
    """Coverage of one wall by the measured points assigned to it.

    :param points: (N, 3) measured points of this wall (see :func:`classify_points`), m.
    :param casing: design casing.
    :param surface: ``'outer'`` or ``'inner'``.
    :param spacing: design sample spacing, m.
    :param tolerance: distance within which a sample counts as measured, m.
    :param cell: size of the map cells for the uncovered regions, m.
    :param samples: precomputed ``casing.sample_surface(surface, spacing)`` (optional).
    :returns: the wall's coverage.
    :raises ReportError: for a bad surface name, spacing, tolerance or cell size.
    """
    if surface not in SURFACES:
        raise ReportError(f'surface must be one of {SURFACES}, got {surface!r}')
    if not (math.isfinite(spacing) and spacing > 0):
        raise ReportError(f'spacing must be > 0 m, got {spacing}')
    if samples is None:
        samples = casing.sample_surface(surface, spacing=spacing)
    covered = covered_samples(samples.points, points, tolerance)
    area = wall_area(casing, surface)
    n = len(covered)
    sample_area = area / n if n else 0.0
    theta = np.mod(np.asarray(samples.theta, dtype=float), 2 * math.pi)
    z = np.asarray(samples.z, dtype=float)
    theta_edges, z_edges = map_edges(casing, cell)
    grid, regions = uncovered_regions(theta, z, covered, theta_edges, z_edges, sample_area,
                                      area)
    covered_area_cm2 = covered.sum() * sample_area * 1e4
    n_points = int(len(np.asarray(points).reshape(-1, 3)))
    return WallCoverage(
        surface=surface, rate=float(covered.mean()) if n else 0.0, samples=n, covered=covered,
        sample_theta=theta, sample_z=z, area=area, points=n_points,
        density=float(n_points / covered_area_cm2) if covered_area_cm2 else 0.0,
        grid=grid, theta_edges=theta_edges, z_edges=z_edges, regions=regions)
