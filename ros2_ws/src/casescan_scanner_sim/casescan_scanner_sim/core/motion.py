"""Timing of the robot program that executes a scan plan (ROS-free).

A scan plan is a list of scanner poses in the workpiece frame; segment ``i`` is the motion
*into* pose ``i`` (``kinds[i]`` says which kind of motion, ``trigger[i]`` whether the scanner
trigger output is high during it). :class:`MotionProgram` turns the plan into a timed list of
:class:`Segment` objects, as the robot controller would run them:

* ``SCAN``: linear move at the plan's speed ``v`` with the acceleration limit ``a``
  (trapezoidal velocity profile; triangular when the move is shorter than ``v**2 / a``),
  duration ``L / v + v / a``.
* ``ADJUST``: posture adjustment in place, duration ``adjust_time`` of the plan, the
  orientation interpolated by slerp with a smooth (zero end velocity) profile
  ``s = 3 u**2 - 2 u**3``.
* ``RISE``, ``APPROACH``, ``RETREAT``: linear transit moves at ``transit_speed`` with the
  same acceleration limit.
* Turntable indexing: when the plan's ``positioner_yaw`` changes between two poses and the
  motion into the later pose is an ``ADJUST``, ``RISE`` or ``APPROACH``, the turntable turns
  *during* that motion (coordinated motion: the yaw follows its own trapezoidal profile at
  ``positioner_speed`` / ``positioner_accel`` from the start of the segment, which is
  stretched when the turn needs longer). The turntable never turns during a scan move.
* ``POSITIONER`` (program-internal, not a plan kind): a yaw change in front of a ``SCAN``
  or ``RETREAT`` motion gets a segment of its own, before it, in which only the positioner
  turns; the scanner stays at rest in the workpiece frame and the trigger is low.
* A transit (``RISE``, ``APPROACH``) during which the table turns runs straight in the
  table's base frame: in the workpiece frame it is an arc of minus the turn (below).
* Arcs: a plan may carry ``arc`` (``(N,)`` rad, optional): the motion into pose ``i``
  then also turns about the workpiece z axis by ``arc[i]`` (a transit around the casing,
  used by the executor to skip unreachable poses); position and orientation are
  interpolated in the frame turning with the arc.

Every linear segment also interpolates the orientation (slerp, same path parameter); when
the rotation needs longer than the translation at ``rotation_speed`` / ``rotation_accel``,
the rotation profile sets the duration.

Times are in s, lengths in m, angles in rad. Poses are homogeneous ``(4, 4)`` transforms of
the scanner frame in the workpiece frame.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, List, Optional

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.cell import CellLayout, TurntableAxis
from casescan_planner.core.kinds import ADJUST, APPROACH, KIND_NAMES as PLAN_KIND_NAMES
from casescan_planner.core.kinds import RISE, SCAN, SegmentKind
from casescan_scanner_sim.errors import MotionError

#: Program-internal segment kind, after the plan's (:class:`SegmentKind`): the positioner
#: turns, the scanner rests in the workpiece frame.
KIND_POSITIONER = max(SegmentKind) + 1

#: Name of every segment kind of a program: the plan's kinds and :data:`KIND_POSITIONER`.
KIND_NAMES = {**PLAN_KIND_NAMES, KIND_POSITIONER: 'positioner'}

#: Default acceleration limit of linear moves, m/s^2 (paper section 4.2).
DEFAULT_ACCEL = 0.5
#: Default speed of rises, approaches and retreats, m/s.
DEFAULT_TRANSIT_SPEED = 0.25
#: Default rotation speed limit of the scanner orientation in linear moves, rad/s.
DEFAULT_ROTATION_SPEED = 0.5
#: Default rotation acceleration limit, rad/s^2.
DEFAULT_ROTATION_ACCEL = 1.0
#: Default positioner yaw speed, rad/s, and acceleration, rad/s^2: the default cell's
#: turntable (:class:`casescan_planner.core.cell.TurntableAxis`).
DEFAULT_POSITIONER_SPEED = TurntableAxis().speed
DEFAULT_POSITIONER_ACCEL = TurntableAxis().accel


def trapezoid_duration(length: float, speed: float, accel: float) -> float:
    """Duration of a rest-to-rest move with a trapezoidal velocity profile.

    :param length: distance (m, or rad for rotations), >= 0.
    :param speed: cruise speed limit (m/s or rad/s), > 0.
    :param accel: acceleration limit (m/s^2 or rad/s^2), > 0; ``inf`` for a rectangular
        profile.
    :returns: duration, s: ``L / v + v / a`` when the cruise speed is reached, else
        ``2 sqrt(L / a)`` (triangular profile).
    """
    if length <= 0.0:
        return 0.0
    if not math.isfinite(accel):
        return length / speed
    if length >= speed * speed / accel:
        return length / speed + speed / accel
    return 2.0 * math.sqrt(length / accel)


def trapezoid_position(t: float, length: float, speed: float, accel: float) -> float:
    """Distance covered at time ``t`` by the profile of :func:`trapezoid_duration`.

    :param t: time since the start of the move, s (clamped to the move).
    :param length: distance of the move (m or rad).
    :param speed: cruise speed limit.
    :param accel: acceleration limit (``inf`` allowed).
    :returns: distance covered, in ``[0, length]``.
    """
    return float(trapezoid_positions(np.array([t], dtype=float), length, speed, accel)[0])


def trapezoid_positions(t: np.ndarray, length: float, speed: float,
                        accel: float) -> np.ndarray:
    """Vectorised :func:`trapezoid_position`: distance covered at times ``t`` ``(K,)``.

    :param t: times since the start of the move, s (clamped to the move).
    :param length: distance of the move (m or rad).
    :param speed: cruise speed limit.
    :param accel: acceleration limit (``inf`` allowed).
    :returns: ``(K,)`` distances in ``[0, length]``.
    """
    t = np.asarray(t, dtype=float)
    total = trapezoid_duration(length, speed, accel)
    if total <= 0.0:
        return np.full(t.shape, float(length))
    t = np.clip(t, 0.0, total)
    if not math.isfinite(accel):
        return length * t / total
    if length >= speed * speed / accel:
        t_ramp = speed / accel
        peak = speed
    else:
        t_ramp = 0.5 * total
        peak = accel * t_ramp
    rest = total - t
    return np.where(t <= t_ramp, 0.5 * accel * t * t,
                    np.where(t <= total - t_ramp,
                             0.5 * accel * t_ramp * t_ramp + peak * (t - t_ramp),
                             length - 0.5 * accel * rest * rest))


def slerp_many(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation at many path parameters, shortest arc.

    :param q0: start orientation (x, y, z, w), ``(4,)``.
    :param q1: end orientation, ``(4,)``.
    :param s: ``(K,)`` path parameters in ``[0, 1]``.
    :returns: ``(K, 4)`` unit quaternions.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1 = -q1
        d = -d
    s = np.asarray(s, dtype=float)[:, None]
    if d > 1.0 - 1e-12:
        out = q0 + s * (q1 - q0)
    else:
        theta = math.acos(min(1.0, d))
        out = (np.sin((1.0 - s) * theta) * q0 + np.sin(s * theta) * q1) / math.sin(theta)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), shortest arc.

    :param q0: start orientation, ``(4,)``.
    :param q1: end orientation, ``(4,)``.
    :param s: path parameter in ``[0, 1]``.
    :returns: interpolated unit quaternion ``(4,)``.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if float(np.dot(q0, q1)) < 0.0:
        q1 = -q1
    rel = tf.quat_multiply(tf.quat_conjugate(q0), q1)
    axis, angle = tf.axis_angle_from_quat(rel)
    if angle < 1e-12:
        return q0 / np.linalg.norm(q0)
    step = tf.quat_from_axis_angle(axis, s * angle)
    out = tf.quat_multiply(q0, step)
    return out / np.linalg.norm(out)


@dataclass(frozen=True)
class Segment:
    """One timed motion of the robot program.

    :param index: position in the program's segment list.
    :param pose_index: plan pose this segment moves into.
    :param kind: a :class:`SegmentKind` or :data:`KIND_POSITIONER`.
    :param trigger: plan trigger flag during the segment (the robot's scan output).
    :param t_start: start time since the program start, s.
    :param t_end: end time, s.
    :param p0: start position, ``(3,)`` m, workpiece frame.
    :param p1: end position, ``(3,)`` m, workpiece frame.
    :param q0: start orientation (x, y, z, w), workpiece frame.
    :param q1: end orientation (x, y, z, w).
    :param yaw0: positioner yaw at the start, rad.
    :param yaw1: positioner yaw at the end, rad.
    :param length: translation length, m.
    :param angle: rotation angle of the scanner orientation, rad.
    :param path_start: path length of the plan covered before this segment, m.
    :param profile: ``'trapezoid'`` or ``'smooth'`` (posture adjustments).
    :param profile_length: length of the governing profile (m or rad).
    :param profile_speed: cruise speed of the governing profile.
    :param profile_accel: acceleration of the governing profile.
    :param yaw_time: > 0: the yaw follows its own trapezoidal profile of this duration from
        ``t_start`` (turntable indexing during a transit or adjustment); 0: the yaw follows
        the path parameter.
    :param yaw_speed: speed limit of that yaw profile, rad/s.
    :param yaw_accel: acceleration limit of that yaw profile, rad/s^2.
    :param arc: turn about the workpiece z axis during the segment, rad (0: straight).
    """

    index: int
    pose_index: int
    kind: int
    trigger: bool
    t_start: float
    t_end: float
    p0: np.ndarray
    p1: np.ndarray
    q0: np.ndarray
    q1: np.ndarray
    yaw0: float
    yaw1: float
    length: float
    angle: float
    path_start: float
    profile: str = 'trapezoid'
    profile_length: float = 0.0
    profile_speed: float = 1.0
    profile_accel: float = math.inf
    yaw_time: float = 0.0
    yaw_speed: float = DEFAULT_POSITIONER_SPEED
    yaw_accel: float = DEFAULT_POSITIONER_ACCEL
    arc: float = 0.0

    @property
    def duration(self) -> float:
        """Duration of the segment, s."""
        return self.t_end - self.t_start

    def fraction(self, t: float) -> float:
        """Path parameter ``s`` in ``[0, 1]`` at program time ``t`` (s)."""
        return float(self.fractions(np.array([t], dtype=float))[0])

    def fractions(self, t: np.ndarray) -> np.ndarray:
        """Path parameter ``s`` in ``[0, 1]`` at program times ``t`` ``(K,)`` s."""
        t = np.asarray(t, dtype=float)
        if self.duration <= 0.0:
            return np.ones_like(t)
        u = np.clip((t - self.t_start) / self.duration, 0.0, 1.0)
        if self.profile == 'smooth':
            return u * u * (3.0 - 2.0 * u)
        if self.profile_length <= 0.0:
            return u
        return trapezoid_positions(t - self.t_start, self.profile_length, self.profile_speed,
                                   self.profile_accel) / self.profile_length

    def yaws(self, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Positioner yaw (rad) at program times ``t`` with path parameters ``s``."""
        if self.yaw1 == self.yaw0:
            return np.full(np.shape(t), float(self.yaw0))
        if self.yaw_time > 0.0:
            turn = abs(self.yaw1 - self.yaw0)
            frac = trapezoid_positions(np.asarray(t, dtype=float) - self.t_start, turn,
                                       self.yaw_speed, self.yaw_accel) / turn
            return self.yaw0 + frac * (self.yaw1 - self.yaw0)
        return self.yaw0 + s * (self.yaw1 - self.yaw0)


@dataclass(frozen=True)
class MotionSample:
    """State of the robot program at one instant.

    :param t: program time, s.
    :param segment: index into :attr:`MotionProgram.segments`.
    :param pose_index: plan pose being moved to.
    :param kind: segment kind (a :class:`SegmentKind` or :data:`KIND_POSITIONER`).
    :param trigger: plan trigger flag of the segment (the robot's scan output).
    :param pose: scanner pose in the workpiece frame, ``(4, 4)``.
    :param yaw: positioner yaw, rad.
    :param path_done: path length covered since the program start, m.
    :param progress: ``path_done`` as a fraction of the program's path (time fraction when
        the program has no path), 0..1.
    :param finished: whether ``t`` is at or past the end of the program.
    """

    t: float
    segment: int
    pose_index: int
    kind: int
    trigger: bool
    pose: np.ndarray
    yaw: float
    path_done: float
    progress: float
    finished: bool


@dataclass
class MotionOptions:
    """Motion limits of the robot program.

    :param accel: acceleration limit of linear moves, m/s^2.
    :param transit_speed: speed of rises, approaches and retreats, m/s.
    :param rotation_speed: rotation speed limit of the scanner orientation in linear
        moves, rad/s.
    :param rotation_accel: rotation acceleration limit, rad/s^2.
    :param positioner_speed: positioner yaw speed, rad/s.
    :param positioner_accel: positioner yaw acceleration, rad/s^2.
    """

    accel: float = DEFAULT_ACCEL
    transit_speed: float = DEFAULT_TRANSIT_SPEED
    rotation_speed: float = DEFAULT_ROTATION_SPEED
    rotation_accel: float = DEFAULT_ROTATION_ACCEL
    positioner_speed: float = DEFAULT_POSITIONER_SPEED
    positioner_accel: float = DEFAULT_POSITIONER_ACCEL

    def validate(self) -> None:
        """Check every limit is a finite positive number.

        :raises MotionError: naming the bad limit.
        """
        for name in ('accel', 'transit_speed', 'rotation_speed', 'rotation_accel',
                     'positioner_speed', 'positioner_accel'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise MotionError(f'motion option {name} must be a finite number > 0, '
                                  f'got {value!r}')


def cell_motion(layout: CellLayout, **limits: float) -> MotionOptions:
    """Motion limits in a cell: the cell's turntable speed and acceleration.

    :param layout: the cell description (``turntable``).
    :param limits: the other :class:`MotionOptions` fields (accel, transit_speed, ...).
    :returns: the options.
    """
    return MotionOptions(positioner_speed=float(layout.turntable.speed),
                         positioner_accel=float(layout.turntable.accel), **limits)


def _plan_arrays(plan: Any) -> tuple:
    """Validate and extract the arrays of a core scan plan.

    :param plan: object with ``positions (N, 3)``, ``quaternions (N, 4)``, ``kinds (N,)``,
        ``trigger (N,)``, ``positioner_yaw (N,) | None``, ``speed``, ``adjust_time``.
    :returns: ``(positions, quaternions, kinds, trigger, yaw, speed, adjust_time)``.
    :raises MotionError: on missing fields, wrong shapes, non-finite values or bad kinds.
    """
    try:
        pos = np.asarray(plan.positions, dtype=float)
        quat = np.asarray(plan.quaternions, dtype=float)
        kinds = np.asarray(plan.kinds).astype(int)
        trig = np.asarray(plan.trigger, dtype=bool)
        yaw_field = getattr(plan, 'positioner_yaw', None)
        speed = float(plan.speed)
        adjust = float(plan.adjust_time)
    except (AttributeError, TypeError, ValueError) as exc:
        raise MotionError(f'not a usable scan plan: {exc}') from exc
    n = pos.shape[0] if pos.ndim == 2 else -1
    if n <= 0 or pos.shape != (n, 3):
        raise MotionError(f'plan positions must have shape (N, 3) with N >= 1, got {pos.shape}')
    if quat.shape != (n, 4) or kinds.shape != (n,) or trig.shape != (n,):
        raise MotionError(f'plan arrays disagree in length: positions {pos.shape}, '
                          f'quaternions {quat.shape}, kinds {kinds.shape}, '
                          f'trigger {trig.shape}')
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
        raise MotionError('plan poses contain NaN or infinity')
    norms = np.linalg.norm(quat, axis=1)
    if np.any(norms < 1e-9):
        raise MotionError('plan contains a zero quaternion')
    quat = quat / norms[:, None]
    bad = ~np.isin(kinds, list(SegmentKind))
    if np.any(bad):
        raise MotionError(f'plan pose {int(np.argmax(bad))} has unknown segment kind '
                          f'{int(kinds[np.argmax(bad)])}; allowed {int(min(SegmentKind))}..'
                          f'{int(max(SegmentKind))} (ScanPlan.KIND_*)')
    if yaw_field is None or len(yaw_field) == 0:
        yaw = np.zeros(n)
    else:
        yaw = np.asarray(yaw_field, dtype=float)
        if yaw.shape != (n,) or not np.all(np.isfinite(yaw)):
            raise MotionError(f'plan positioner_yaw must be empty or finite with shape ({n},), '
                              f'got {yaw.shape}')
    arc_field = getattr(plan, 'arc', None)
    if arc_field is None or len(arc_field) == 0:
        arc = np.zeros(n)
    else:
        arc = np.asarray(arc_field, dtype=float)
        if arc.shape != (n,) or not np.all(np.isfinite(arc)):
            raise MotionError(f'plan arc must be empty or finite with shape ({n},), '
                              f'got {arc.shape}')
    if not (math.isfinite(speed) and speed > 0.0):
        raise MotionError(f'plan speed must be a finite number > 0 m/s, got {speed}')
    if not (math.isfinite(adjust) and adjust >= 0.0):
        raise MotionError(f'plan adjust_time must be finite and >= 0 s, got {adjust}')
    return pos, quat, kinds, trig, yaw, speed, adjust, arc


#: Kinds of motion during which the turntable may turn (never during a scan move).
YAW_MERGE_KINDS = (ADJUST, RISE, APPROACH)


@dataclass
class MotionBatch:
    """States of the robot program at many instants (the arrays of :class:`MotionSample`).

    :param t: ``(K,)`` program times, s.
    :param segment: ``(K,)`` segment indices.
    :param pose_index: ``(K,)`` plan poses being moved to.
    :param kind: ``(K,)`` segment kinds.
    :param trigger: ``(K,)`` plan trigger flags.
    :param pose: ``(K, 4, 4)`` scanner poses, workpiece frame.
    :param yaw: ``(K,)`` positioner yaw, rad.
    :param path_done: ``(K,)`` path length covered, m.
    :param progress: ``(K,)`` progress 0..1.
    :param finished: ``(K,)`` bool, at or past the end.
    """

    t: np.ndarray
    segment: np.ndarray
    pose_index: np.ndarray
    kind: np.ndarray
    trigger: np.ndarray
    pose: np.ndarray
    yaw: np.ndarray
    path_done: np.ndarray
    progress: np.ndarray
    finished: np.ndarray

    def __len__(self) -> int:
        """Return the number of instants."""
        return int(self.t.shape[0])

    def sample(self, k: int) -> 'MotionSample':
        """Return the ``k``-th instant as a :class:`MotionSample`."""
        return MotionSample(float(self.t[k]), int(self.segment[k]), int(self.pose_index[k]),
                            int(self.kind[k]), bool(self.trigger[k]), self.pose[k],
                            float(self.yaw[k]), float(self.path_done[k]),
                            float(self.progress[k]), bool(self.finished[k]))


@dataclass
class MotionProgram:
    """The timed robot program of a scan plan (from ``start_index`` to the end).

    The robot starts at rest at pose ``start_index - 1`` (pose 0 when ``start_index`` is 0,
    where segment 0 then has zero duration) unless ``start_pose`` is given, in which case
    the first segment is a linear transit move from there.

    :param plan: core scan plan (see :func:`_plan_arrays` for the fields used).
    :param options: motion limits.
    :param start_index: first plan pose to move into, ``0 <= start_index < N``.
    :param start_pose: optional scanner pose ``(4, 4)`` (workpiece frame) the robot is at.
    :raises MotionError: on a bad plan, bad options or an out-of-range start index.
    """

    plan: Any
    options: MotionOptions = field(default_factory=MotionOptions)
    start_index: int = 0
    start_pose: Optional[np.ndarray] = None
    segments: List[Segment] = field(init=False)

    def __post_init__(self) -> None:
        """Build the segment list."""
        self.options.validate()
        pos, quat, kinds, trig, yaw, speed, adjust, arc = _plan_arrays(self.plan)
        n = pos.shape[0]
        if not (isinstance(self.start_index, (int, np.integer)) and 0 <= self.start_index < n):
            raise MotionError(f'start index {self.start_index} out of range: the plan has {n} '
                              f'poses, allowed 0..{n - 1}')
        self.positions, self.quaternions, self.kinds = pos, quat, kinds
        self.trigger, self.yaw, self.speed, self.adjust_time = trig, yaw, speed, adjust
        k = int(self.start_index)
        if self.start_pose is not None:
            sp = np.asarray(self.start_pose, dtype=float)
            p_prev, q_prev = tf.pose_from_matrix(sp)
        else:
            prev = max(k - 1, 0)
            p_prev, q_prev = pos[prev], quat[prev]
        yaw_prev = float(yaw[max(k - 1, 0)])
        segs: List[Segment] = []
        t = 0.0
        path = 0.0
        self.arc = arc
        for i in range(k, n):
            first_free = (i == k and self.start_pose is None and k == 0)
            turn = abs(yaw[i] - yaw_prev) > 1e-12
            merge = turn and int(kinds[i]) in YAW_MERGE_KINDS and not first_free
            if turn and not merge:
                seg = self._positioner_segment(len(segs), i, t, p_prev, q_prev, yaw_prev,
                                               float(yaw[i]), path)
                segs.append(seg)
                t = seg.t_end
                yaw_prev = float(yaw[i])
            seg = self._move_segment(len(segs), i, int(kinds[i]), bool(trig[i]), t, p_prev,
                                     q_prev, pos[i], quat[i], yaw_prev, path, first_free,
                                     float(yaw[i]) if merge else yaw_prev,
                                     0.0 if first_free else float(arc[i]))
            segs.append(seg)
            t = seg.t_end
            yaw_prev = seg.yaw1
            path += seg.length
            p_prev, q_prev = pos[i], quat[i]
        self.segments = segs
        self._t_starts = np.array([s.t_start for s in segs])
        self._t_ends = np.array([s.t_end for s in segs])
        self._total_path = path

    def _positioner_segment(self, index: int, pose_index: int, t: float, p: np.ndarray,
                            q: np.ndarray, yaw0: float, yaw1: float, path: float) -> Segment:
        """Segment in which only the positioner turns from ``yaw0`` to ``yaw1`` (rad)."""
        o = self.options
        turn = abs(yaw1 - yaw0)
        dur = trapezoid_duration(turn, o.positioner_speed, o.positioner_accel)
        return Segment(index, pose_index, KIND_POSITIONER, False, t, t + dur, p.copy(),
                       p.copy(), q.copy(), q.copy(), yaw0, yaw1, 0.0, 0.0, path,
                       'trapezoid', turn, o.positioner_speed, o.positioner_accel)

    def _move_segment(self, index: int, pose_index: int, kind: int, trigger: bool, t: float,
                      p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray,
                      yaw: float, path: float, free: bool, yaw1: Optional[float] = None,
                      arc: float = 0.0) -> Segment:
        """Segment of the robot moving from pose (p0, q0) into pose (p1, q1).

        :param free: the robot is already at the pose (first segment of a run from pose 0):
            zero duration.
        :param yaw1: turntable yaw at the end (None: ``yaw``, no turn); the turn follows
            its own trapezoidal profile and stretches the segment when it needs longer.
        :param arc: turn about the workpiece z axis during the move, rad.
        """
        o = self.options
        y1 = yaw if yaw1 is None else float(yaw1)
        if free:
            return Segment(index, pose_index, kind, trigger, t, t, p1.copy(), p1.copy(),
                           q1.copy(), q1.copy(), yaw, yaw, 0.0, 0.0, path)
        turn = abs(y1 - yaw)
        yaw_time = trapezoid_duration(turn, o.positioner_speed, o.positioner_accel) \
            if turn > 1e-12 else 0.0
        if yaw_time > 0.0 and kind != ADJUST and arc == 0.0:
            # a transit while the table turns runs straight in the table's base frame (the
            # world): in the workpiece frame it turns back by the table's turn, so position
            # and orientation are interpolated where the robot moves, without the ambiguity
            # of a half-turn slerp
            arc = -(y1 - yaw)
        yaw_fields = dict(yaw_time=yaw_time, yaw_speed=o.positioner_speed,
                          yaw_accel=o.positioner_accel, arc=float(arc))
        if arc != 0.0:
            length, angle = _arc_extent(p0, q0, p1, q1, arc)
        else:
            length = float(np.linalg.norm(p1 - p0))
            angle = float(tf.quat_angle_between(q0, q1))
        if kind == ADJUST:
            return Segment(index, pose_index, kind, trigger, t,
                           t + max(self.adjust_time, yaw_time), p0.copy(), p1.copy(),
                           q0.copy(), q1.copy(), yaw, y1, length, angle, path, 'smooth',
                           **yaw_fields)
        speed = self.speed if kind == SCAN else o.transit_speed
        t_lin = trapezoid_duration(length, speed, o.accel)
        t_rot = trapezoid_duration(angle, o.rotation_speed, o.rotation_accel)
        if t_lin >= t_rot:
            prof = (length, speed, o.accel)
        else:
            prof = (angle, o.rotation_speed, o.rotation_accel)
        dur = max(t_lin, t_rot, yaw_time)
        if yaw_time > 0.0:
            # a transit with a turn: the yaw follows the path parameter (the turntable and
            # the robot move as one, as the reachability check interpolates them), and the
            # path's cruise speed is lowered so that the move lasts as long as the turn
            yaw_fields['yaw_time'] = 0.0
            if yaw_time > max(t_lin, t_rot) and prof[0] > 0.0:
                prof = (prof[0], _cruise_for_duration(prof[0], prof[2], dur), prof[2])
        return Segment(index, pose_index, kind, trigger, t, t + dur, p0.copy(), p1.copy(),
                       q0.copy(), q1.copy(), yaw, y1, length, angle, path, 'trapezoid',
                       *prof, **yaw_fields)

    @property
    def duration(self) -> float:
        """Total duration of the program, s."""
        return self.segments[-1].t_end if self.segments else 0.0

    @property
    def path_length(self) -> float:
        """Total translation length of the program, m."""
        return self._total_path

    def segment_at(self, t: float) -> int:
        """Index of the segment running at program time ``t`` (s).

        At a boundary the later segment is returned; zero-duration segments are passed over
        (they are complete as soon as their start time is reached).
        """
        return int(self.segments_at(np.array([float(t)]))[0])

    def segments_at(self, t: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`segment_at`: ``(K,)`` segment indices at times ``t`` ``(K,)``."""
        idx = np.searchsorted(self._t_ends, np.asarray(t, dtype=float), side='right')
        return np.minimum(idx, len(self.segments) - 1)

    def sample(self, t: float) -> MotionSample:
        """State of the program at time ``t``.

        :param t: program time, s (clamped to ``[0, duration]``).
        :returns: the sample (pose in the workpiece frame).
        """
        return self.sample_many(np.array([float(t)])).sample(0)

    def sample_many(self, times: np.ndarray) -> MotionBatch:
        """States of the program at many times, vectorised per segment.

        :param times: ``(K,)`` program times, s (clamped to ``[0, duration]``).
        :returns: the :class:`MotionBatch` (poses in the workpiece frame).
        """
        t = np.clip(np.asarray(times, dtype=float).reshape(-1), 0.0, self.duration)
        k = t.shape[0]
        seg_idx = self.segments_at(t)
        pos = np.empty((k, 3))
        quat = np.empty((k, 4))
        yaw = np.empty(k)
        path_done = np.empty(k)
        arcs = np.zeros(k)
        for g in np.unique(seg_idx):
            m = seg_idx == g
            seg = self.segments[int(g)]
            s = seg.fractions(t[m])
            if seg.arc != 0.0:
                p1, q1 = _unturned(seg.p1, seg.q1, seg.arc)
                arcs[m] = s * seg.arc
            else:
                p1, q1 = seg.p1, seg.q1
            pos[m] = seg.p0 + s[:, None] * (p1 - seg.p0)
            quat[m] = slerp_many(seg.q0, q1, s)
            yaw[m] = seg.yaws(t[m], s)
            path_done[m] = seg.path_start + s * seg.length
        pose = tf.pose_matrix(pos, quat)
        if np.any(arcs != 0.0):
            c, sn = np.cos(arcs), np.sin(arcs)
            Rz = np.zeros((k, 3, 3))
            Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -sn, sn, c
            Rz[:, 2, 2] = 1.0
            pose[:, :3, :3] = Rz @ pose[:, :3, :3]
            pose[:, :3, 3] = np.einsum('kij,kj->ki', Rz, pose[:, :3, 3])
        if self._total_path > 0.0:
            progress = path_done / self._total_path
        else:
            progress = t / self.duration if self.duration > 0.0 else np.ones(k)
        kinds = np.array([s.kind for s in self.segments])
        trig = np.array([s.trigger for s in self.segments], dtype=bool)
        pidx = np.array([s.pose_index for s in self.segments])
        return MotionBatch(t, seg_idx, pidx[seg_idx], kinds[seg_idx], trig[seg_idx], pose, yaw,
                           path_done, np.clip(progress, 0.0, 1.0), t >= self.duration)

    def times(self, frame_rate: float) -> np.ndarray:
        """Sample times at ``frame_rate`` (Hz) from 0 to the end, the end included.

        :returns: ``(F,)`` times, s.
        """
        n = int(math.floor(self.duration * frame_rate + 1e-9))
        t = np.arange(n + 1) / frame_rate
        if t[-1] < self.duration - 1e-12:
            t = np.append(t, self.duration)
        return t

    def kind_durations(self) -> dict:
        """Total time per segment kind, s: ``{kind name: seconds}``."""
        out: dict = {}
        for seg in self.segments:
            name = KIND_NAMES[seg.kind]
            out[name] = out.get(name, 0.0) + seg.duration
        return out


def program_duration(plan: Any, options: Optional[MotionOptions] = None) -> float:
    """Return the duration of a plan's robot program (profiles, positioner turns), s.

    :param plan: core scan plan (see :func:`_plan_arrays` for the fields used).
    :param options: motion limits (default :class:`MotionOptions`).
    :returns: :attr:`MotionProgram.duration` of the whole plan, s.
    :raises MotionError: on a bad plan or bad options.
    """
    return float(MotionProgram(plan, options or MotionOptions()).duration)


def _cruise_for_duration(length: float, accel: float, duration: float) -> float:
    """Cruise speed of a trapezoidal move of ``length`` that lasts ``duration`` (s).

    Solves ``L / v + v / a = T`` for the smaller root; ``T`` must be at least the triangular
    minimum ``2 sqrt(L / a)``; with an infinite acceleration ``v = L / T``.
    """
    if not math.isfinite(accel):
        return length / duration
    aT = accel * duration
    disc = max(aT * aT - 4.0 * accel * length, 0.0)
    return 0.5 * (aT - math.sqrt(disc))


def _unturned(p1: np.ndarray, q1: np.ndarray, arc: float) -> tuple:
    """End pose of an arc move expressed in the frame turned back by ``arc`` about z."""
    R = tf.rot_z(-arc)
    q = tf.quat_from_matrix(R @ tf.matrix_from_quat(q1))
    return R @ np.asarray(p1, dtype=float), q


def _arc_extent(p0: np.ndarray, q0: np.ndarray, p1: np.ndarray, q1: np.ndarray,
                arc: float) -> tuple:
    """Path length (m) and rotation angle (rad) of an arc move (sampled, 64 steps)."""
    p1u, q1u = _unturned(p1, q1, arc)
    s = np.linspace(0.0, 1.0, 65)
    c, sn = np.cos(s * arc), np.sin(s * arc)
    lin = p0[None, :] + s[:, None] * (p1u - p0)[None, :]
    pts = np.column_stack([c * lin[:, 0] - sn * lin[:, 1], sn * lin[:, 0] + c * lin[:, 1],
                           lin[:, 2]])
    length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
    angle = abs(arc) + float(tf.quat_angle_between(q0, q1u))
    return length, angle
