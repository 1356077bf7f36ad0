"""Fast coverage estimate of a scan plan in the cell, and where coverage is lost (ROS-free).

The executor (:mod:`.executor`) measures points frame by frame with the laser model. For
planning, an estimate that answers "which design-surface samples can this plan measure,
and if not, why" is needed in seconds. It works on the design-surface grid of the report
(:meth:`ConeCasing.sample_surface`, 1 mm by default) and on the scanner poses sampled
along the plan's scan moves (``step`` apart):

1. **Cell masks** (:meth:`~.cell_check.SimCellCheck.masks`): at every sampled pose
   (:func:`~.plan_samples.scan_move_samples`) the robot joints (IK nearest to the previous
   joints, as the executor does), collisions (``SimWorld``), and tracking
   (:class:`~.tracker.TrackerModel` with the robot at those joints).
2. **Surface visibility** (:class:`SurfaceGrid`): a sample is seen from a pose by the rules
   of the laser (:mod:`.visibility`, the same rules and defaults as
   :class:`~.laser.LaserScanner`): inside the field and the depth band, incidence at most
   ``max_incidence``, the laser ray reaches it first (Embree closest hit) and both stereo
   cameras see the hit point (Embree occlusion).
3. A sample is *covered* when it is seen from at least one pose that is reachable,
   collision-free and tracked. Every uncovered sample gets the furthest level it reached,
   which names the loss: ``field`` (never in a field/band: rims, gaps between rings),
   ``shadow`` (in the field but incidence or camera/laser shadow: ribs, bosses, pocket
   walls), ``robot`` (seen only from unreachable or colliding poses), ``tracker`` (seen
   only from poses where the tracker loses the scanner).

The laser at full rate lays several rays per mm^2 on every patch it sweeps (60,000 rays/s,
the field passes a point in ``0.25 m / v`` = 6 s), so "seen from a sampled pose" stands for
"a measured point within 1 mm" except within a few mm of a field edge; ``field_margin``
shrinks the field by that much. :func:`line_of_sight_exclusion` finds the samples no
admissible scanner pose can see at all (excluded from the rate and reported apart). The
first estimate of tracking losses (the casing alone between tracker and scanner) is
:mod:`.occlusion`.

Frames: poses and samples in the workpiece frame, the cell in the world frame; m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from casescan_planner.core.cell_check import CellMasks
from casescan_planner.core.kinds import SURFACES, surface_name
from casescan_scanner_sim.core import visibility as vis
from casescan_scanner_sim.core.cell_check import SimCellCheck
from casescan_scanner_sim.core.plan_samples import ScanSamples, plan_yaw, scan_move_samples
from casescan_scanner_sim.core.raycast import RayScene

#: Levels a design sample reaches (see the module docstring), in order.
LEVEL_NAMES = ('field', 'shadow', 'robot', 'tracker', 'covered')
FIELD, SHADOW, ROBOT, TRACKER, COVERED = range(5)


# ---------------------------------------------------------------------- surface grid
@dataclass
class WallSamples:
    """Design-surface samples of one wall, sorted by row (z), azimuth uniform per row.

    :param surface: ``'outer'`` or ``'inner'``.
    :param points: ``(S, 3)`` m.
    :param normals: ``(S, 3)`` unit, out of the material.
    :param theta: ``(S,)`` rad in ``(-pi, pi)``.
    :param z: ``(S,)`` m.
    :param row_z: ``(R,)`` height of each row, m.
    :param row_start: ``(R,)`` first sample of each row.
    :param row_count: ``(R,)`` samples per row.
    """

    surface: str
    points: np.ndarray
    normals: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    row_z: np.ndarray
    row_start: np.ndarray
    row_count: np.ndarray

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.points.shape[0])

    def window(self, theta_c: float, z_c: float, half_arc: float, half_z: float
               ) -> np.ndarray:
        """Return the indices of the samples within an (arc, z) window around ``(theta_c, z_c)``.

        :param theta_c: window centre azimuth, rad.
        :param z_c: window centre height, m.
        :param half_arc: half-width along the circumference, m.
        :param half_z: half-height, m.
        :returns: ``(K,)`` sample indices.
        """
        r0 = int(np.searchsorted(self.row_z, z_c - half_z, side='left'))
        r1 = int(np.searchsorted(self.row_z, z_c + half_z, side='right'))
        if r1 <= r0:
            return np.zeros(0, dtype=np.int64)
        rows = np.arange(r0, r1)
        counts = self.row_count[rows]
        radius = np.maximum(np.hypot(self.points[self.row_start[rows], 0],
                                     self.points[self.row_start[rows], 1]), 1e-3)
        half_t = np.minimum(half_arc / radius, math.pi)
        k0 = np.floor((theta_c - half_t + math.pi) / (2 * math.pi) * counts).astype(np.int64)
        k1 = np.ceil((theta_c + half_t + math.pi) / (2 * math.pi) * counts).astype(np.int64)
        k1 = np.minimum(k1, k0 + counts)
        n = k1 - k0
        total = int(n.sum())
        if total <= 0:
            return np.zeros(0, dtype=np.int64)
        rep = np.repeat(np.arange(len(rows)), n)
        offs = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
        k = (np.repeat(k0, n) + offs) % np.repeat(counts, n)
        return self.row_start[rows][rep] + k


def _cone_of(casing: Any) -> Any:
    return getattr(casing, 'cone', casing)


def wall_samples(casing: Any, surface: str, spacing: float,
                 scene: Optional[RayScene] = None) -> WallSamples:
    """Design samples of a wall (mesh casings: the fitted cone's grid projected on the mesh).

    :param casing: ``ConeCasing`` (its :meth:`sample_surface`) or ``MeshCasing`` (the
        cone's grid moved radially onto the mesh surface, mesh normals; samples whose ray
        finds no surface within 5 cm are dropped).
    :param surface: ``'outer'`` or ``'inner'``.
    :param spacing: m.
    :param scene: ray scene of the mesh (needed for a mesh casing).
    :returns: :class:`WallSamples`.
    """
    cone = _cone_of(casing)
    s = cone.sample_surface(surface, spacing)
    pts, nrm = np.asarray(s.points, float), np.asarray(s.normals, float)
    theta, z = np.asarray(s.theta, float), np.asarray(s.z, float)
    if cone is not casing:
        if scene is None:
            scene = RayScene.of_meshes(casing.mesh())
        d = -nrm                        # from free space toward the material
        start = pts + 0.05 * nrm
        t, ng = scene.first_hit(start, d, np.full(len(pts), 0.1))
        ok = np.isfinite(t)
        ng = ng / np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-12)
        ng = np.where((np.einsum('ij,ij->i', ng, nrm) < 0)[:, None], -ng, ng)
        pts = np.where(ok[:, None], start + t[:, None] * d, pts)
        nrm = np.where(ok[:, None], ng, nrm)
        pts, nrm, theta, z = pts[ok], nrm[ok], theta[ok], z[ok]
    change = np.concatenate([[True], np.diff(z) != 0.0])
    row_start = np.flatnonzero(change)
    row_count = np.diff(np.concatenate([row_start, [len(z)]]))
    return WallSamples(surface, pts, nrm, theta, z, z[row_start], row_start, row_count)


class SurfaceGrid:
    """Design-surface samples of both walls with the visibility test of the laser model.

    :param casing: ``ConeCasing`` or ``MeshCasing``.
    :param scanner: scanner model (standoff band, fan and sector angles).
    :param mesh: casing mesh the rays are cast against (default ``casing.mesh()``).
    :param spacing: sample spacing, m (1 mm = the report's grid).
    :param surfaces: walls to sample.
    :param max_incidence: largest incidence angle, rad (the laser's,
        :data:`~.visibility.MAX_INCIDENCE`).
    :param camera_baseline: stereo baseline along the scanner x axis, m (the laser's,
        :data:`~.visibility.CAMERA_BASELINE`).
    :param field_margin: the field is shrunk by this much at its edges (at the standoff),
        m, to stand for the sparser rays there.
    :param hit_tolerance: a laser ray reaches a sample when its first hit is no more than
        this short of the sample, m.
    """

    def __init__(self, casing: Any, scanner: Any, mesh: Any = None, spacing: float = 0.001,
                 surfaces: Sequence[str] = SURFACES,
                 max_incidence: float = vis.MAX_INCIDENCE,
                 camera_baseline: float = vis.CAMERA_BASELINE,
                 field_margin: float = 0.003, hit_tolerance: float = 0.001) -> None:
        """Sample the walls and build the ray scene."""
        if mesh is None:
            mesh = casing.mesh()
        self.casing = casing
        self.scanner = scanner
        self.scene = RayScene.of_meshes(mesh)
        self.spacing = float(spacing)
        self.walls: Dict[str, WallSamples] = {
            s: wall_samples(casing, s, spacing, self.scene) for s in surfaces}
        self.smin = float(scanner.standoff_min)
        self.smax = float(scanner.standoff_max)
        shrink = field_margin / float(scanner.standoff)
        self.tan_u = math.tan(0.5 * float(scanner.fan_angle)) - shrink
        self.tan_v = math.tan(0.5 * float(scanner.sector_angle)) - shrink
        self.cos_inc = math.cos(max_incidence)
        self.baseline = float(camera_baseline)
        self.hit_tolerance = float(hit_tolerance)
        self.half_window = self.smax * max(self.tan_u, self.tan_v) + 0.02

    def candidates(self, surface: str, T_ws: np.ndarray) -> np.ndarray:
        """Return the samples of a wall near the patch a pose looks at.

        :param surface: wall.
        :param T_ws: ``(4, 4)`` scanner pose, workpiece frame.
        :returns: sample indices.
        """
        c = T_ws[:3, 3] + float(self.scanner.standoff) * T_ws[:3, 2]
        theta_c = math.atan2(c[1], c[0])
        return self.walls[surface].window(theta_c, float(c[2]), self.half_window,
                                          self.half_window)

    def in_field(self, surface: str, T_ws: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Which samples lie in the field and depth band of a pose (geometry only).

        :param surface: wall.
        :param T_ws: ``(4, 4)`` pose.
        :param idx: ``(K,)`` sample indices.
        :returns: ``(K,)`` bool.
        """
        w = self.walls[surface]
        p = (w.points[idx] - T_ws[:3, 3]) @ T_ws[:3, :3]
        return vis.in_field(p, self.tan_u, self.tan_v, self.smin, self.smax)

    def visible(self, surface: str, T_ws: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Which in-field samples the laser measures: incidence, laser ray, both cameras.

        :param surface: wall.
        :param T_ws: ``(4, 4)`` pose.
        :param idx: ``(K,)`` sample indices (already in the field).
        :returns: ``(K,)`` bool.
        """
        if len(idx) == 0:
            return np.zeros(0, dtype=bool)
        w = self.walls[surface]
        o = T_ws[:3, 3]
        d = w.points[idx] - o
        dist = np.linalg.norm(d, axis=1)
        d /= dist[:, None]
        ok = -np.einsum('ij,ij->i', d, w.normals[idx]) >= self.cos_inc
        sel = np.flatnonzero(ok)
        t, ng = self.scene.first_hit(np.repeat(o[None], len(sel), axis=0), d[sel],
                                     dist[sel] + 2.0 * self.hit_tolerance)
        reach = np.isfinite(t) & (t >= dist[sel] - self.hit_tolerance)
        sel, t, ng = sel[reach], t[reach], ng[reach]
        out = np.zeros(len(idx), dtype=bool)
        if len(sel) == 0:
            return out
        hit = o + d[sel] * t[:, None]
        n = ng / np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-12)
        n = np.where((np.einsum('ij,ij->i', n, d[sel]) > 0)[:, None], -n, n)
        start = hit + vis.SURFACE_EPS * n
        cams = T_ws[:3, :3] @ vis.camera_centres(self.baseline).T + o[:, None]
        good, _ = vis.stereo_visible(self.scene, start, n, list(cams.T))
        out[sel[good]] = True
        return out


# ---------------------------------------------------------------------- estimate
@dataclass
class WallEstimate:
    """Estimated coverage of one wall.

    :param surface: wall.
    :param samples: design samples.
    :param level: ``(S,)`` int8 level per sample (:data:`LEVEL_NAMES`).
    :param excluded: ``(S,)`` bool, no admissible line of sight (None: not computed).
    """

    surface: str
    samples: WallSamples
    level: np.ndarray
    excluded: Optional[np.ndarray] = None

    @property
    def rate(self) -> float:
        """Covered share of all samples."""
        return float(np.mean(self.level == COVERED)) if len(self.level) else 0.0

    @property
    def rate_reachable(self) -> float:
        """Covered share of the samples some line of sight reaches (excluded removed)."""
        if self.excluded is None:
            return self.rate
        keep = ~self.excluded
        return float(np.mean(self.level[keep] == COVERED)) if keep.any() else 1.0

    @property
    def excluded_fraction(self) -> float:
        """Share of the samples no admissible pose sees (0 when not computed)."""
        return float(np.mean(self.excluded)) if self.excluded is not None and \
            len(self.excluded) else 0.0

    def losses(self) -> Dict[str, float]:
        """Share of the wall lost per cause (``field``, ``shadow``, ``robot``, ``tracker``).

        Samples excluded by :func:`line_of_sight_exclusion` are counted as ``excluded``
        instead of their level.
        """
        n = max(len(self.level), 1)
        lost = self.level != COVERED
        if self.excluded is not None:
            ex = self.excluded & lost
        else:
            ex = np.zeros_like(lost)
        out = {name: float(np.count_nonzero(lost & ~ex & (self.level == k)) / n)
               for k, name in enumerate(LEVEL_NAMES[:4])}
        out['excluded'] = float(np.count_nonzero(ex) / n)
        return out

    def losses_by_band(self, edges: Sequence[float]) -> List[Dict[str, float]]:
        """Return :meth:`losses` per height band ``edges[k] <= z < edges[k + 1]``.

        :param edges: band edges, m.
        :returns: per band the shares of its samples, with ``rate``, ``z0``, ``z1``.
        """
        out = []
        e = np.asarray(edges, dtype=float)
        for k in range(len(e) - 1):
            m = (self.samples.z >= e[k]) & (self.samples.z < e[k + 1])
            sub = WallEstimate(self.surface, self.samples, self.level[m],
                               None if self.excluded is None else self.excluded[m])
            d = sub.losses()
            d['rate'] = sub.rate
            d['z0'], d['z1'] = float(e[k]), float(e[k + 1])
            out.append(d)
        return out


@dataclass
class CoverageEstimate:
    """Result of :func:`estimate_coverage`.

    :param walls: per wall.
    :param samples: sampled poses.
    :param masks: cell masks at the sampled poses.
    :param ring_stats: per ring: sampled poses and the shares unreachable, colliding and
        untracked, with the most frequent reason.
    """

    walls: Dict[str, WallEstimate]
    samples: ScanSamples
    masks: CellMasks
    ring_stats: List[Dict[str, Any]] = field(default_factory=list)

    def rate(self, surface: str) -> float:
        """Estimated reconstruction rate of a wall (all samples)."""
        return self.walls[surface].rate


def accumulate(grid: SurfaceGrid, samples: ScanSamples, pose_level: np.ndarray,
               levels: Optional[Dict[str, np.ndarray]] = None) -> Dict[str, np.ndarray]:
    """Raise every design sample to the best level the sampled poses give it.

    :param grid: surface grid.
    :param samples: sampled poses (``surface`` decides the wall each pose looks at).
    :param pose_level: ``(M,)`` the level a visible sample reaches from each pose:
        :data:`SHADOW` + 1 = ROBOT (pose unreachable or colliding), TRACKER (reachable,
        untracked) or COVERED.
    :param levels: levels to update in place (default: all zeros).
    :returns: ``{surface: (S,) int8 levels}``.
    """
    if levels is None:
        levels = {s: np.zeros(len(w), dtype=np.int8) for s, w in grid.walls.items()}
    for k in range(len(samples)):
        surface = surface_name(samples.surface[k])
        if surface not in grid.walls:
            continue
        lev = levels[surface]
        top = int(pose_level[k])
        T = samples.poses[k]
        idx = grid.candidates(surface, T)
        idx = idx[lev[idx] < top]
        if len(idx) == 0:
            continue
        inf = grid.in_field(surface, T, idx)
        idx = idx[inf]
        lev[idx] = np.maximum(lev[idx], SHADOW)
        vis = grid.visible(surface, T, idx)
        lev[idx[vis]] = top
    return levels


def pose_levels(masks: CellMasks) -> np.ndarray:
    """Level a visible sample reaches from each pose (see :func:`accumulate`).

    :param masks: cell masks.
    :returns: ``(M,)`` int8.
    """
    out = np.full(len(masks.reachable), ROBOT, dtype=np.int8)
    out[masks.robot_ok] = TRACKER
    out[masks.ok] = COVERED
    return out


def ring_statistics(samples: ScanSamples, masks: CellMasks, plan: Any
                    ) -> List[Dict[str, Any]]:
    """Per ring: shares of the sampled poses unreachable, colliding, untracked.

    :param samples: sampled poses.
    :param masks: their masks.
    :param plan: the plan (ring surfaces and heights).
    :returns: one dict per ring.
    """
    out = []
    for ring in plan.rings:
        m = samples.ring == ring.index
        n = int(m.sum())
        if n == 0:
            continue
        bad = [r for r, mm in zip(masks.reasons, m) if mm and r]
        common = max(set(bad), key=bad.count) if bad else ''
        out.append(dict(ring=ring.index, surface=ring.surface, height=float(ring.height),
                        poses=n,
                        unreachable=float(np.mean(~masks.reachable[m])),
                        colliding=float(np.mean(masks.reachable[m] & ~masks.collision_free[m])),
                        untracked=float(np.mean(masks.robot_ok[m] & ~masks.tracked[m])),
                        ok=float(np.mean(masks.ok[m])), reason=common))
    return out


def estimate_coverage(plan: Any, cell: SimCellCheck, grid: SurfaceGrid, *,
                      yaw: Optional[np.ndarray] = None, step: float = 0.02,
                      masks: Optional[CellMasks] = None,
                      exclusion: Optional[Dict[str, np.ndarray]] = None) -> CoverageEstimate:
    """Estimate the coverage of a plan in the cell (see the module docstring).

    :param plan: core scan plan.
    :param cell: the simulated cell holding the casing.
    :param grid: surface grid of the casing.
    :param yaw: positioner yaw per plan pose (default :func:`plan_yaw` ``'plan'``).
    :param step: spacing of the sampled poses along the scan moves, m.
    :param masks: precomputed masks for these samples (optional).
    :param exclusion: ``{surface: (S,) bool}`` of :func:`line_of_sight_exclusion`.
    :returns: :class:`CoverageEstimate`.
    """
    if yaw is None:
        yaw = plan_yaw(plan, cell.layout, 'plan')
    samples = scan_move_samples(plan, yaw, step)
    if masks is None:
        masks = cell.masks(samples.poses, samples.yaw)
    levels = accumulate(grid, samples, pose_levels(masks))
    walls = {s: WallEstimate(s, grid.walls[s], levels[s],
                             None if exclusion is None else exclusion.get(s))
             for s in grid.walls}
    return CoverageEstimate(walls, samples, masks, ring_statistics(samples, masks, plan))


# ---------------------------------------------------------------------- exclusion
def line_of_sight_exclusion(grid: SurfaceGrid, levels: Dict[str, np.ndarray],
                            tilts: Sequence[float] = tuple(math.radians(a) for a in
                                                           (0.0, 15.0, 30.0, 45.0, 60.0)),
                            azimuths: int = 12,
                            standoffs: Sequence[float] = (0.25, 0.30, 0.35)
                            ) -> Dict[str, np.ndarray]:
    """Find the samples no admissible scanner pose can measure, whatever robot and tracker.

    Only samples not already seen geometrically (level below ROBOT) are tested. For each,
    scanner origins are placed along directions in a cone about the sample's normal
    (``tilts`` from the normal x ``azimuths`` around it; incidence = tilt <= 60 deg < the
    laser's 70) at the ``standoffs``, with the camera baseline along either tangent of the
    wall (circumferential or along the generatrix). The sample is admissible when for some
    such pose the laser ray reaches it first, both cameras see it and the scanner origin
    lies outside the casing material with a free line to it. No robot, tracker or scanner
    body is considered, so the exclusion is a lower bound of what is truly unreachable.

    :param grid: surface grid.
    :param levels: levels from :func:`accumulate` (samples at ROBOT or above are skipped).
    :param tilts: angles of the view from the normal, rad.
    :param azimuths: directions around the normal per tilt.
    :param standoffs: distances along the view, m.
    :returns: ``{surface: (S,) bool}``, True = no line of sight (excluded).
    """
    out = {}
    for surface, w in grid.walls.items():
        excl = np.zeros(len(w), dtype=bool)
        todo = np.flatnonzero(levels[surface] < ROBOT)
        if len(todo) == 0:
            out[surface] = excl
            continue
        p = w.points[todo]
        n = w.normals[todo]
        t1 = np.column_stack([-np.sin(w.theta[todo]), np.cos(w.theta[todo]),
                              np.zeros(len(todo))])
        t2 = np.cross(n, t1)
        seen = np.zeros(len(todo), dtype=bool)
        for tilt in tilts:
            for a in (np.arange(azimuths) * 2 * math.pi / azimuths if tilt > 0 else [0.0]):
                v = math.cos(tilt) * n + math.sin(tilt) * (math.cos(a) * t1
                                                           + math.sin(a) * t2)
                for s in standoffs:
                    rest = np.flatnonzero(~seen)
                    if len(rest) == 0:
                        break
                    o = p[rest] + s * v[rest]
                    d = -v[rest]
                    t, _ = grid.scene.first_hit(o, d, np.full(len(rest), s + 0.002))
                    reach = np.isfinite(t) & (t >= s - grid.hit_tolerance)
                    r2 = rest[reach]
                    if len(r2) == 0:
                        continue
                    hit = o[reach] + d[reach] * t[reach][:, None] + vis.SURFACE_EPS * n[r2]
                    for axis in (t1, t2):
                        cams = [o[reach] + sgn * 0.5 * grid.baseline * axis[r2]
                                for sgn in (-1.0, 1.0)]
                        good, _ = vis.stereo_visible(grid.scene, hit, n[r2], cams)
                        seen[r2[good]] = True
        excl[todo[~seen]] = True
        out[surface] = excl
    return out
