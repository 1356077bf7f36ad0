"""Scanner poses sampled along the motions of a scan plan, with the positioner yaw (ROS-free).

The cell checks (:mod:`.cell_check`), the coverage estimate (:mod:`.coverage_estimate`),
the tracker-occlusion estimate (:mod:`.occlusion`) and the method ``'optimized'``
(:mod:`.optimize`) test a plan at poses sampled along its moves:

* :func:`scan_move_samples`: the triggered scan moves only, both ends included (what the
  laser measures from);
* :func:`motion_samples`: every motion of the program, scan and transit moves and the
  positioner turns (what the robot and the tracker must manage);
* :func:`plan_yaw`: the positioner yaw per plan pose for a positioner mode.

Positions and orientations are interpolated as the robot program moves (position linear,
orientation slerp, :mod:`.motion`). Frames: poses in the workpiece frame, yaw about the
workpiece axis; m, rad.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Tuple

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import SCAN, surface_code
from casescan_scanner_sim.core.motion import slerp
from casescan_scanner_sim.errors import CoverageEstimateError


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
        (:func:`~casescan_planner.core.cell.positioner_yaw_facing`).
    :returns: ``(N,)`` rad.
    :raises CoverageEstimateError: on an unknown mode.
    """
    from casescan_planner.core.cell import positioner_yaw_facing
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


def motion_samples(plan: Any, yaw: np.ndarray, step: float = 0.03,
                   yaw_step: float = math.radians(5.0)) -> Tuple[ScanSamples, np.ndarray]:
    """Poses along every motion of a plan: scan and transit moves and positioner turns.

    :param plan: core scan plan.
    :param yaw: ``(N,)`` positioner yaw per pose, rad.
    :param step: spacing along linear moves, m.
    :param yaw_step: spacing of positioner turns, rad.
    :returns: ``(samples, is_scan)`` with ``is_scan`` True for samples of triggered scan
        moves (where tracking is required).
    """
    pos = np.asarray(plan.positions, float)
    quat = np.asarray(plan.quaternions, float)
    kinds = np.asarray(plan.kinds).astype(int)
    trig = np.asarray(plan.trigger, bool)
    rings = np.asarray(plan.ring_index, int)
    surf = {r.index: surface_code(r.surface) for r in plan.rings}
    poses, yaws, idx, scan = [], [], [], []
    poses.append(tf.pose_matrix(pos[0], quat[0]))
    yaws.append(yaw[0])
    idx.append(0)
    scan.append(False)
    for i in range(1, len(kinds)):
        if abs(yaw[i] - yaw[i - 1]) > 1e-12:
            k = max(1, int(math.ceil(abs(yaw[i] - yaw[i - 1]) / yaw_step)))
            T = tf.pose_matrix(pos[i - 1], quat[i - 1])
            for s in np.linspace(0.0, 1.0, k + 1)[1:]:
                poses.append(T)
                yaws.append(yaw[i - 1] + s * (yaw[i] - yaw[i - 1]))
                idx.append(i)
                scan.append(False)
        length = float(np.linalg.norm(pos[i] - pos[i - 1]))
        angle = float(tf.quat_angle_between(quat[i - 1], quat[i]))
        k = max(1, int(math.ceil(length / step)), int(math.ceil(angle / yaw_step)))
        is_scan = kinds[i] == SCAN and trig[i]
        for s in np.linspace(0.0, 1.0, k + 1)[1:]:
            poses.append(tf.pose_matrix(pos[i - 1] + s * (pos[i] - pos[i - 1]),
                                        slerp(quat[i - 1], quat[i], float(s))))
            yaws.append(yaw[i])
            idx.append(i)
            scan.append(bool(is_scan))
    idx_a = np.asarray(idx)
    ring = rings[idx_a]
    return (ScanSamples(np.asarray(poses), np.asarray(yaws), idx_a, ring,
                        np.array([surf.get(int(r), 0) for r in ring])),
            np.asarray(scan, dtype=bool))
