"""Oracles of the system tests that share no code with the report (casescan_bringup.core).

The report samples the design surface on a regular (arc, z) grid of ``sample_surface``, takes
the design thickness from ``design_thickness`` and finds the nearest points with a cKDTree.
These oracles get the same quantities another way:

- the design surface: area-weighted random samples of the design *mesh* (trimesh's surface
  sampling), split into the outer and the inner wall by the direction of each face's normal;
- coverage: an exhaustive nearest-point search (every measured point in a window that
  provably holds all points within the tolerance is measured), no spatial tree;
- design thickness: radial rays from the casing axis intersected with the design mesh (first
  hit = inner wall, last hit = outer wall);
- measured thickness: median radii of the points in a round patch on each wall.

All in the workpiece frame (z up the casing axis), m and rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

#: A face belongs to a wall when its normal's radial component exceeds this (cone walls:
#: cos(beta) ~ 0.99; feature side walls, rims: ~0).
WALL_NORMAL_MIN = 0.7


def wall_samples(mesh: trimesh.Trimesh, count: int, seed: int) -> dict[str, np.ndarray]:
    """Random points on the outer and the inner wall of a casing mesh, uniform in area.

    :param mesh: closed casing mesh, normals out of the material, workpiece frame.
    :param count: samples per wall.
    :param seed: random seed.
    :returns: ``{'outer': (count, 3), 'inner': (count, 3)}``, m.
    """
    centres = mesh.triangles_center
    radial = centres[:, :2] / np.linalg.norm(centres[:, :2], axis=1, keepdims=True)
    along = np.einsum('ij,ij->i', mesh.face_normals[:, :2], radial)
    out = {}
    for k, (wall, faces) in enumerate((('outer', along > WALL_NORMAL_MIN),
                                       ('inner', along < -WALL_NORMAL_MIN))):
        sub = trimesh.Trimesh(vertices=mesh.vertices, faces=mesh.faces[faces], process=False)
        pts, _ = trimesh.sample.sample_surface(sub, count, seed=seed + k)
        out[wall] = np.asarray(pts, dtype=float)
    return out


class PointIndex:
    """Measured points sorted by height, for exhaustive searches in height windows.

    :param points: (N, 3) measured points, m.
    """

    def __init__(self, points: np.ndarray) -> None:
        """Sort the points by z and keep their cylindrical coordinates."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        order = np.argsort(pts[:, 2], kind='stable')
        self.points = pts[order]
        self.z = self.points[:, 2]
        self.r = np.hypot(self.points[:, 0], self.points[:, 1])
        self.theta = np.arctan2(self.points[:, 1], self.points[:, 0])

    def window(self, z_lo: float, z_hi: float) -> slice:
        """Return the slice of points with ``z_lo <= z <= z_hi``."""
        return slice(int(np.searchsorted(self.z, z_lo, 'left')),
                     int(np.searchsorted(self.z, z_hi, 'right')))


def covered(samples: np.ndarray, index: PointIndex, tolerance: float,
            row: float = 0.002) -> np.ndarray:
    """Which samples have a measured point within ``tolerance`` (3D), by exhaustive search.

    Samples are taken in rows of ``row`` in z; a row's candidates are all points within
    ``tolerance`` of the row in z, sorted by azimuth, and of each sample the candidates within
    an azimuth window of ``2 tolerance / (r - tolerance)`` (wider than any point within
    ``tolerance`` can be); the distance of every candidate in the window is computed.

    :param samples: (S, 3) m.
    :param index: the measured points.
    :param tolerance: m.
    :param row: height of a row of samples, m.
    :returns: (S,) bool.
    """
    samples = np.asarray(samples, dtype=float)
    result = np.zeros(len(samples), dtype=bool)
    z0 = float(samples[:, 2].min())
    rows = np.floor((samples[:, 2] - z0) / row).astype(int)
    order_rows = np.argsort(rows, kind='stable')
    bounds = np.searchsorted(rows[order_rows], np.arange(rows.max() + 2))
    for k in range(rows.max() + 1):
        ids = order_rows[bounds[k]:bounds[k + 1]]
        if len(ids) == 0:
            continue
        lo = z0 + k * row - tolerance
        sl = index.window(lo, lo + row + 2 * tolerance)
        if sl.stop <= sl.start:
            continue
        th = index.theta[sl]
        order = np.argsort(th)
        # a copy shifted by 2 pi on each side handles the seam at +-pi
        th3 = np.concatenate([th[order] - 2 * math.pi, th[order], th[order] + 2 * math.pi])
        cand3 = np.tile(index.points[sl][order], (3, 1))
        s = samples[ids]
        rs = np.hypot(s[:, 0], s[:, 1])
        half = 2.0 * tolerance / np.maximum(rs - tolerance, 1e-3)
        ts = np.arctan2(s[:, 1], s[:, 0])
        a = np.searchsorted(th3, ts - half)
        b = np.searchsorted(th3, ts + half)
        width = int((b - a).max())
        if width == 0:
            continue
        # every candidate of every window: (samples, width) padded with the window's last
        j = np.minimum(a[:, None] + np.arange(width)[None, :], len(th3) - 1)
        valid = np.arange(width)[None, :] < (b - a)[:, None]
        d2 = np.sum((cand3[j] - s[:, None, :]) ** 2, axis=2)
        result[ids] = np.any(valid & (d2 <= tolerance * tolerance), axis=1)
    return result


