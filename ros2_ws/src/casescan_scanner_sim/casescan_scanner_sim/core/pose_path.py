"""The simulator's bare scanner path: the fields of a scan plan that the robot program reads.

The executor (:mod:`.executor`) runs the plan it was given minus the poses it skips, with
transits around the casing (``arc``) in their place; that executed path, and paths
converted from messages field by field, are :class:`PosePath` objects. A
:class:`~.motion.MotionProgram` times either a :class:`PosePath` or a core
``casescan_planner.core.plan.ScanPlan`` (the same fields).

Frames: workpiece frame; m, rad, s.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from casescan_planner.core.kinds import SCAN


@dataclass
class PosePath:
    """A bare scanner path with the fields of a core scan plan that the simulator reads.

    Used for the executor's executed path and for plans that do not come from the planner
    core (``scan_path`` PoseArray messages, messages converted field by field).

    :param positions: ``(N, 3)`` m, workpiece frame.
    :param quaternions: ``(N, 4)`` (x, y, z, w).
    :param kinds: ``(N,)`` uint8 :class:`SegmentKind` of the motion into each pose.
    :param trigger: ``(N,)`` bool, trigger high during the motion into each pose.
    :param ring_index: ``(N,)`` ring of each pose.
    :param positioner_yaw: ``(N,)`` rad or None (the positioner does not move).
    :param speed: scan speed, m/s.
    :param adjust_time: duration of a posture adjustment, s.
    :param arc: ``(N,)`` rad or None: turn about the workpiece z axis of the motion into each
        pose (transits around the casing).
    """

    positions: np.ndarray
    quaternions: np.ndarray
    kinds: np.ndarray
    trigger: np.ndarray
    ring_index: np.ndarray
    positioner_yaw: Optional[np.ndarray] = None
    speed: float = 0.04
    adjust_time: float = 0.5
    arc: Optional[np.ndarray] = None

    @classmethod
    def scan_moves(cls, positions: np.ndarray, quaternions: np.ndarray, speed: float = 0.04,
                   adjust_time: float = 0.5) -> 'PosePath':
        """Path in which every move is a scan move (trigger high), one ring.

        :param positions: ``(N, 3)`` m.
        :param quaternions: ``(N, 4)`` (x, y, z, w).
        :param speed: scan speed, m/s.
        :param adjust_time: posture adjustment time, s (unused: no adjustments).
        :returns: the path (segment 0, the move into pose 0, is a scan move too).
        """
        pos = np.asarray(positions, dtype=float).reshape(-1, 3)
        n = pos.shape[0]
        return cls(pos, np.asarray(quaternions, dtype=float).reshape(-1, 4),
                   np.full(n, SCAN, dtype=np.uint8), np.ones(n, dtype=bool),
                   np.zeros(n, dtype=np.int64), None, float(speed), float(adjust_time))
