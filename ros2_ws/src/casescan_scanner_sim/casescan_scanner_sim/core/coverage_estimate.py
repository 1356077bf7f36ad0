"""Fast coverage estimate of a scan plan in the cell, and where coverage is lost (ROS-free).

The executor (:mod:`.executor`) measures points frame by frame with the laser model. For
planning, an estimate that answers "which design-surface samples can this plan measure,
and if not, why" is needed in seconds. It works on the design-surface grid of the report
(:meth:`ConeCasing.sample_surface`, 1 mm by default) and on the scanner poses sampled
along the plan's scan moves (``step`` apart):

1. **Cell masks** (:func:`cell_masks`): at every sampled pose the robot joints (IK nearest
   to the previous joints, as the executor does), collisions (``SimWorld``), and tracking
   (:class:`~.tracker.TrackerModel` with the robot at those joints).
2. **Surface visibility** (:class:`SurfaceGrid`): a sample is seen from a pose when it is
   inside the laser field (``|x/z| <= tan(fan/2)``, ``|y/z| <= tan(sector/2)``, scanner
   frame), its depth lies in the band, the incidence is at most ``max_incidence``, the
   laser ray reaches it first (Embree closest hit) and both stereo cameras see the hit
   point (Embree occlusion) - the filters of :class:`~.laser.LaserScanner`.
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
admissible scanner pose can see at all (excluded from the rate and reported apart), and
:func:`ring_occlusion` is the first estimate of the issue: straight lines from the tracker
to the scanner positions of each ring, against the casing mesh only.

Frames: poses and samples in the workpiece frame, the cell in the world frame; m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import SCAN, SURFACES, surface_code, surface_name
from casescan_scanner_sim.errors import CoverageEstimateError

#: Levels a design sample reaches (see the module docstring), in order.
LEVEL_NAMES = ('field', 'shadow', 'robot', 'tracker', 'covered')
FIELD, SHADOW, ROBOT, TRACKER, COVERED = range(5)


# ---------------------------------------------------------------------- ray casting
class RayScene:
    """Embree scene of one mesh (workpiece frame) with closest-hit and occlusion queries.

    :param mesh: triangle mesh with ``vertices (V, 3)`` and ``faces (F, 3)``, m.
    :raises CoverageEstimateError: on an empty mesh.
    """

    def __init__(self, mesh: Any) -> None:
        """Build the scene and commit its BVH."""
        v = np.ascontiguousarray(getattr(mesh, 'vertices', np.zeros((0, 3))), dtype=np.float32)
        f = np.ascontiguousarray(getattr(mesh, 'faces', np.zeros((0, 3))), dtype=np.int32)
        if v.ndim != 2 or len(f) == 0:
            raise CoverageEstimateError('the casing mesh is empty')
        self._scene = rtcore_scene.EmbreeScene()
        self._geom = TriangleMesh(self._scene, v, f)
        self._scene.run(np.zeros((1, 3), np.float32), np.array([[0, 0, 1.0]], np.float32))

    def first_hit(self, origins: np.ndarray, directions: np.ndarray, tmax: np.ndarray
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """Closest hit along each ray.

        :param origins: ``(N, 3)`` m.
        :param directions: ``(N, 3)`` unit directions.
        :param tmax: ``(N,)`` largest distance, m.
        :returns: ``(t (N,) with inf on a miss, geometric normal (N, 3) unnormalised)``.
        """
        if len(origins) == 0:
            return np.zeros(0), np.zeros((0, 3))
        res = self._scene.run(np.ascontiguousarray(origins, np.float32),
                              np.ascontiguousarray(directions, np.float32),
                              dists=np.ascontiguousarray(tmax, np.float32), output=1)
        t = np.where(res['geomID'] >= 0, res['tfar'].astype(float), np.inf)
        return t, res['Ng'].astype(float)

    def occluded(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Whether the segment ``starts[i] -> ends[i]`` hits the mesh.

        :param starts: ``(N, 3)`` m.
        :param ends: ``(N, 3)`` m.
        :returns: ``(N,)`` bool.
        """
        if len(starts) == 0:
            return np.zeros(0, dtype=bool)
        vec = np.ascontiguousarray(ends - starts, np.float32)
        occ = self._scene.run(np.ascontiguousarray(starts, np.float32), vec,
                              dists=1.0 - 1e-6, query='OCCLUDED')
        return np.asarray(occ) >= 0


