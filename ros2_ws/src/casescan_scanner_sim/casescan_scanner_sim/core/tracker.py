"""Optical tracker model (C-Track class binocular camera) of the scan cell (ROS-free).

The tracker is a pair of cameras on a common bar. It measures the pose of the scanner from
the reflective targets on the scanner body, at 60 Hz, as long as enough targets are seen.

Frames. The tracker frame (``layout.tracker``, world pose of the tracker) follows the
optical convention: ``z`` is the viewing direction, ``x`` runs along the camera bar (the two
cameras sit at ``x = -baseline/2`` and ``x = +baseline/2``), ``y = z x x``. Target positions
and normals are given in the scanner frame (optical convention, ``docs/DEVELOPING.md``).

Working volume. A frustum in front of the tracker: a point ``p`` (tracker frame) is inside
when ``near <= p_z <= far``, ``|p_x| <= p_z tan(half_angle_h)`` and
``|p_y| <= p_z tan(half_angle_v)``.

A target is *visible* when it is inside the working volume, faces both cameras (its normal
within ``facing_limit`` of the line to each camera) and the lines of sight from both
cameras to it are free. Lines of sight are ray-tested from the target (offset
``target_offset`` along its normal, off the scanner body) to each camera; a ray that first
hits a tracker body (``tracker_bodies``) reached the camera, any other hit (robot, scanner
body itself, casing, positioner, floor) blocks it. All targets x 2 cameras are one batch.

Tracking is OK when at least ``min_targets`` targets are visible. The measured pose is the
true pose with Gaussian noise: ``sigma_position`` per axis (m) and a rotation vector with
``sigma_orientation`` per axis (rad), applied in the frame of the pose given.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.cell import CellLayout, TrackerView
from casescan_scanner_sim.core.robot_model import SCANNER_BODY_SIZE
from casescan_scanner_sim.errors import TrackerError


def default_targets() -> Tuple[np.ndarray, np.ndarray]:
    """Reflective targets on the scanner body, in the scanner frame.

    The body is the box of :data:`robot_model.SCANNER_BODY_SIZE` (``sx x sy x sz``, m)
    whose front face is centred on the optical origin: ``x in [-sx/2, sx/2]``,
    ``y in [-sy/2, sy/2]``, ``z in [-sz, 0]``. Twenty targets, as on a MetraSCAN-class
    scanner whose targets surround the body so that two faces or more face the tracker in
    any working posture:

    * four on each side face (``+y``, ``-y``), near the ends (``x = +-0.4 sx``) and near the
      front and back edges (``z = -0.2 sz``, ``-0.8 sz``): with an angled bracket the
      mount sits in the middle of one side face (the 90 deg bracket holds the ``-y`` face),
      and targets near the ends stay clear of the bracket and the flange (radius 0.10 m);
    * four on each end face (``+x``, ``-x``), a 2 x 2 grid at ``y = +-sy/4``,
      ``z = -0.25 sz``, ``-0.75 sz``;
    * four on the back face (``-z``) near its corners (``x = +-sx/3``, ``y = +-sy/3``).

    The front face (``z = 0``) carries the laser window and the cameras: no targets.

    :returns: ``(positions (20, 3) m, normals (20, 3) unit)``, scanner frame.
    """
    sx, sy, sz = (float(v) for v in SCANNER_BODY_SIZE)
    pts = []
    nrm = []
    for sgn in (1.0, -1.0):
        for x in (-0.4 * sx, 0.4 * sx):
            for z in (-0.2 * sz, -0.8 * sz):
                pts.append([x, sgn * sy / 2.0, z])
                nrm.append([0.0, sgn, 0.0])
    for sgn in (1.0, -1.0):
        for y in (-sy / 4.0, sy / 4.0):
            for z in (-0.25 * sz, -0.75 * sz):
                pts.append([sgn * sx / 2.0, y, z])
                nrm.append([sgn, 0.0, 0.0])
    for x in (-sx / 3.0, sx / 3.0):
        for y in (-sy / 3.0, sy / 3.0):
            pts.append([x, y, -sz])
            nrm.append([0.0, 0.0, -1.0])
    return np.array(pts, dtype=float), np.array(nrm, dtype=float)


@dataclass
class TrackerVisibility:
    """Result of a visibility test of the scanner's targets from the tracker.

    :param visible: ``(T,)`` bool, target visible.
    :param in_volume: ``(T,)`` bool, target inside the working volume.
    :param facing: ``(T,)`` bool, target faces both cameras.
    :param line_of_sight: ``(T,)`` bool, both lines of sight free (only tested for targets
        in the volume and facing; False elsewhere).
    :param blockers: names of the bodies that blocked lines of sight (sorted, unique).
    :param targets_world: ``(T, 3)`` target positions in the world frame, m.
    :param tracked: at least ``min_targets`` targets visible.
    """

    visible: np.ndarray
    in_volume: np.ndarray
    facing: np.ndarray
    line_of_sight: np.ndarray
    blockers: Tuple[str, ...]
    targets_world: np.ndarray
    tracked: bool

    @property
    def n_visible(self) -> int:
        """Number of visible targets."""
        return int(np.count_nonzero(self.visible))

    def reason(self) -> str:
        """Why tracking is lost, in words ('' when tracked)."""
        if self.tracked:
            return ''
        n = len(self.visible)
        parts = [f'{self.n_visible} of {n} targets visible']
        out = n - int(np.count_nonzero(self.in_volume))
        if out:
            parts.append(f'{out} outside the working volume')
        away = int(np.count_nonzero(self.in_volume & ~self.facing))
        if away:
            parts.append(f'{away} facing away')
        hidden = int(np.count_nonzero(self.in_volume & self.facing & ~self.line_of_sight))
        if hidden:
            parts.append(f'{hidden} hidden' + (f' by {", ".join(self.blockers)}'
                                               if self.blockers else ''))
        return ', '.join(parts)


#: Working volume and tracking rule of the default cell (defined in the cell description).
_VIEW = TrackerView()


@dataclass
class TrackerModel:
    """C-Track class binocular optical tracker.

    Volume, baseline and ``min_targets`` default to the default cell's; a cell's own come
    with :meth:`from_cell`.

    :param pose: world pose of the tracker frame, ``(4, 4)`` (normally ``layout.tracker``).
    :param near: nearest distance of the working volume along the viewing axis, m.
    :param far: farthest distance, m.
    :param half_angle_h: horizontal half-angle (about the tracker's y axis), rad.
    :param half_angle_v: vertical half-angle (about the tracker's x axis), rad.
    :param baseline: distance between the two cameras along the tracker's x axis, m.
    :param target_positions: ``(T, 3)`` targets in the scanner frame, m (default
        :func:`default_targets`).
    :param target_normals: ``(T, 3)`` outward unit normals of the targets, scanner frame.
    :param facing_limit: largest angle between a target's normal and the line to a
        camera, rad.
    :param min_targets: visible targets needed for tracking.
    :param rate: measurement rate, Hz.
    :param sigma_position: position noise of the measured pose, 1 sigma per axis, m.
    :param sigma_orientation: orientation noise, 1 sigma per rotation-vector axis, rad.
    :param target_offset: start of the line-of-sight rays off the target along its
        normal, m (keeps the scanner body's own surface out of the test).
    :param tracker_bodies: body names that belong to the tracker; a ray that hits one of
        them first has reached the camera.
    :raises TrackerError: on inconsistent parameters.
    """

    pose: np.ndarray
    near: float = _VIEW.near
    far: float = _VIEW.far
    half_angle_h: float = _VIEW.half_angle_h
    half_angle_v: float = _VIEW.half_angle_v
    baseline: float = _VIEW.baseline
    target_positions: Optional[np.ndarray] = None
    target_normals: Optional[np.ndarray] = None
    facing_limit: float = math.radians(70.0)
    min_targets: int = _VIEW.min_targets
    rate: float = 60.0
    sigma_position: float = 3.0e-5
    sigma_orientation: float = 5.0e-6
    target_offset: float = 0.003
    tracker_bodies: Sequence[str] = field(default_factory=lambda: ('tracker',))

    @classmethod
    def from_cell(cls, layout: CellLayout, **kwargs: Any) -> 'TrackerModel':
        """Build the tracker of a cell: its pose, working volume, baseline and ``min_targets``.

        :param layout: the cell description.
        :param kwargs: the other fields (noise, targets, facing limit).
        :returns: the model.
        :raises TrackerError: on inconsistent parameters.
        """
        v = layout.tracker_view
        return cls(layout.tracker, near=v.near, far=v.far, half_angle_h=v.half_angle_h,
                   half_angle_v=v.half_angle_v, baseline=v.baseline,
                   min_targets=v.min_targets, **kwargs)

    def __post_init__(self) -> None:
        """Validate the parameters and precompute the camera positions."""
        T = np.asarray(self.pose, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise TrackerError(f'tracker pose must be a finite (4, 4) transform, got {T.shape}')
        self.pose = T
        if self.target_positions is None or self.target_normals is None:
            self.target_positions, self.target_normals = default_targets()
        pts = np.asarray(self.target_positions, dtype=float)
        nrm = np.asarray(self.target_normals, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or nrm.shape != pts.shape or len(pts) == 0:
            raise TrackerError(f'targets need matching shapes (T, 3), got {pts.shape} and '
                               f'{nrm.shape}')
        lengths = np.linalg.norm(nrm, axis=1)
        if np.any(lengths < 1e-9) or not np.all(np.isfinite(pts)):
            raise TrackerError('target normals must be non-zero and positions finite')
        self.target_positions = pts
        self.target_normals = nrm / lengths[:, None]
        checks = [
            (0.0 < self.near < self.far, f'need 0 < near < far, got {self.near}, {self.far} m'),
            (0.0 < self.half_angle_h < math.pi / 2,
             f'half_angle_h must be in (0, pi/2) rad, got {self.half_angle_h}'),
            (0.0 < self.half_angle_v < math.pi / 2,
             f'half_angle_v must be in (0, pi/2) rad, got {self.half_angle_v}'),
            (self.baseline >= 0.0, f'baseline must be >= 0 m, got {self.baseline}'),
            (0.0 < self.facing_limit <= math.pi / 2,
             f'facing_limit must be in (0, pi/2] rad, got {self.facing_limit}'),
            (1 <= int(self.min_targets) <= len(pts),
             f'min_targets must be in 1..{len(pts)}, got {self.min_targets}'),
            (self.rate > 0.0, f'rate must be > 0 Hz, got {self.rate}'),
            (self.sigma_position >= 0.0 and self.sigma_orientation >= 0.0,
             'noise sigmas must be >= 0'),
            (self.target_offset >= 0.0, f'target_offset must be >= 0 m, got '
                                        f'{self.target_offset}'),
        ]
        for ok, message in checks:
            if not ok:
                raise TrackerError(message)
        self._tan_h = math.tan(self.half_angle_h)
        self._tan_v = math.tan(self.half_angle_v)
        self._cos_facing = math.cos(self.facing_limit)
        self._tracker_inv = tf.invert_transform(T)
        cams_t = np.array([[-0.5 * self.baseline, 0.0, 0.0], [0.5 * self.baseline, 0.0, 0.0]])
        #: ``(2, 3)`` camera centres in the world frame, m.
        self.cameras_world = cams_t @ T[:3, :3].T + T[:3, 3]

    @property
    def n_targets(self) -> int:
        """Number of targets on the scanner."""
        return int(self.target_positions.shape[0])

    def in_volume(self, points_world: np.ndarray) -> np.ndarray:
        """Whether world points lie inside the working volume.

        :param points_world: ``(N, 3)`` points, world frame, m.
        :returns: ``(N,)`` bool.
        """
        p = np.asarray(points_world, dtype=float) @ self._tracker_inv[:3, :3].T \
            + self._tracker_inv[:3, 3]
        z = p[:, 2]
        return ((z >= self.near) & (z <= self.far) & (np.abs(p[:, 0]) <= z * self._tan_h)
                & (np.abs(p[:, 1]) <= z * self._tan_v))

    def visibility(self, T_world_scanner: np.ndarray, world: Any) -> TrackerVisibility:
        """Test which targets the tracker sees with the scanner at a given world pose.

        :param T_world_scanner: ``(4, 4)`` scanner pose in the world frame.
        :param world: object with ``ray_test(starts (N, 3), ends (N, 3)) ->
            (hit (N,) bool, names (N,))`` in the world frame (e.g. ``SimWorld`` with the
            robot already at the joints of this pose).
        :returns: the :class:`TrackerVisibility`.
        """
        T = np.asarray(T_world_scanner, dtype=float)
        pts, nrm, inside, facing = self.geometry_many(T[None])
        los, blockers = self.line_of_sight(pts[0], nrm[0], inside[0] & facing[0], world)
        visible = inside[0] & facing[0] & los
        return TrackerVisibility(visible, inside[0], facing[0], los, blockers, pts[0],
                                 int(np.count_nonzero(visible)) >= int(self.min_targets))

    def geometry_many(self, T_world_scanner: np.ndarray) -> Tuple[np.ndarray, ...]:
        """Target positions, normals, working-volume and facing tests for many poses.

        Everything of the visibility test except the lines of sight, vectorised over ``K``
        scanner poses (no world needed).

        :param T_world_scanner: ``(K, 4, 4)`` scanner poses in the world frame.
        :returns: ``(points (K, T, 3), normals (K, T, 3), in_volume (K, T),
            facing (K, T))``, world frame.
        """
        T = np.asarray(T_world_scanner, dtype=float).reshape(-1, 4, 4)
        R = T[:, :3, :3]
        pts = np.einsum('kij,tj->kti', R, self.target_positions) + T[:, None, :3, 3]
        nrm = np.einsum('kij,tj->kti', R, self.target_normals)
        k, n = pts.shape[:2]
        inside = self.in_volume(pts.reshape(-1, 3)).reshape(k, n)
        to_cam = self.cameras_world[None, None, :, :] - pts[:, :, None, :]    # (K, T, 2, 3)
        dist = np.linalg.norm(to_cam, axis=3)
        cos = np.einsum('ktcj,ktj->ktc', to_cam, nrm) / np.maximum(dist, 1e-12)
        facing = np.all(cos >= self._cos_facing, axis=2)
        return pts, nrm, inside, facing

    def line_of_sight(self, points: np.ndarray, normals: np.ndarray, test: np.ndarray,
                      world: Any) -> Tuple[np.ndarray, Tuple[str, ...]]:
        """Lines of sight from targets to both cameras, in the world's current state.

        :param points: ``(T, 3)`` target positions, world frame, m.
        :param normals: ``(T, 3)`` target normals, world frame.
        :param test: ``(T,)`` bool, targets to test (the others get False).
        :param world: object with ``ray_test`` (see :meth:`visibility`).
        :returns: ``(los (T,) bool, blockers)``: both lines free, names of blocking bodies.
        """
        los = np.zeros(len(points), dtype=bool)
        blockers: set = set()
        idx = np.nonzero(test)[0]
        if idx.size:
            starts = np.repeat(points[idx] + self.target_offset * normals[idx], 2, axis=0)
            ends = self.cameras_world[np.tile([0, 1], idx.size)]
            hit, names = world.ray_test(starts, ends)
            hit = np.asarray(hit, dtype=bool)
            names = list(names)
            blocked = np.zeros(hit.shape[0], dtype=bool)
            for k in np.nonzero(hit)[0]:
                name = str(names[k])
                if not self._is_tracker(name):
                    blocked[k] = True
                    blockers.add(name)
            los[idx] = ~blocked.reshape(-1, 2).any(axis=1)
        return los, tuple(sorted(blockers))

    def _is_tracker(self, name: str) -> bool:
        """Whether a hit body name belongs to the tracker."""
        return any(name == b or name.startswith(b + '/') or name.startswith(b + '.')
                   for b in self.tracker_bodies)

    def measure(self, T_true: np.ndarray, rng: np.random.Generator,
                noise: bool = True) -> np.ndarray:
        """Measured pose: the true pose with the tracker's Gaussian noise.

        :param T_true: ``(4, 4)`` true scanner pose (any frame; the noise is applied in it).
        :param rng: random generator.
        :param noise: when False the true pose is returned (copied).
        :returns: ``(4, 4)`` measured pose, same frame.
        """
        out = np.array(T_true, dtype=float, copy=True)
        if not noise:
            return out
        out[:3, 3] += rng.normal(0.0, self.sigma_position, 3)
        rotvec = rng.normal(0.0, self.sigma_orientation, 3)
        angle = float(np.linalg.norm(rotvec))
        if angle > 0.0:
            dq = tf.quat_from_axis_angle(rotvec / angle, angle)
            out[:3, :3] = tf.matrix_from_quat(dq) @ out[:3, :3]
        return out

    def measure_many(self, T_true: np.ndarray, rng: np.random.Generator,
                     noise: bool = True) -> np.ndarray:
        """Vectorised :meth:`measure` of ``K`` poses (the same noise model).

        :param T_true: ``(K, 4, 4)`` true scanner poses (any one frame).
        :param rng: random generator (consumed as ``normal((K, 3))`` twice).
        :param noise: when False the true poses are returned (copied).
        :returns: ``(K, 4, 4)`` measured poses.
        """
        out = np.array(T_true, dtype=float, copy=True).reshape(-1, 4, 4)
        if not noise or out.shape[0] == 0:
            return out
        k = out.shape[0]
        out[:, :3, 3] += rng.normal(0.0, self.sigma_position, (k, 3))
        rotvec = rng.normal(0.0, self.sigma_orientation, (k, 3))
        angle = np.linalg.norm(rotvec, axis=1)
        turn = angle > 0.0
        if np.any(turn):
            dq = tf.quat_from_axis_angle(rotvec[turn] / angle[turn, None], angle[turn])
            out[turn, :3, :3] = tf.matrix_from_quat(dq) @ out[turn, :3, :3]
        return out
