"""Frame-by-frame execution of a scan plan in the simulated cell (ROS-free).

:class:`ScanExecutor` runs the robot program of a plan (:mod:`.motion`) in simulated time,
one frame (``1 / frame_rate`` s) per step. Each frame:

1. the program gives the scanner pose in the workpiece frame and the positioner yaw;
2. the inverse kinematics (the solution nearest to the previous joints) gives the joints;
   joint speeds are checked against the limits; the world is set to them;
3. collisions are checked every ``collision_stride`` frames and at every segment end;
4. the tracker tests the line of sight to the scanner's targets;
5. the scanner measures when the trigger source is high *and* the tracker tracks:
   ``point_rate / frame_rate`` rays per frame (fractions carried over), cast in the
   workpiece frame from the scanner's actual pose (forward kinematics of the joints);
6. the tracker's noisy pose measurement is emitted at the tracker rate when tracked.

Frames are produced by the generator :meth:`ScanExecutor.frames`, so a caller (the node)
publishes as it goes. :meth:`pause` / :meth:`resume` model a protective stop (the robot
halts where it is, simulated time goes on, and it continues from there), :meth:`cancel`
stops the run. Before moving, every plan pose is checked for reachability; unreachable
poses are reported with their reasons (and by default abort the run).

Frames: ``T_ws`` scanner in workpiece, ``T_w*`` world poses (``CellLayout``); joints in rad.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core import motion as mo
from casescan_scanner_sim.errors import ExecutionError, SimError

#: Outcomes of a run.
RUNNING = 'running'
SUCCEEDED = 'succeeded'
ABORTED = 'aborted'
CANCELED = 'canceled'

TriggerSource = Callable[[mo.MotionSample], bool]


def plan_trigger(sample: mo.MotionSample) -> bool:
    """Trigger source ``'plan'``: the plan's trigger flag of the current segment."""
    return bool(sample.trigger)


@dataclass
class ExecutorOptions:
    """Options of a run.

    :param frame_rate: simulation frames per second, Hz.
    :param point_rate: scanner measurements per second (rays), <= the scanner's rate.
    :param noise: add the scanner's and the tracker's noise.
    :param collision_margin: clearance below which bodies count as colliding, m.
    :param collision_stride: check collisions every this many frames (and at every
        segment end).
    :param heartbeat_rate: robot heartbeat toggles per second of simulated time, Hz.
    :param precheck: check the reachability of every pose before moving.
    :param abort_on_unreachable: end the run before moving when a pose is unreachable.
    :param seed: seed of the random generator (None: random).
    :param motion: motion limits of the robot program.
    """

    frame_rate: float = 60.0
    point_rate: float = 60000.0
    noise: bool = True
    collision_margin: float = 0.0
    collision_stride: int = 6
    heartbeat_rate: float = 10.0
    precheck: bool = True
    abort_on_unreachable: bool = True
    seed: Optional[int] = None
    motion: mo.MotionOptions = field(default_factory=mo.MotionOptions)

    def validate(self) -> None:
        """Check the options.

        :raises ExecutionError: naming the bad option and the allowed range.
        """
        def positive(name: str) -> None:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ExecutionError(f'{name} must be a finite number > 0, got {v!r}')

        positive('frame_rate')
        positive('point_rate')
        positive('heartbeat_rate')
        if not (math.isfinite(self.collision_margin) and self.collision_margin >= 0.0):
            raise ExecutionError(f'collision_margin must be >= 0 m, got {self.collision_margin}')
        if int(self.collision_stride) < 1:
            raise ExecutionError(f'collision_stride must be >= 1, got {self.collision_stride}')
        try:
            self.motion.validate()
        except SimError as exc:
            raise ExecutionError(str(exc)) from exc