# ---------------------------------------------------------------------- first estimate
@dataclass
class RingOcclusion:
    """Share of a ring's scanner positions hidden from the tracker by the casing itself.

    :param ring: ring index in the plan.
    :param surface: ``'outer'`` or ``'inner'``.
    :param scanner_height: z of the scanner path, m (workpiece frame).
    :param positions: scanner positions tested (along the scan moves, ``step`` apart).
    :param hidden: fraction of them whose straight line to the tracker hits the casing.
    """

    ring: int
    surface: str
    scanner_height: float
    positions: int
    hidden: float


def tracker_in_workpiece(layout: Any, yaw: float = 0.0) -> np.ndarray:
    """Tracker origin in the workpiece frame for a positioner yaw.

    :param layout: cell layout (``tracker``, ``world_from_workpiece``).
    :param yaw: positioner yaw, rad.
    :returns: ``(3,)`` m.
    """
    W = layout.world_from_workpiece(yaw)
    return (tf.invert_transform(W) @ np.r_[np.asarray(layout.tracker)[:3, 3], 1.0])[:3]


def ring_path_positions(plan: Any, ring: int, step: float = 0.01) -> np.ndarray:
    """Scanner positions along the scan moves of one ring, about ``step`` apart.

    :param plan: core scan plan.
    :param ring: ring index.
    :param step: spacing along the moves, m.
    :returns: ``(M, 3)`` positions, workpiece frame, m.
    """
    samples = scan_move_samples(plan, step=step)
    return samples.poses[samples.ring == ring, :3, 3]


def ring_occlusion(plan: Any, mesh: Any, tracker_position: Sequence[float],
                   step: float = 0.01, scene: Optional[RayScene] = None
                   ) -> List[RingOcclusion]:
    """First estimate: straight lines from a fixed tracker to each ring's scanner positions.

    The casing is fixed (the positioner does not turn), only the casing mesh blocks (no
    robot, no scanner body, no working volume).

    :param plan: core scan plan.
    :param mesh: casing mesh, workpiece frame.
    :param tracker_position: ``(3,)`` tracker (camera centre) in the workpiece frame, m.
    :param step: spacing of the tested positions along the scan moves, m.
    :param scene: prebuilt :class:`RayScene` of ``mesh`` (optional).
    :returns: one :class:`RingOcclusion` per ring, in plan order.
    """
    scene = scene or RayScene(mesh)
    eye = np.asarray(tracker_position, dtype=float).reshape(3)
    out = []
    samples = scan_move_samples(plan, step=step)
    for ring in plan.rings:
        P = samples.poses[samples.ring == ring.index, :3, 3]
        if len(P) == 0:
            continue
        hidden = scene.occluded(np.repeat(eye[None], len(P), axis=0), P)
        out.append(RingOcclusion(ring.index, ring.surface, float(ring.scanner_height),
                                 int(len(P)), float(hidden.mean())))
    return out


def occlusion_sweep(plan: Any, mesh: Any, layout: Any, distances: Sequence[float],
                    heights: Sequence[float], azimuths: Sequence[float],
                    step: float = 0.02) -> List[Tuple[float, float, float, List[float]]]:
    """:func:`ring_occlusion` for tracker placements around the casing (casing fixed).

    :param plan: core scan plan.
    :param mesh: casing mesh, workpiece frame.
    :param layout: cell layout (places the workpiece in the world).
    :param distances: horizontal tracker distances from the casing axis, m.
    :param heights: tracker heights above the floor (world z), m.
    :param azimuths: world azimuths of the tracker about the casing axis, rad.
    :param step: spacing of the tested positions, m.
    :returns: ``(distance, height, azimuth, [hidden fraction per ring])`` per placement.
    """
    scene = RayScene(mesh)
    W = layout.world_from_workpiece(0.0)
    axis = W[:3, 3]
    Winv = tf.invert_transform(W)
    rows = []
    for d in distances:
        for h in heights:
            for a in azimuths:
                eye_w = np.array([axis[0] + d * math.cos(a), axis[1] + d * math.sin(a), h, 1.0])
                eye = (Winv @ eye_w)[:3]
                occ = ring_occlusion(plan, mesh, eye, step, scene)
                rows.append((float(d), float(h), float(a), [o.hidden for o in occ]))
    return rows


