"""Wall thickness measured on a casing mesh: ray casts through the material (Embree).

The design thickness of a mesh casing at a point of a wall is the length of the line
through the material along the wall's normal: a ray starts outside the part
(``start_outside`` off the nominal wall along its material normal), travels against that
normal, enters the material at the first surface it meets and leaves it at the next. On an
outer wall that is the distance from the outer to the inner surface, features included (a
pocket is thinner, a boss thicker). The profile's own thickness
(:meth:`~casescan_planner.core.profile.WallProfile.thickness_at`) is the nominal value to
compare with.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np
import trimesh

from casescan_planner.core.profile import Section, WallProfile
from casescan_planner.errors import CasingError

#: Default start of the rays outside the nominal wall, m (clears bosses).
START_OUTSIDE = 0.02
#: Step past the entry point before the second cast, m.
_NUDGE = 1e-6


def _intersector(mesh: trimesh.Trimesh) -> object:
    """Embree intersector of a mesh (trimesh's own fallback if Embree is missing)."""
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector
        return RayMeshIntersector(mesh)
    except Exception:  # pragma: no cover - embreex is part of the lock
        from trimesh.ray.ray_triangle import RayMeshIntersector as Slow
        return Slow(mesh)


class MeshThickness:
    """Thickness along lines through a mesh (one ray scene, reused).

    :param mesh: closed mesh, workpiece frame, normals out of the material.
    """

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.mesh = mesh
        self._ray = _intersector(mesh)

    def _first(self, origins: np.ndarray, dirs: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray]:
        """First hit distance (inf if none) and the hit face's normal dot the ray."""
        idx = self._ray.intersects_first(origins, dirs)
        dist = np.full(len(origins), np.inf)
        facing = np.zeros(len(origins))
        hit = idx >= 0
        if hit.any():
            tri = self.mesh.triangles[idx[hit]]
            nrm = self.mesh.face_normals[idx[hit]]
            # distance along the ray to the hit face's plane (exact, float64)
            den = np.einsum('ij,ij->i', nrm, dirs[hit])
            num = np.einsum('ij,ij->i', nrm, tri[:, 0] - origins[hit])
            with np.errstate(divide='ignore', invalid='ignore'):
                dist[hit] = np.where(np.abs(den) > 1e-12, num / den, np.inf)
            facing[hit] = den
        return dist, facing

    def through(self, points: np.ndarray, into: np.ndarray, *,
                start_outside: float = START_OUTSIDE) -> Tuple[np.ndarray, np.ndarray]:
        """Thickness of the material met along ``into`` near ``points``.

        :param points: ``(N, 3)`` points on (or near) a wall, m.
        :param into: ``(N, 3)`` unit directions into the material (minus the wall normal).
        :param start_outside: rays start this far before the points, m.
        :returns: ``(thickness (N,), entry points (N, 3))``, m; NaN where the ray meets no
            material, or enters through a surface facing away.
        """
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        d = np.asarray(into, dtype=float).reshape(-1, 3)
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        o = p - start_outside * d
        t_in, f_in = self._first(o, d)
        ok = np.isfinite(t_in) & (f_in < 0.0)
        entry = o + np.where(ok, t_in, 0.0)[:, None] * d
        t_out, f_out = self._first(entry + _NUDGE * d, d)
        ok &= np.isfinite(t_out) & (f_out > 0.0)
        thick = np.where(ok, t_out + _NUDGE, np.nan)
        entry[~ok] = np.nan
        return thick, entry


def wall_points(profile: WallProfile, index: int, u: np.ndarray, theta: np.ndarray
                ) -> Tuple[np.ndarray, np.ndarray]:
    """Points on a profile segment at ``(u, theta)`` and the directions into the material.

    :param profile: the profile.
    :param index: segment index.
    :param u: ``(N,)`` parameters along the segment in [0, 1].
    :param theta: ``(N,)`` azimuths, rad.
    :returns: ``(points (N, 3), into (N, 3))``, workpiece frame.
    :raises CasingError: on a bad index.
    """
    if not 0 <= index < len(profile.segments):
        raise CasingError(f'segment index {index} out of range 0..{len(profile.segments) - 1}')
    seg = profile.segments[index]
    rz = seg.point_at(np.asarray(u, dtype=float))
    th = np.asarray(theta, dtype=float)
    pts = np.column_stack([rz[:, 0] * np.cos(th), rz[:, 0] * np.sin(th), rz[:, 1]])
    return pts, -seg.normal_3d(th)


@dataclass(frozen=True)
class ThicknessStats:
    """Wall thickness of a section measured on the mesh against the profile.

    :param section: section name.
    :param nominal: the profile's thickness normal to the main segment (middle), m.
    :param median: median measured thickness, m.
    :param p05: 5th percentile, m.
    :param p95: 95th percentile, m.
    :param count: rays that went through material.
    :param missed: rays that met none.
    """

    section: str
    nominal: float
    median: float
    p05: float
    p95: float
    count: int
    missed: int

    def describe(self) -> str:
        """Return a one-line summary in mm."""
        return (f'{self.section}: nominal {self.nominal * 1000:.3f} mm, measured median '
                f'{self.median * 1000:.3f} mm (p5 {self.p05 * 1000:.3f}, p95 '
                f'{self.p95 * 1000:.3f}; {self.count} rays, {self.missed} missed)')


def section_thickness(tool: MeshThickness, profile: WallProfile, section: Section, *,
                      n_theta: int = 36, n_u: int = 9, margin: float = 0.1,
                      start_outside: Optional[float] = None) -> ThicknessStats:
    """Measure a section's wall thickness on the mesh along its main segment's normal.

    Rays on an ``n_u`` x ``n_theta`` grid of the main segment, ``margin`` (share of its
    length) away from both ends, so the corners of neighbouring segments do not count.

    :param tool: ray scene of the mesh.
    :param profile: the profile.
    :param section: a section of it (not a face section).
    :param n_theta: azimuths.
    :param n_u: positions along the segment.
    :param margin: share of the segment length left out at each end, in [0, 0.45].
    :param start_outside: see :meth:`MeshThickness.through` (default: twice the nominal
        thickness plus 10 mm).
    :returns: the statistics.
    :raises CasingError: for a face section or bad counts.
    """
    if section.kind == 'face':
        raise CasingError(f'section {section.name!r} is a face: its thickness is not defined '
                          '(use the wall or flange sections)')
    if n_theta < 1 or n_u < 1 or not 0.0 <= margin <= 0.45:
        raise CasingError(f'n_theta and n_u must be >= 1 and margin in [0, 0.45], got '
                          f'{n_theta}, {n_u}, {margin}')
    u = np.linspace(margin, 1.0 - margin, n_u)
    th = (np.arange(n_theta) + 0.5) * (2.0 * math.pi / n_theta)
    U, TH = np.meshgrid(u, th, indexing='ij')
    pts, into = wall_points(profile, section.main, U.ravel(), TH.ravel())
    nominal = float(section.thickness)
    start = start_outside if start_outside is not None else 2.0 * nominal + 0.01
    thick, _ = tool.through(pts, into, start_outside=start)
    good = thick[np.isfinite(thick)]
    if good.size == 0:
        return ThicknessStats(section.name, nominal, math.nan, math.nan, math.nan, 0,
                              int(thick.size))
    return ThicknessStats(section.name, nominal, float(np.median(good)),
                          float(np.percentile(good, 5)), float(np.percentile(good, 95)),
                          int(good.size), int(thick.size - good.size))