@dataclass
class FrameResult:
    """Everything that happened in one simulated frame.

    :param index: frame number since the start of the run.
    :param sim_time: simulated time since the start of the run (pauses included), s.
    :param motion_time: robot program time, s.
    :param sample: program state (pose in the workpiece frame, segment, kind, trigger).
    :param joints: robot joints ``(6,)`` rad.
    :param yaw: positioner yaw, rad.
    :param scanner_pose: actual scanner pose in the workpiece frame ``(4, 4)``.
    :param tracked: tracker tracks the scanner.
    :param visible_targets: number of targets the tracker sees.
    :param measured_pose: tracker-measured scanner pose (workpiece frame) when a tracker
        sample falls in this frame and the scanner is tracked, else None.
    :param triggered: trigger source value.
    :param measuring: the scanner measured in this frame (triggered and tracked).
    :param points: ``(M, 3)`` float32 points in the workpiece frame (M may be 0).
    :param intensity: ``(M,)`` float32.
    :param line: ``(M,)`` uint16 laser line of each point.
    :param ring: plan ring of the current pose.
    :param new_collisions: ``[(pose index, 'body_a|body_b'), ...]`` first seen this frame.
    :param paused: the robot is halted (protective stop or hold).
    :param pause_reason: why it is halted.
    :param program_running: robot output: program running.
    :param scan_active: robot output: scan segment active (plan trigger while moving).
    :param protective_stop: robot output: protective stop.
    :param heartbeat: heartbeat bit to send this frame, or None when none is due.
    :param message: last event in words.
    """

    index: int
    sim_time: float
    motion_time: float
    sample: mo.MotionSample
    joints: np.ndarray
    yaw: float
    scanner_pose: np.ndarray
    tracked: bool
    visible_targets: int
    measured_pose: Optional[np.ndarray]
    triggered: bool
    measuring: bool
    points: np.ndarray
    intensity: np.ndarray
    line: np.ndarray
    ring: int
    new_collisions: List[Tuple[int, str]]
    paused: bool
    pause_reason: str
    program_running: bool
    scan_active: bool
    protective_stop: bool
    heartbeat: Optional[bool]
    message: str


@dataclass
class ExecutionStats:
    """Statistics of a run (the action result).

    :param state: ``RUNNING``, ``SUCCEEDED``, ``ABORTED`` or ``CANCELED``.
    :param message: outcome in words.
    :param points: points measured.
    :param frames: simulated frames.
    :param point_frames: frames with at least one point.
    :param simulated_duration: simulated time (pauses included), s.
    :param motion_time: robot program time reached, s.
    :param program_duration: total duration of the program, s.
    :param poses_executed: plan poses whose segment completed in this run.
    :param last_completed_index: last plan pose whose segment completed (-1: none).
    :param unreachable: ``[(pose index, reason), ...]`` from the pre-check and along the way.
    :param collisions: ``[(pose index, 'body_a|body_b'), ...]`` (each pair once per pose).
    :param tracking_losses: times tracking was lost during scan segments.
    :param scan_time: simulated time in triggered scan segments, s.
    :param tracked_scan_time: part of ``scan_time`` with the scanner tracked, s.
    :param protective_stops: protective stops during the run.
    :param joint_speed_violations: joint speeds above the limits along the way.
    :param ik_failures: frames without an IK solution (the robot stayed where it was).
    """

    state: str = RUNNING
    message: str = ''
    points: int = 0
    frames: int = 0
    point_frames: int = 0
    simulated_duration: float = 0.0
    motion_time: float = 0.0
    program_duration: float = 0.0
    poses_executed: int = 0
    last_completed_index: int = -1
    unreachable: List[Tuple[int, str]] = field(default_factory=list)
    collisions: List[Tuple[int, str]] = field(default_factory=list)
    tracking_losses: int = 0
    scan_time: float = 0.0
    tracked_scan_time: float = 0.0
    protective_stops: int = 0
    joint_speed_violations: List[mo.JointSpeedViolation] = field(default_factory=list)
    ik_failures: int = 0

    @property
    def tracked_fraction(self) -> float:
        """Tracked fraction of the scan time, 0..1 (1 when there was no scan time)."""
        return self.tracked_scan_time / self.scan_time if self.scan_time > 0.0 else 1.0


