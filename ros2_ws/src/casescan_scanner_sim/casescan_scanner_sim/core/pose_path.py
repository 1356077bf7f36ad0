"""The simulator's bare scanner path: the fields of a scan plan that the robot program reads.

The executor (:mod:`.executor`) runs the plan it was given (a
``casescan_planner.core.plan.ScanPlan``, the one plan type) minus the poses it skips, with
transits around the casing (``arc``) in their place; that executed path is a
:class:`PosePath`. A :class:`~.motion.MotionProgram` times either (the same fields).

Frames: workpiece frame; m, rad, s.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass
class PosePath:
    """The path the robot runs: the fields of a scan plan that the program reads, plus arcs.

    Not a plan type of its own: plans come in as ``ScanPlan`` (decoded from messages by
    ``casescan_planner.conversions.plan_from_msg``); the executor derives this path from one.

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
