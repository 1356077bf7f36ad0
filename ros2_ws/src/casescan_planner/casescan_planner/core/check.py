"""Geometric checks of a scan plan against the real 3D cone (not the planar paper model).

The laser field is modelled as the scanner's laser cross: the transverse fan (rays in the
scanner x-z plane, angle in ``[-alpha/2, alpha/2]`` from z) and the vertical sector (rays in
the y-z plane, ``[-theta/2, theta/2]``). For every linear scan move the rays are cast from the
move's start, middle and end with the move's (fixed) orientation and intersected with the
nominal cone of the ring's wall (extended beyond the rims, so rings overhanging a rim are
judged on the continued wall): for rings of a wall profile the cone, cylinder or face plane
of the ring's own segment. Every ray must hit within ``[standoff_min, standoff_max]``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import SCAN

if TYPE_CHECKING:  # pragma: no cover
    from casescan_planner.core.plan import Ring, ScanPlan


def ray_cone_distance(origins: np.ndarray, directions: np.ndarray, r0: float,
                      slope: float) -> np.ndarray:
    """Distance along rays to the cone ``hypot(x, y) = r0 + slope z`` (nearest hit, s > 0).

    :param origins: ``(N, 3)`` ray origins, m.
    :param directions: ``(N, 3)`` unit directions.
    :param r0: cone radius at z = 0, m.
    :param slope: ``tan(beta)``.
    :returns: ``(N,)`` distances, m; NaN where the ray misses the nappe with positive radius.
    """
    p = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    rz = r0 + slope * p[:, 2]
    a = d[:, 0] ** 2 + d[:, 1] ** 2 - slope * slope * d[:, 2] ** 2
    b = 2.0 * (p[:, 0] * d[:, 0] + p[:, 1] * d[:, 1] - slope * rz * d[:, 2])
    c = p[:, 0] ** 2 + p[:, 1] ** 2 - rz * rz
    disc = b * b - 4.0 * a * c
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide='ignore', invalid='ignore'):
        small = np.abs(a) < 1e-14
        s1 = np.where(small, -c / b, (-b - sq) / (2.0 * a))
        s2 = np.where(small, np.inf, (-b + sq) / (2.0 * a))
    out = np.full(p.shape[0], np.inf)
    for s in (s1, s2):
        z = p[:, 2] + s * d[:, 2]
        valid = (disc >= 0.0) & np.isfinite(s) & (s > 1e-12) & (r0 + slope * z > 0.0)
        out = np.where(valid & (s < out), s, out)
    return np.where(np.isfinite(out), out, np.nan)


def field_rays(fan_angle: float, sector_angle: float, count: int = 9) -> np.ndarray:
    """Return the unit directions of the laser cross in the scanner frame.

    :param fan_angle: alpha, rad (x-z plane).
    :param sector_angle: theta, rad (y-z plane).
    :param count: rays per fan (odd: includes the central ray).
    :returns: ``(2 count, 3)`` directions.
    """
    a = np.linspace(-0.5 * fan_angle, 0.5 * fan_angle, count)
    t = np.linspace(-0.5 * sector_angle, 0.5 * sector_angle, count)
    fan = np.column_stack([np.sin(a), np.zeros_like(a), np.cos(a)])
    sector = np.column_stack([np.zeros_like(t), np.sin(t), np.cos(t)])
    return np.vstack([fan, sector])


@dataclass(frozen=True)
class BandReport:
    """Result of :func:`check_band`.

    :param ok: every ray of every scan move is in the band.
    :param min_distance: shortest ray over all scan moves, m.
    :param max_distance: longest ray, m.
    :param worst_pose: index of the pose whose move holds the worst ray (-1 if none).
    :param misses: rays that miss the wall.
    :param moves: scan moves checked.
    :param message: text for errors ('' if ok).
    """

    ok: bool
    min_distance: float
    max_distance: float
    worst_pose: int
    misses: int
    moves: int
    message: str


def plane_distance(origins: np.ndarray, directions: np.ndarray, z: float) -> np.ndarray:
    """Distance along rays to the plane ``z = const`` (hits with s > 0).

    :param origins: ``(N, 3)`` ray origins, m.
    :param directions: ``(N, 3)`` unit directions.
    :param z: height of the plane, m.
    :returns: ``(N,)`` distances, m; NaN where a ray runs parallel or away.
    """
    p = np.asarray(origins, dtype=float)
    d = np.asarray(directions, dtype=float)
    with np.errstate(divide='ignore', invalid='ignore'):
        s = (z - p[:, 2]) / d[:, 2]
    return np.where(np.isfinite(s) & (s > 1e-12), s, np.nan)


def _ring_surface(plan: 'ScanPlan', ring: 'Ring') -> Tuple[str, float, float]:
    """Return the surface a ring is checked against: ``('cone', r0, slope)`` or a plane.

    A plane is ``('plane', z, 0)``.

    Rings of a wall profile (``ring.segment >= 0``) are checked against their own segment,
    extended beyond its ends (the cone or cylinder of the segment, or the plane of a face);
    the paper's rings against the casing's single cone.
    """
    if ring.segment >= 0:
        seg = plan.casing.profile.segments[ring.segment]
        if seg.kind == 'face':
            return 'plane', float(seg.start[1]), 0.0
        (r0, z0), beta = seg.bottom, seg.beta
        slope = math.tan(beta)
        return 'cone', r0 - z0 * slope, slope
    cone = plan.casing.cone
    return 'cone', float(cone.surface_radius(ring.surface, 0.0)), math.tan(cone.cone_angle)


def scan_move_distances(plan: 'ScanPlan', samples: int = 3, rays: int = 9) -> np.ndarray:
    """Laser ray lengths of every scan move of a plan.

    :param plan: the plan.
    :param samples: positions per move (start ... end, evenly; 3 = ends and middle).
    :param rays: rays per fan of the laser cross.
    :returns: ``(M, samples, 2 rays)`` distances, m (NaN = miss) for the M scan moves in
        pose order (move into pose ``i`` for every SCAN pose ``i``).
    """
    idx = np.flatnonzero(plan.kinds == SCAN)
    idx = idx[idx > 0]
    if idx.size == 0:
        return np.zeros((0, samples, 2 * rays))
    R = tf.matrix_from_quat(plan.quaternions[idx])
    p1 = plan.positions[idx]
    p0 = plan.positions[idx - 1]
    w = np.linspace(0.0, 1.0, samples)
    pts = p0[:, None, :] + w[None, :, None] * (p1 - p0)[:, None, :]       # (M, S, 3)
    dirs_local = field_rays(plan.scanner.fan_angle, plan.scanner.sector_angle, rays)
    dirs = np.einsum('mij,rj->mri', R, dirs_local)                         # (M, R, 3)
    ring_of = np.asarray(plan.ring_index)[idx]
    out = np.empty((idx.size, samples, dirs_local.shape[0]))
    for k in np.unique(ring_of):
        sel = ring_of == k
        kind, a, b = _ring_surface(plan, plan.rings[int(k)])
        o = np.repeat(pts[sel][:, :, None, :], dirs_local.shape[0], axis=2)
        d = np.repeat(dirs[sel][:, None, :, :], samples, axis=1)
        if kind == 'plane':
            dist = plane_distance(o.reshape(-1, 3), d.reshape(-1, 3), a)
        else:
            dist = ray_cone_distance(o.reshape(-1, 3), d.reshape(-1, 3), a, b)
        out[sel] = dist.reshape(o.shape[:3])
    return out


def check_band(plan: 'ScanPlan', samples: int = 3, rays: int = 9) -> BandReport:
    """Check that every laser ray of every scan move hits the wall inside the band.

    :param plan: the plan.
    :param samples: positions per move (3 = start, middle, end).
    :param rays: rays per fan of the laser cross.
    :returns: :class:`BandReport`.
    """
    dist = scan_move_distances(plan, samples, rays)
    lo, hi = plan.scanner.standoff_min, plan.scanner.standoff_max
    if dist.size == 0:
        return BandReport(True, math.nan, math.nan, -1, 0, 0, '')
    misses = int(np.sum(~np.isfinite(dist)))
    dmin = float(np.nanmin(dist)) if misses < dist.size else math.nan
    dmax = float(np.nanmax(dist)) if misses < dist.size else math.nan
    idx = np.flatnonzero(plan.kinds == SCAN)
    idx = idx[idx > 0]
    bad = (~np.isfinite(dist)) | (dist < lo - 1e-9) | (dist > hi + 1e-9)
    if not bad.any():
        return BandReport(True, dmin, dmax, -1, 0, int(idx.size), '')
    move = int(np.argmax(bad.reshape(bad.shape[0], -1).any(axis=1)))
    pose = int(idx[move])
    ring = plan.rings[int(plan.ring_index[pose])]
    row = dist[move]
    worst = np.nanmax(row) if np.any(np.isfinite(row)) else math.nan
    best = np.nanmin(row) if np.any(np.isfinite(row)) else math.nan
    msg = (f'laser field leaves the {lo}-{hi} m band on ring {ring.index} ({ring.surface}, '
           f'gamma {math.degrees(ring.deflection_angle):.3f} deg, {ring.postures} sides) at the '
           f'scan move into pose {pose}: ray lengths {best:.4f}-{worst:.4f} m, '
           f'{int(np.sum(~np.isfinite(row)))} rays miss the wall; use a smaller deflection '
           'angle or method model')
    return BandReport(False, dmin, dmax, pose, misses, int(idx.size), msg)


def standoff_along_z(plan: 'ScanPlan', pose_indices: np.ndarray) -> np.ndarray:
    """Distance from each pose along its z axis to the nominal surface of its ring, m.

    :param plan: the plan.
    :param pose_indices: ``(K,)`` pose indices.
    :returns: ``(K,)`` distances, m (NaN = miss).
    """
    idx = np.asarray(pose_indices, dtype=int)
    R = tf.matrix_from_quat(plan.quaternions[idx])
    out = np.empty(idx.size)
    ring_of = np.asarray(plan.ring_index)[idx]
    for k in np.unique(ring_of):
        sel = ring_of == k
        kind, a, b = _ring_surface(plan, plan.rings[int(k)])
        if kind == 'plane':
            out[sel] = plane_distance(plan.positions[idx[sel]], R[sel][:, :, 2], a)
        else:
            out[sel] = ray_cone_distance(plan.positions[idx[sel]], R[sel][:, :, 2], a, b)
    return out