def contact_bodies(contact: Any) -> str:
    """Name a contact as ``'robot/link_5|casing'`` for reports.

    :param contact: a ``Contact`` of ``SimWorld.check_collisions`` (``body_a``, ``link_a``,
        ``body_b``, ``link_b``) or anything printable.
    """
    if hasattr(contact, 'body_a') and hasattr(contact, 'body_b'):
        names = []
        for body, link in (('body_a', 'link_a'), ('body_b', 'link_b')):
            name = str(getattr(contact, body))
            sub = str(getattr(contact, link, '') or '')
            names.append(f'{name}/{sub}' if sub else name)
        return '|'.join(names)
    return str(contact)


def tool0_in_base(layout: Any, T_ws: np.ndarray, yaw: float) -> np.ndarray:
    """Pose of ``tool0`` in the robot base frame for a scanner pose in the workpiece frame.

    :param layout: cell layout (``robot_base``, ``scanner_mount``,
        ``world_from_workpiece(yaw)``).
    :param T_ws: ``(4, 4)`` scanner pose, workpiece frame.
    :param yaw: positioner yaw, rad.
    :returns: ``(4, 4)`` ``base_link -> tool0``.
    """
    T_world_s = layout.world_from_workpiece(yaw) @ T_ws
    return (tf.invert_transform(layout.robot_base) @ T_world_s
            @ tf.invert_transform(layout.scanner_mount))