def design_radii(mesh: trimesh.Trimesh, theta: np.ndarray, z: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Inner and outer wall radius of the design mesh on radial rays from the axis.

    :param mesh: closed casing mesh.
    :param theta: (K,) azimuths, rad.
    :param z: (K,) heights, m (inside the casing, not on a rim).
    :returns: ``(r_inner, r_outer)``, (K,) m each; NaN where a ray does not hit twice.
    """
    theta = np.asarray(theta, dtype=float)
    z = np.asarray(z, dtype=float)
    origins = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    dirs = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(z)])
    locs, ray_ids, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    r = np.hypot(locs[:, 0], locs[:, 1])
    r_in = np.full(len(z), np.inf)
    r_out = np.full(len(z), -np.inf)
    np.minimum.at(r_in, ray_ids, r)
    np.maximum.at(r_out, ray_ids, r)
    hits = np.bincount(ray_ids, minlength=len(z))
    r_in[hits < 2] = np.nan
    r_out[hits < 2] = np.nan
    return r_in, r_out


@dataclass
class PatchThickness:
    """Wall thickness of round patches away from every step of the design thickness.

    :ivar theta: (P,) patch centres, rad.
    :ivar z: (P,) m.
    :ivar design: (P,) design thickness normal to the wall (from the mesh), m.
    :ivar measured: (P,) measured thickness normal to the wall, m.
    :ivar points: (P, 2) points used on the inner and the outer wall.
    """

    theta: np.ndarray
    z: np.ndarray
    design: np.ndarray
    measured: np.ndarray
    points: np.ndarray

    @property
    def error(self) -> np.ndarray:
        """Measured minus design thickness, m."""
        return self.measured - self.design


def patch_thickness(mesh: trimesh.Trimesh, index: PointIndex, cone_angle: float,
                    height: float, count: int, radius: float, seed: int,
                    min_points: int = 20) -> PatchThickness:
    """Measure the wall thickness in random round patches that no design step crosses.

    A patch centre is kept when the design thickness (radial rays through the mesh) is the
    same at the centre and at 16 points on a circle 2 mm outside the patch. In a kept patch
    the points of each wall (within 0.5 mm of the design radius there, after removing the
    cone's slope across the patch) give a median radius; the thickness normal to the wall is
    the difference times cos(beta).

    :param mesh: design mesh.
    :param index: measured points.
    :param cone_angle: beta, rad.
    :param height: casing height, m (centres stay ``radius + 5 mm`` off the rims).
    :param count: patch centres to draw.
    :param radius: patch radius, m.
    :param seed: random seed.
    :param min_points: fewest points per wall for a patch to count.
    :returns: the kept patches.
    """
    rng = np.random.default_rng(seed)
    margin = radius + 0.005
    theta = rng.uniform(-math.pi, math.pi, count)
    z = rng.uniform(margin, height - margin, count)
    ring = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
    r_in0, r_out0 = design_radii(mesh, theta, z)
    reach = radius + 0.002
    dth = (reach * np.cos(ring))[None, :] / np.maximum(r_in0, 0.1)[:, None]
    dz = (reach * np.sin(ring))[None, :].repeat(count, 0)
    rr_in, rr_out = design_radii(mesh, (theta[:, None] + dth).ravel(), (z[:, None] + dz).ravel())
    cb, tb = math.cos(cone_angle), math.tan(cone_angle)
    t0 = (r_out0 - r_in0) * cb
    t_ring = ((rr_out - rr_in) * cb).reshape(count, -1)
    flat = np.all(np.abs(t_ring - t0[:, None]) < 1e-6, axis=1) & np.isfinite(t0)
    keep_th, keep_z, design, measured, used = [], [], [], [], []
    for k in np.flatnonzero(flat):
        sl = index.window(z[k] - radius, z[k] + radius)
        dthp = np.mod(index.theta[sl] - theta[k] + math.pi, 2.0 * math.pi) - math.pi
        near = np.flatnonzero(np.abs(dthp) * r_in0[k] <= radius)
        dthp = dthp[near]
        dzp = index.z[sl][near] - z[k]
        r_ref = index.r[sl][near] - dzp * tb
        inside = (dthp * r_in0[k]) ** 2 + dzp ** 2 <= radius * radius
        on_in = inside & (np.abs(r_ref - r_in0[k]) < 0.0005)
        on_out = inside & (np.abs(r_ref - r_out0[k]) < 0.0005)
        n_in, n_out = int(on_in.sum()), int(on_out.sum())
        if n_in < min_points or n_out < min_points:
            continue
        keep_th.append(theta[k])
        keep_z.append(z[k])
        design.append(t0[k])
        measured.append((np.median(r_ref[on_out]) - np.median(r_ref[on_in])) * cb)
        used.append((n_in, n_out))
    return PatchThickness(theta=np.array(keep_th), z=np.array(keep_z), design=np.array(design),
                          measured=np.array(measured), points=np.array(used).reshape(-1, 2))