# ---------------------------------------------------------------------- pose samples
@dataclass
class ScanSamples:
    """Scanner poses sampled along the scan moves of a plan.

    :param poses: ``(M, 4, 4)`` scanner poses, workpiece frame.
    :param yaw: ``(M,)`` positioner yaw, rad.
    :param pose_index: ``(M,)`` plan pose the move leads into.
    :param ring: ``(M,)`` ring index.
    :param surface: ``(M,)`` 0 outer, 1 inner.
    """

    poses: np.ndarray
    yaw: np.ndarray
    pose_index: np.ndarray
    ring: np.ndarray
    surface: np.ndarray

    def __len__(self) -> int:
        """Return the number of sampled poses."""
        return int(self.poses.shape[0])


def plan_yaw(plan: Any, layout: Any, mode: str = 'plan') -> np.ndarray:
    """Positioner yaw per plan pose for a positioner mode.

    :param plan: core scan plan.
    :param layout: cell layout.
    :param mode: ``'plan'`` (the plan's ``positioner_yaw``; ``'fixed'`` when it has none),
        ``'fixed'`` (``layout.yaw`` throughout) or ``'follow'``
        (:func:`~.cell.positioner_yaw_facing`).
    :returns: ``(N,)`` rad.
    :raises CoverageEstimateError: on an unknown mode.
    """
    from casescan_scanner_sim.core.cell import positioner_yaw_facing
    n = len(plan.kinds)
    given = getattr(plan, 'positioner_yaw', None)
    if mode == 'plan':
        if given is not None and len(given) == n:
            return np.asarray(given, dtype=float)
        mode = 'fixed'
    if mode == 'fixed':
        return np.full(n, float(layout.yaw))
    if mode == 'follow':
        T = np.array([tf.pose_matrix(p, q) for p, q in zip(plan.positions, plan.quaternions)])
        return positioner_yaw_facing(T, layout)
    raise CoverageEstimateError(f"positioner mode must be 'plan', 'fixed' or 'follow', got "
                                f'{mode!r}')


def scan_move_samples(plan: Any, yaw: Optional[np.ndarray] = None, step: float = 0.02
                      ) -> ScanSamples:
    """Sample the scan moves of a plan (triggered SCAN segments) every ``step``.

    Each move into pose ``i`` (from pose ``i - 1``) is sampled at both ends and inside,
    the orientation interpolated (slerp; scan moves keep it fixed), the yaw that of pose
    ``i`` (the positioner turns before the move, :mod:`.motion`).

    :param plan: core scan plan.
    :param yaw: ``(N,)`` positioner yaw per pose (default zeros).
    :param step: largest spacing along a move, m, > 0.
    :returns: :class:`ScanSamples`.
    :raises CoverageEstimateError: on a bad step.
    """
    if not (math.isfinite(step) and step > 0.0):
        raise CoverageEstimateError(f'step must be > 0 m, got {step}')
    from casescan_scanner_sim.core.motion import slerp
    pos = np.asarray(plan.positions, dtype=float)
    quat = np.asarray(plan.quaternions, dtype=float)
    kinds = np.asarray(plan.kinds).astype(int)
    trig = np.asarray(plan.trigger, dtype=bool)
    rings = np.asarray(getattr(plan, 'ring_index', np.zeros(len(kinds))), dtype=int)
    surf_of = {r.index: surface_code(r.surface) for r in getattr(plan, 'rings', [])}
    n = len(kinds)
    yaw = np.zeros(n) if yaw is None else np.asarray(yaw, dtype=float)
    poses, yaws, idx = [], [], []
    for i in range(1, n):
        if kinds[i] != SCAN or not trig[i]:
            continue
        length = float(np.linalg.norm(pos[i] - pos[i - 1]))
        k = max(1, int(math.ceil(length / step)))
        for s in np.linspace(0.0, 1.0, k + 1):
            T = tf.pose_matrix(pos[i - 1] + s * (pos[i] - pos[i - 1]),
                               slerp(quat[i - 1], quat[i], float(s)))
            poses.append(T)
            yaws.append(yaw[i])
            idx.append(i)
    if not poses:
        return ScanSamples(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0, int),
                           np.zeros(0, int), np.zeros(0, int))
    idx_a = np.asarray(idx)
    ring = rings[idx_a]
    return ScanSamples(np.asarray(poses), np.asarray(yaws), idx_a, ring,
                       np.array([surf_of.get(int(r), 0) for r in ring], dtype=int))


