"""Joint speeds of the robot following a timed program, against the joint speed limits (ROS-free).

The executor (:mod:`.executor`) checks the speeds between consecutive frames of a run;
:func:`check_joint_speeds` samples a whole :class:`~.motion.MotionProgram` with a caller's
inverse kinematics. Both report :class:`JointSpeedViolation` rows made by
:func:`speed_violations`. Joints in rad, speeds in rad/s, times in s.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core.motion import MotionProgram, MotionSample


@dataclass
class JointSpeedViolation:
    """A joint faster than its limit between two samples.

    :param t: program time of the later sample, s.
    :param pose_index: plan pose being moved to.
    :param joint: joint index 0..5.
    :param speed: joint speed, rad/s.
    :param limit: speed limit, rad/s.
    """

    t: float
    pose_index: int
    joint: int
    speed: float
    limit: float


def speed_violations(speed: np.ndarray, limits: Sequence[float], t: Sequence[float],
                     pose_index: Sequence[int]) -> List[JointSpeedViolation]:
    """Rows of the joints faster than their limits.

    :param speed: ``(K, 6)`` joint speeds of ``K`` samples, rad/s.
    :param limits: ``(6,)`` speed limits, rad/s.
    :param t: ``(K,)`` program time of each sample, s.
    :param pose_index: ``(K,)`` plan pose each sample moves to.
    :returns: one :class:`JointSpeedViolation` per (sample, joint) above its limit, in
        sample order.
    """
    lim = np.asarray(limits, dtype=float)
    return [JointSpeedViolation(float(t[k]), int(pose_index[k]), int(j), float(speed[k, j]),
                                float(lim[j]))
            for k, j in zip(*np.nonzero(np.asarray(speed) > lim[None]))]


def check_joint_speeds(program: MotionProgram,
                       joints_of: Callable[[MotionSample, Optional[np.ndarray]],
                                           Optional[np.ndarray]],
                       limits: Sequence[float], frame_rate: float = 60.0
                       ) -> Tuple[List[JointSpeedViolation], np.ndarray, List[float]]:
    """Sample the program and check the joint speeds of the robot following it.

    :param program: the timed program.
    :param joints_of: ``joints_of(sample, q_prev) -> q (6,) | None``: the inverse kinematics
        (continuous with ``q_prev``); None where there is no solution.
    :param limits: joint speed limits ``(6,)``, rad/s.
    :param frame_rate: sampling rate, Hz.
    :returns: ``(violations, max_speed, no_solution)``: a list of
        :class:`JointSpeedViolation`, the maximum speed per joint ``(6,)`` rad/s and the
        list of sample times without an IK solution.
    """
    violations: List[JointSpeedViolation] = []
    max_speed = np.zeros(6)
    no_solution: List[float] = []
    q_prev: Optional[np.ndarray] = None
    t_prev = 0.0
    for t in program.times(frame_rate):
        sample = program.sample(t)
        q = joints_of(sample, q_prev)
        if q is None:
            no_solution.append(float(t))
            continue
        if q_prev is not None and t > t_prev:
            speed = np.abs(q - q_prev) / (t - t_prev)
            max_speed = np.maximum(max_speed, speed)
            violations += speed_violations(speed[None], limits, [float(t)],
                                           [sample.pose_index])
        q_prev, t_prev = q, t
    return violations, max_speed, no_solution