class ScanExecutor:
    """Runs a scan plan in the simulated cell, frame by frame.

    :param plan: core scan plan (``casescan_planner.core.plan.ScanPlan`` or an object with
        the same fields).
    :param layout: cell layout (``casescan_scanner_sim.core.cell.CellLayout``).
    :param laser: laser scanner model with ``scan_frame(T_ws, n_points, rng, noise=...)``
        over the casing mesh in the workpiece frame.
    :param tracker: the optical tracker.
    :param kinematics: robot kinematics with ``inverse_nearest(T_base_tool0, q_ref)``
        returning an object with ``q`` (``(6,)`` or None) and ``reason``.
    :param world: the simulated world (``set_joints``, ``set_positioner_yaw``,
        ``scanner_pose``, ``check_collisions``, ``ray_test``).
    :param options: run options.
    :param trigger_source: ``'plan'`` or a callable ``(sample) -> bool`` (e.g. the I/O
        module's scanner trigger).
    :param start_index: first plan pose to move into (resume), ``0 <= k < N``.
    :param speed_limits: joint speed limits ``(6,)`` rad/s (default: the IRB 6700's).
    :param q_home: joints the IK starts from, ``(6,)`` rad (default zeros).
    :raises ExecutionError: on a bad plan, options, start index or trigger source.
    """

    def __init__(self, plan: Any, layout: Any, laser: Any, tracker: Any, kinematics: Any,
                 world: Any, *, options: Optional[ExecutorOptions] = None,
                 trigger_source: Union[str, TriggerSource] = 'plan', start_index: int = 0,
                 speed_limits: Optional[Sequence[float]] = None,
                 q_home: Optional[Sequence[float]] = None) -> None:
        """Validate the inputs and build the robot program."""
        self.options = options or ExecutorOptions()
        self.options.validate()
        try:
            self.program = mo.MotionProgram(plan, self.options.motion, int(start_index))
        except SimError as exc:
            raise ExecutionError(str(exc)) from exc
        if trigger_source == 'plan':
            self._trigger: TriggerSource = plan_trigger
        elif callable(trigger_source):
            self._trigger = trigger_source
        else:
            raise ExecutionError(f"trigger_source must be 'plan' or a callable, got "
                                 f'{trigger_source!r}')
        self.plan = plan
        self.layout = layout
        self.laser = laser
        self.tracker = tracker
        self.kinematics = kinematics
        self.world = world
        self.start_index = int(start_index)
        self.rings = np.asarray(getattr(plan, 'ring_index', np.zeros(len(plan.kinds))),
                                dtype=np.int64)
        if speed_limits is None:
            from casescan_scanner_sim.core.robot_model import IRB6700_SPEED_LIMITS
            speed_limits = IRB6700_SPEED_LIMITS
        self.speed_limits = np.asarray(speed_limits, dtype=float)
        self.q_home = np.zeros(6) if q_home is None else np.asarray(q_home, dtype=float)
        self.rng = np.random.default_rng(self.options.seed)
        self.stats = ExecutionStats(program_duration=self.program.duration)
        self._lock = threading.Lock()
        self._pause_reason = ''
        self._pause_protective = False
        self._cancel_reason = ''
        self._q: Optional[np.ndarray] = None
        self._seen_collisions: set = set()
        self._pose_done: set = set()

    # ------------------------------------------------------------------ control
    def pause(self, reason: str, protective: bool = True) -> None:
        """Halt the robot where it is (protective stop or hold) until :meth:`resume`.

        :param reason: why, in words (shown in the feedback).
        :param protective: a protective stop (counted, ``protective_stop`` output high);
            False for a hold (e.g. waiting for the scanner to be ready).
        """
        with self._lock:
            if not self._pause_reason and protective:
                self.stats.protective_stops += 1
            elif self._pause_reason and protective and not self._pause_protective:
                self.stats.protective_stops += 1
            self._pause_reason = reason or 'paused'
            self._pause_protective = bool(protective)

    def resume(self) -> None:
        """Continue the program from where it halted."""
        with self._lock:
            self._pause_reason = ''
            self._pause_protective = False

    def cancel(self, reason: str = 'canceled') -> None:
        """Stop the run at the next frame (state ``CANCELED``)."""
        with self._lock:
            self._cancel_reason = reason or 'canceled'

    @property
    def paused(self) -> bool:
        """Whether the robot is halted."""
        return bool(self._pause_reason)

    # ------------------------------------------------------------------ helpers
    def _ik(self, T_ws: np.ndarray, yaw: float, q_ref: np.ndarray) -> Tuple[Optional[np.ndarray],
                                                                            str]:
        """Joints for a scanner pose, nearest to ``q_ref``: ``(q or None, reason)``."""
        res = self.kinematics.inverse_nearest(tool0_in_base(self.layout, T_ws, yaw), q_ref)
        q = getattr(res, 'q', None)
        return (None if q is None else np.asarray(q, dtype=float)), str(getattr(res, 'reason',
                                                                                ''))

    def _plan_pose(self, i: int) -> np.ndarray:
        """Plan pose ``i`` as ``(4, 4)`` in the workpiece frame."""
        return tf.pose_matrix(self.program.positions[i], self.program.quaternions[i])

    def precheck(self) -> List[Tuple[int, str]]:
        """Reachability of every pose from the start index on (IK continuous along the plan).

        :returns: ``[(pose index, reason), ...]`` of the unreachable poses.
        """
        bad: List[Tuple[int, str]] = []
        q_ref = self.q_home
        first = max(self.start_index - 1, 0)
        for i in range(first, len(self.program.kinds)):
            q, reason = self._ik(self._plan_pose(i), float(self.program.yaw[i]), q_ref)
            if q is None:
                bad.append((i, reason or 'no inverse kinematics solution'))
            else:
                q_ref = q
        return bad

    def _collide(self, pose_index: int) -> List[Tuple[int, str]]:
        """Check collisions in the current world state; return the new ones."""
        new = []
        for contact in self.world.check_collisions(self.options.collision_margin):
            key = (pose_index, contact_bodies(contact))
            if key not in self._seen_collisions:
                self._seen_collisions.add(key)
                self.stats.collisions.append(key)
                new.append(key)
        return new

    def _move_robot(self, sample: mo.MotionSample, dt: float) -> None:
        """Set positioner and joints for a program sample (IK continuous), check speeds."""
        assert self._q is not None
        self.world.set_positioner_yaw(sample.yaw)
        q, reason = self._ik(sample.pose, sample.yaw, self._q)
        if q is None:
            self.stats.ik_failures += 1
            key = (sample.pose_index, reason or 'no inverse kinematics solution')
            if key not in self.stats.unreachable:
                self.stats.unreachable.append(key)
            return
        if dt > 0.0:
            for j, spd, lim in mo.joint_speed_violations(self._q, q, dt, self.speed_limits):
                self.stats.joint_speed_violations.append(
                    mo.JointSpeedViolation(sample.t, sample.pose_index, j, spd, lim))
        self._q = q
        self.world.set_joints(q)

    def _complete_segments(self, upto: int, done_all: bool) -> List[Tuple[int, str]]:
        """Mark segments before ``upto`` (and ``upto`` itself when ``done_all``) completed.

        Each completed segment's end pose is collision-checked.
        """
        new: List[Tuple[int, str]] = []
        last = upto if done_all else upto - 1
        for k in range(self._next_segment, last + 1):
            seg = self.program.segments[k]
            if seg.duration > 0.0:
                end = self.program.sample(seg.t_end)
                self._move_robot(end, 0.0)
                new += self._collide(seg.pose_index)
            if seg.kind != mo.KIND_POSITIONER and seg.pose_index not in self._pose_done:
                self._pose_done.add(seg.pose_index)
                self.stats.poses_executed += 1
                self.stats.last_completed_index = seg.pose_index
        self._next_segment = max(self._next_segment, last + 1)
        return new

    # ------------------------------------------------------------------ run
    def frames(self) -> Iterator[FrameResult]:
        """Run the plan; yield one :class:`FrameResult` per simulated frame.

        The generator ends when the program is complete, canceled or aborted; the outcome
        is in :attr:`stats`.
        """
        opt = self.options
        dt = 1.0 / opt.frame_rate
        stats = self.stats
        if opt.precheck:
            stats.unreachable = self.precheck()
            if stats.unreachable and opt.abort_on_unreachable:
                listed = ', '.join(f'{i} ({r})' for i, r in stats.unreachable[:5])
                more = len(stats.unreachable) - 5
                stats.state = ABORTED
                stats.message = (f'{len(stats.unreachable)} plan poses are unreachable: '
                                 f'{listed}' + (f' and {more} more' if more > 0 else ''))
                return
        start = self.program.sample(0.0)
        q0, reason = self._ik(start.pose, start.yaw, self.q_home)
        if q0 is None:
            stats.state = ABORTED
            stats.message = f'start pose {start.pose_index} unreachable: {reason}'
            return
        self._q = q0
        self.world.set_positioner_yaw(start.yaw)
        self.world.set_joints(q0)
        self._next_segment = 0
        per_frame = opt.point_rate / opt.frame_rate
        point_debt = 0.0
        tracker_phase = 0.0
        hb_period = 1.0 / opt.heartbeat_rate
        next_hb = 0.0
        hb_bit = False
        was_tracked = True
        t_motion = 0.0
        frame = 0
        empty3 = np.zeros((0, 3), np.float32)
        empty1 = np.zeros(0, np.float32)
        empty_line = np.zeros(0, np.uint16)
        message = 'started' if self.start_index == 0 else f'resumed at pose {self.start_index}'
        sample = start
        while True:
            with self._lock:
                cancel = self._cancel_reason
                pause_reason = self._pause_reason
                protective = self._pause_protective
            if cancel:
                stats.state = CANCELED
                stats.message = cancel
                return
            sim_time = frame * dt
            new_coll: List[Tuple[int, str]] = []
            paused = bool(pause_reason)
            if not paused:
                if frame > 0:
                    t_motion = min(t_motion + dt, self.program.duration)
                sample = self.program.sample(t_motion)
                new_coll += self._complete_segments(sample.segment, sample.finished)
                self._move_robot(sample, dt if frame > 0 else 0.0)
                if frame % int(opt.collision_stride) == 0:
                    new_coll += self._collide(sample.pose_index)
                message = pause_reason or message
            T_world_s = np.asarray(self.world.scanner_pose(), dtype=float)
            T_wp = self.layout.world_from_workpiece(sample.yaw)
            T_ws = tf.invert_transform(T_wp) @ T_world_s
            vis = self.tracker.visibility(T_world_s, self.world)
            tracked = bool(vis.tracked)
            triggered = bool(self._trigger(sample)) and not paused
            measuring = triggered and tracked
            in_scan = (not paused and sample.kind == mo.KIND_SCAN and sample.trigger)
            if in_scan:
                stats.scan_time += dt
                if tracked:
                    stats.tracked_scan_time += dt
                elif was_tracked:
                    stats.tracking_losses += 1
                    message = f'tracking lost at pose {sample.pose_index}: {vis.reason()}'
                was_tracked = tracked
            else:
                was_tracked = True
            points, inten, line = empty3, empty1, empty_line
            if measuring:
                point_debt += per_frame
                n = int(point_debt)
                point_debt -= n
                if n > 0:
                    scan = self.laser.scan_frame(T_ws, n, self.rng, noise=opt.noise)
                    points, inten, line = scan.points, scan.intensity, scan.line
                    if len(points):
                        stats.points += int(len(points))
                        stats.point_frames += 1
            measured = None
            tracker_phase += dt * float(self.tracker.rate)
            if tracker_phase >= 1.0 - 1e-9:
                tracker_phase -= math.floor(tracker_phase + 1e-9)
                if tracked:
                    measured = self.tracker.measure(T_ws, self.rng, noise=opt.noise)
            heartbeat = None
            if sim_time >= next_hb - 1e-12:
                hb_bit = not hb_bit
                heartbeat = hb_bit
                next_hb += hb_period
            if new_coll:
                message = (f'collision at pose {new_coll[0][0]}: {new_coll[0][1]}')
            stats.frames += 1
            stats.simulated_duration = sim_time
            stats.motion_time = t_motion
            yield FrameResult(
                index=frame, sim_time=sim_time, motion_time=t_motion, sample=sample,
                joints=self._q.copy(), yaw=sample.yaw, scanner_pose=T_ws, tracked=tracked,
                visible_targets=vis.n_visible, measured_pose=measured, triggered=triggered,
                measuring=measuring, points=points, intensity=inten, line=line,
                ring=int(self.rings[sample.pose_index]) if len(self.rings) else 0,
                new_collisions=new_coll, paused=paused, pause_reason=pause_reason,
                program_running=not paused, scan_active=bool(sample.trigger) and not paused,
                protective_stop=paused and protective, heartbeat=heartbeat,
                message=pause_reason if paused else message)
            if not paused and sample.finished:
                stats.state = SUCCEEDED
                stats.message = self._summary()
                return
            frame += 1

    def run(self) -> ExecutionStats:
        """Run to the end without a caller in between; return the statistics."""
        for _ in self.frames():
            pass
        return self.stats

    def _summary(self) -> str:
        """Outcome of a completed run in words."""
        s = self.stats
        parts = [f'plan completed: {s.poses_executed} poses, {s.points} points in '
                 f'{s.simulated_duration:.1f} s simulated',
                 f'tracked {100.0 * s.tracked_fraction:.1f}% of the scan time']
        if s.collisions:
            parts.append(f'{len(s.collisions)} collisions')
        if s.unreachable:
            parts.append(f'{len(s.unreachable)} unreachable')
        if s.joint_speed_violations:
            parts.append(f'{len(s.joint_speed_violations)} joint speed violations')
        return '; '.join(parts)