# ---------------------------------------------------------------------- cell masks
@dataclass
class CellMasks:
    """Robot and tracker state at each sampled pose.

    :param reachable: ``(M,)`` an IK solution exists.
    :param collision_free: ``(M,)`` no contact (False where unreachable).
    :param tracked: ``(M,)`` the tracker sees enough targets (False where unreachable).
    :param visible_targets: ``(M,)`` targets seen.
    :param reasons: per sample: '' or why it fails (IK reason, contact, tracker reason).
    :param joints: ``(M, 6)`` joints, rad (NaN where unreachable).
    """

    reachable: np.ndarray
    collision_free: np.ndarray
    tracked: np.ndarray
    visible_targets: np.ndarray
    reasons: List[str]
    joints: np.ndarray

    @property
    def robot_ok(self) -> np.ndarray:
        """``(M,)`` reachable and collision-free."""
        return self.reachable & self.collision_free

    @property
    def ok(self) -> np.ndarray:
        """``(M,)`` reachable, collision-free and tracked."""
        return self.robot_ok & self.tracked


def cell_masks(samples: ScanSamples, layout: Any, world: Any, tracker: Any, kin: Any,
               q_start: Optional[np.ndarray] = None, margin: float = 0.0,
               check_collision: bool = True) -> CellMasks:
    """Reach, collision and tracking at every sampled pose (IK continuous along the path).

    :param samples: poses along the scan moves.
    :param layout: cell layout.
    :param world: :class:`~.world.SimWorld` of the layout (robot, positioner, casing).
    :param tracker: :class:`~.tracker.TrackerModel`.
    :param kin: kinematics with ``inverse_nearest``.
    :param q_start: joints the IK starts from (default zeros), rad.
    :param margin: collision clearance, m (the executor's default is 0).
    :param check_collision: run the collision checks.
    :returns: :class:`CellMasks`.
    """
    from casescan_scanner_sim.core.executor import contact_bodies, tool0_in_base
    m = len(samples)
    reach = np.zeros(m, bool)
    free = np.zeros(m, bool)
    tracked = np.zeros(m, bool)
    nvis = np.zeros(m, int)
    reasons = [''] * m
    joints = np.full((m, 6), np.nan)
    q = np.zeros(6) if q_start is None else np.asarray(q_start, dtype=float)
    for k in range(m):
        res = kin.inverse_nearest(tool0_in_base(layout, samples.poses[k], samples.yaw[k]), q)
        if getattr(res, 'q', None) is None:
            reasons[k] = str(getattr(res, 'reason', '') or 'no IK solution')
            continue
        q = np.asarray(res.q, dtype=float)
        reach[k] = True
        joints[k] = q
        world.set_positioner_yaw(float(samples.yaw[k]))
        world.set_joints(q)
        contacts = world.check_collisions(margin) if check_collision else []
        free[k] = not contacts
        vis = tracker.visibility(world.scanner_pose(), world)
        tracked[k] = bool(vis.tracked)
        nvis[k] = vis.n_visible
        if contacts:
            reasons[k] = 'contact ' + contact_bodies(contacts[0])
        elif not vis.tracked:
            reasons[k] = vis.reason()
    return CellMasks(reach, free, tracked, nvis, reasons, joints)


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
            scene = RayScene(casing.mesh())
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
    :param max_incidence: largest incidence angle, rad (the laser's 70 deg).
    :param camera_baseline: stereo baseline along the scanner x axis, m (the laser's 0.2).
    :param field_margin: the field is shrunk by this much at its edges (at the standoff),
        m, to stand for the sparser rays there.
    :param hit_tolerance: a laser ray reaches a sample when its first hit is no more than
        this short of the sample, m.
    """

    def __init__(self, casing: Any, scanner: Any, mesh: Any = None, spacing: float = 0.001,
                 surfaces: Sequence[str] = SURFACES,
                 max_incidence: float = math.radians(70.0), camera_baseline: float = 0.2,
                 field_margin: float = 0.003, hit_tolerance: float = 0.001) -> None:
        """Sample the walls and build the ray scene."""
        if mesh is None:
            mesh = casing.mesh()
        self.casing = casing
        self.scanner = scanner
        self.scene = RayScene(mesh)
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
        z = p[:, 2]
        return ((z >= self.smin) & (z <= self.smax) & (np.abs(p[:, 0]) <= z * self.tan_u)
                & (np.abs(p[:, 1]) <= z * self.tan_v))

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
        start = hit + 2e-5 * n
        good = np.ones(len(sel), dtype=bool)
        for sgn in (-1.0, 1.0):
            cam = o + sgn * 0.5 * self.baseline * T_ws[:3, 0]
            good &= np.einsum('ij,ij->i', cam[None] - start, n) > 0.0
        for sgn in (-1.0, 1.0):
            cam = o + sgn * 0.5 * self.baseline * T_ws[:3, 0]
            g = np.flatnonzero(good)
            good[g] = ~self.scene.occluded(start[g], np.repeat(cam[None], len(g), axis=0))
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


def estimate_coverage(plan: Any, layout: Any, grid: SurfaceGrid, world: Any, tracker: Any,
                      kin: Any, *, yaw: Optional[np.ndarray] = None, step: float = 0.02,
                      masks: Optional[CellMasks] = None,
                      exclusion: Optional[Dict[str, np.ndarray]] = None) -> CoverageEstimate:
    """Estimate the coverage of a plan in the cell (see the module docstring).

    :param plan: core scan plan.
    :param layout: cell layout.
    :param grid: surface grid of the casing.
    :param world: ``SimWorld`` of the layout and casing.
    :param tracker: tracker model.
    :param kin: kinematics.
    :param yaw: positioner yaw per plan pose (default :func:`plan_yaw` ``'plan'``).
    :param step: spacing of the sampled poses along the scan moves, m.
    :param masks: precomputed masks for these samples (optional).
    :param exclusion: ``{surface: (S,) bool}`` of :func:`line_of_sight_exclusion`.
    :returns: :class:`CoverageEstimate`.
    """
    if yaw is None:
        yaw = plan_yaw(plan, layout, 'plan')
    samples = scan_move_samples(plan, yaw, step)
    if masks is None:
        masks = cell_masks(samples, layout, world, tracker, kin)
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
                    hit = o[reach] + d[reach] * t[reach][:, None] + 2e-5 * n[r2]
                    for axis in (t1, t2):
                        cams_ok = np.ones(len(r2), dtype=bool)
                        for sgn in (-1.0, 1.0):
                            cam = o[reach] + sgn * 0.5 * grid.baseline * axis[r2]
                            cams_ok &= np.einsum('ij,ij->i', cam - hit, n[r2]) > 0
                            g = np.flatnonzero(cams_ok)
                            cams_ok[g] = ~grid.scene.occluded(hit[g], cam[g])
                        seen[r2[cams_ok]] = True
        excl[todo[~seen]] = True
        out[surface] = excl
    return out
