"""Execution of a scan plan in the simulated cell, frame by frame (ROS-free).

:class:`ScanExecutor` runs the robot program of a plan (:mod:`.motion`) in simulated time,
one frame (``1 / frame_rate`` s) per step, and yields one :class:`FrameResult` per frame
from the generator :meth:`ScanExecutor.frames`, so a caller (the node) publishes as it
goes. The work is done in *chunks* of ``batch_frames`` frames, vectorised:

1. the program is sampled at the chunk's frame times at once
   (:meth:`~.motion.MotionProgram.sample_many`): scanner poses in the workpiece frame and
   the positioner yaw;
2. the inverse kinematics of all frames in one batch (``classify``), the solution of each
   frame nearest to the previous one; joint speeds checked against the limits;
3. the tracker's working volume and facing tests for all frames at once; the lines of sight
   (PyBullet ray tests through robot, casing, positioner) need the world at each frame's
   joints, so they are tested every ``tracker_stride`` frames (and at the first frame of a
   chunk); frames in between keep the last line-of-sight result (the scanner moves
   0.04 m/s x 1/60 s = 0.7 mm per frame in a scan move: with stride 3 the occlusion state
   is at most 2 frames = 33 ms old);
4. collisions every ``collision_stride`` frames and at every segment end;
5. the scanner measures in scan frames while the plan's trigger is high *and* the tracker
   tracks: ``point_rate / frame_rate`` rays per frame (fractions carried over), cast from
   the scanner's actual pose (forward kinematics of the joints), ``batch_frames`` frames per
   :meth:`~.laser.LaserScanner.scan_frames` call; when the frame is yielded the trigger
   source decides whether its points count (a low io trigger drops them);
6. the tracker's noisy pose measurement is emitted at the tracker rate when tracked.

Positioner. A plan's ``positioner_yaw`` is used when it has one; otherwise
``positioner_mode`` decides: ``'follow'`` (default) turns the turntable so every scan move
faces the robot (:func:`casescan_planner.core.cell.positioner_yaw_facing`, one yaw per
chain of scan moves, so the table turns during posture adjustments, rises and approaches,
never during a scan move); ``'fixed'`` keeps the casing at the layout's yaw (the paper's
set-up). With ``mount_flip`` the poses are turned half a turn about the viewing axis where
that keeps the flange above the scanner (:func:`~.reach.mount_equivalent_poses`; inner rings
on the 90 deg bracket).

Unreachable poses. Before moving, every pose is checked (inverse kinematics in the cell).
``unreachable='abort'`` ends the run before moving; ``'skip'`` leaves out the poses without
a solution and every scan move that touches them: the robot retreats from the last
reachable pose along its viewing axis (``retreat_distance``), transits around the casing
axis on the side that is reachable to the approach point of the next reachable pose, and
approaches it. :attr:`ExecutionStats.unreachable` lists the poses with their reasons,
:attr:`ExecutionStats.skipped_scan_moves` the scan moves lost.

:meth:`pause` / :meth:`resume` model a protective stop (the robot halts where it is,
simulated time goes on, and it continues from there), :meth:`cancel` stops the run.

Frames: ``T_ws`` scanner in workpiece, ``T_w*`` world poses (``CellLayout``); joints in rad.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from casescan_planner.core import transforms as tf
from casescan_planner.core.kinds import APPROACH, RETREAT, SCAN
from casescan_planner.core.plan import ScanPlan
from casescan_planner.errors import CellError
from casescan_scanner_sim.core import motion as mo
from casescan_scanner_sim.core.joint_speeds import JointSpeedViolation, speed_violations
from casescan_scanner_sim.core.pose_path import PosePath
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


#: Positioner modes when the plan carries no yaw.
POSITIONER_MODES = ('follow', 'fixed')
#: What to do with unreachable poses.
UNREACHABLE_MODES = ('abort', 'skip')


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
    :param unreachable: ``'abort'`` (end the run before moving when a pose is unreachable)
        or ``'skip'`` (leave those poses and the scan moves touching them out, retreat and
        approach around them, report them).
    :param positioner_mode: ``'follow'`` or ``'fixed'``, for plans without a yaw.
    :param mount_flip: turn poses half a turn about the viewing axis where that keeps the
        flange above the scanner.
    :param retreat_distance: retreat / approach distance around skipped poses, m.
    :param tracker_stride: test the tracker's lines of sight every this many frames.
    :param batch_frames: frames computed per chunk (IK, tracker, laser batches).
    :param seed: seed of the random generator (None: random).
    :param motion: motion limits of the robot program (in a cell: :func:`.motion.cell_motion`,
        which takes the cell's turntable speed and acceleration).
    """

    frame_rate: float = 60.0
    point_rate: float = 60000.0
    noise: bool = True
    collision_margin: float = 0.0
    collision_stride: int = 6
    heartbeat_rate: float = 10.0
    precheck: bool = True
    unreachable: str = 'abort'
    positioner_mode: str = 'follow'
    mount_flip: bool = True
    retreat_distance: float = 0.15
    tracker_stride: int = 1
    batch_frames: int = 30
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
        positive('retreat_distance')
        if not (math.isfinite(self.collision_margin) and self.collision_margin >= 0.0):
            raise ExecutionError(f'collision_margin must be >= 0 m, got {self.collision_margin}')
        for name in ('collision_stride', 'tracker_stride', 'batch_frames'):
            if int(getattr(self, name)) < 1:
                raise ExecutionError(f'{name} must be >= 1, got {getattr(self, name)}')
        if self.unreachable not in UNREACHABLE_MODES:
            raise ExecutionError(f"unreachable must be 'abort' or 'skip', got "
                                 f'{self.unreachable!r}')
        if self.positioner_mode not in POSITIONER_MODES:
            raise ExecutionError(f"positioner_mode must be 'follow' or 'fixed', got "
                                 f'{self.positioner_mode!r}')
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
    :param skipped_scan_moves: ``[(pose index, reason), ...]``: scan moves into plan pose
        ``index`` left out because they touch an unreachable pose (``unreachable='skip'``).
    :param skipped_scan_length: total length of those scan moves, m.
    :param positioner: where the yaw came from: ``'plan'``, ``'follow'`` or ``'fixed'``.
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
    joint_speed_violations: List[JointSpeedViolation] = field(default_factory=list)
    ik_failures: int = 0
    skipped_scan_moves: List[Tuple[int, str]] = field(default_factory=list)
    skipped_scan_length: float = 0.0
    positioner: str = ''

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


@dataclass
class _Chunk:
    """Precomputed motion frames (see :meth:`ScanExecutor._compute_chunk`)."""

    batch: mo.MotionBatch
    q: np.ndarray
    T_ws: np.ndarray
    tracked: np.ndarray
    n_visible: np.ndarray
    reasons: List[str]
    points: List[Optional[Any]]
    collisions: List[List[Tuple[int, str]]]
    measured: np.ndarray
    next: int = 0


class ScanExecutor:
    """Runs a scan plan in the simulated cell, frame by frame.

    :param plan: the plan, a :class:`casescan_planner.core.plan.ScanPlan` (from the planner
        core or decoded by ``casescan_planner.conversions.plan_from_msg``); the executor reads
        its ``positions``, ``quaternions``, ``kinds``, ``trigger``, ``ring_index``,
        ``positioner_yaw``, ``speed`` and ``adjust_time``.
    :param layout: cell layout (``casescan_planner.core.cell.CellLayout``).
    :param laser: laser scanner model with ``scan_frames(T_ws (K, 4, 4), n_points, rng,
        noise=...)`` over the casing mesh in the workpiece frame.
    :param tracker: the optical tracker (:class:`~.tracker.TrackerModel`).
    :param kinematics: robot kinematics (:class:`~.kinematics.OPWKinematics`: ``classify``,
        ``inverse_nearest``, ``forward``, ``distance``, ``limits``).
    :param world: the simulated world (``set_joints``, ``set_positioner_yaw``,
        ``check_collisions``, ``ray_test``).
    :param options: run options.
    :param trigger_source: ``'plan'`` or a callable ``(sample) -> bool`` (e.g. the I/O
        module's scanner trigger).
    :param start_index: first plan pose to move into (resume), ``0 <= k < N``.
    :param speed_limits: joint speed limits ``(6,)`` rad/s (default: the IRB 6700's).
    :param q_home: joints the IK starts from, ``(6,)`` rad (default zeros).
    :raises ExecutionError: on a bad plan, options, start index or trigger source.
    """

    def __init__(self, plan: ScanPlan, layout: Any, laser: Any, tracker: Any, kinematics: Any,
                 world: Any, *, options: Optional[ExecutorOptions] = None,
                 trigger_source: Union[str, TriggerSource] = 'plan', start_index: int = 0,
                 speed_limits: Optional[Sequence[float]] = None,
                 q_home: Optional[Sequence[float]] = None) -> None:
        """Validate the inputs, choose the positioner yaw and build the robot program."""
        self.options = self.options_checked(options)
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
        try:
            pos, quat, kinds, trig, _, _, _, _ = mo._plan_arrays(plan)
        except SimError as exc:
            raise ExecutionError(str(exc)) from exc
        n = pos.shape[0]
        if not (isinstance(start_index, (int, np.integer)) and 0 <= int(start_index) < n):
            raise ExecutionError(f'start index {start_index} out of range: the plan has {n} '
                                 f'poses, allowed 0..{n - 1}')
        self.start_index = int(start_index)
        self.rings = np.asarray(getattr(plan, 'ring_index', np.zeros(n)), dtype=np.int64)
        if self.rings.shape != (n,):
            self.rings = np.zeros(n, dtype=np.int64)
        if speed_limits is None:
            from casescan_scanner_sim.core.robot_model import IRB6700_SPEED_LIMITS
            speed_limits = IRB6700_SPEED_LIMITS
        self.speed_limits = np.asarray(speed_limits, dtype=float)
        self.q_home = np.zeros(6) if q_home is None else np.asarray(q_home, dtype=float)
        self.rng = np.random.default_rng(self.options.seed)
        self._base_inv = tf.invert_transform(np.asarray(layout.robot_base, dtype=float))
        self._mount = np.asarray(layout.scanner_mount, dtype=float)
        self._mount_inv = tf.invert_transform(self._mount)
        # positioner yaw and mount-equivalent poses
        P = tf.pose_matrix(pos, quat)
        yaw_field = getattr(plan, 'positioner_yaw', None)
        if yaw_field is not None and len(yaw_field) > 0:
            yaw = np.asarray(yaw_field, dtype=float)
            source = 'plan'
        elif self.options.positioner_mode == 'follow':
            from casescan_planner.core.cell import positioner_yaw_facing
            yaw = positioner_yaw_facing(P, layout, np.cumsum(kinds != SCAN))
            source = 'follow'
        else:
            yaw = np.full(n, float(getattr(layout, 'yaw', 0.0)))
            source = 'fixed'
        try:
            layout.turntable.check_yaw(yaw, f'positioner yaw ({source})')
        except CellError as exc:
            raise ExecutionError(f'{exc}: the plan cannot run in this cell') from exc
        self.flipped = np.zeros(n, dtype=bool)
        if self.options.mount_flip:
            from casescan_scanner_sim.core.reach import mount_equivalent_poses
            P, self.flipped = mount_equivalent_poses(P, layout, yaw)
        self.yaw = yaw
        self.poses = P
        self.kinds = kinds
        self.trigger_flags = trig
        self._unreachable = self.precheck() if self.options.precheck else []
        self.stats = ExecutionStats(positioner=source)
        skip = self.options.unreachable == 'skip' and bool(self._unreachable)
        exec_plan, self._src, self._original, skipped = self._executed_path(
            plan, P, kinds, trig, yaw, {i for i, _ in self._unreachable} if skip else set())
        self.stats.skipped_scan_moves = skipped
        self.stats.skipped_scan_length = float(sum(
            np.linalg.norm(pos[i] - pos[i - 1]) for i, _ in skipped if i > 0))
        exec_start = int(np.searchsorted(self._src, self.start_index, side='left'))
        exec_start = min(exec_start, len(self._src) - 1)
        try:
            self.program = mo.MotionProgram(exec_plan, self.options.motion, exec_start)
        except SimError as exc:
            raise ExecutionError(str(exc)) from exc
        self.stats.program_duration = self.program.duration
        self._lock = threading.Lock()
        self._pause_reason = ''
        self._pause_protective = False
        self._cancel_reason = ''
        self._q: Optional[np.ndarray] = None
        self._world_yaw: Optional[float] = None
        self._seen_collisions: set = set()
        self._pose_done: set = set()
        self._next_segment = 0
        self._point_debt = 0.0
        self._los: Optional[np.ndarray] = None
        self._los_blockers: Tuple[str, ...] = ()

    def executed_plan(self) -> ScanPlan:
        """Return the plan as this executor runs it: the robot program of the run.

        The plan's poses after the mount flip (:attr:`flipped`: turned half a turn about the
        viewing axis) with the positioner yaw the run uses (the plan's, ``'follow'`` or
        ``'fixed'``: :attr:`ExecutionStats.positioner`) as ``positioner_yaw``; everything
        else is the plan's. Poses left out as unreachable (``unreachable='skip'``) are
        still in it (their detours are the executor's, not the program's).

        :returns: the plan (workpiece frame, scanner poses).
        """
        from dataclasses import replace
        P = self.poses
        return replace(self.plan, positions=P[:, :3, 3].copy(),
                       quaternions=tf.quat_from_matrix(P[:, :3, :3]),
                       positioner_yaw=np.asarray(self.yaw, dtype=float).copy())

    @staticmethod
    def options_checked(options: Optional[ExecutorOptions]) -> ExecutorOptions:
        """Return validated options (defaults when None)."""
        opts = options or ExecutorOptions()
        opts.validate()
        return opts

    # ------------------------------------------------------------------ control
    def pause(self, reason: str, protective: bool = True) -> None:
        """Halt the robot where it is (protective stop or hold) until :meth:`resume`.

        :param reason: why, in words (shown in the feedback).
        :param protective: a protective stop (counted, ``protective_stop`` output high);
            False for a hold (e.g. waiting for the scanner to be ready).
        """
        with self._lock:
            if protective and not (self._pause_reason and self._pause_protective):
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

    # ------------------------------------------------------------------ planning
    def _targets(self, poses: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """``tool0`` targets in ``base_link`` of scanner poses ``(K, 4, 4)`` at yaws ``(K,)``."""
        W = self.layout.world_from_workpiece_batch(yaw)
        return self._base_inv[None] @ W @ poses @ self._mount_inv[None]

    def precheck(self) -> List[Tuple[int, str]]:
        """Reachability of every pose from the start index on (inverse kinematics in the cell).

        :returns: ``[(pose index, reason), ...]`` of the poses without a valid solution.
        """
        first = max(self.start_index - 1, 0)
        _, valid, reason = self.kinematics.classify(
            self._targets(self.poses[first:], self.yaw[first:]))
        return [(first + int(k), str(reason[k]) or 'no inverse kinematics solution')
                for k in np.nonzero(~valid.any(axis=1))[0]]

    def _reachable(self, poses: np.ndarray, yaw: np.ndarray) -> np.ndarray:
        """Whether each pose ``(K, 4, 4)`` at yaw ``(K,)`` has a valid IK solution."""
        _, valid, _ = self.kinematics.classify(self._targets(poses, yaw))
        return valid.any(axis=1)

    def _arc_choice(self, Pa: np.ndarray, Pb: np.ndarray, ya: float, yb: float) -> float:
        """Arc about the workpiece axis from ``Pa`` to ``Pb`` through reachable poses, rad.

        Both ways around are sampled (24 poses each, IK only); the one with fewer
        unreachable samples wins (the shorter one on a tie).
        """
        pa, pb = Pa[:3, 3], Pb[:3, 3]
        if math.hypot(pa[0], pa[1]) < 0.05 or math.hypot(pb[0], pb[1]) < 0.05:
            return 0.0
        short = math.remainder(math.atan2(pb[1], pb[0]) - math.atan2(pa[1], pa[0]),
                               2.0 * math.pi)
        best, best_bad = 0.0, None
        for arc in (short, short - math.copysign(2.0 * math.pi, short)):
            plan = PosePath(np.array([pa, pb]),
                            tf.quat_from_matrix(np.array([Pa[:3, :3], Pb[:3, :3]])),
                            np.array([APPROACH] * 2, dtype=np.uint8),
                            np.zeros(2, bool), np.zeros(2, np.int64), None,
                            arc=np.array([0.0, arc]))
            prog = mo.MotionProgram(plan, self.options.motion, 1)
            smp = prog.sample_many(np.linspace(0.0, prog.duration, 24))
            yy = ya + np.linspace(0.0, 1.0, 24) * (yb - ya)
            bad = int(np.count_nonzero(~self._reachable(smp.pose, yy)))
            if best_bad is None or bad < best_bad:
                best, best_bad = arc, bad
        return best

    def _executed_path(self, plan: Any, P: np.ndarray, kinds: np.ndarray, trig: np.ndarray,
                       yaw: np.ndarray, bad: set
                       ) -> Tuple[PosePath, np.ndarray, np.ndarray, List[Tuple[int, str]]]:
        """Build the path the robot runs: the plan without the ``bad`` poses, transits around.

        :returns: ``(path, source plan index per executed pose, original-pose mask,
            skipped scan moves [(pose index, reason)])``.
        """
        n = P.shape[0]
        reasons = dict(self._unreachable)
        poses: List[np.ndarray] = []
        kk: List[int] = []
        tt: List[bool] = []
        yy: List[float] = []
        arcs: List[float] = []
        src: List[int] = []
        orig: List[bool] = []
        skipped: List[Tuple[int, str]] = []
        d = float(self.options.retreat_distance)

        def add(T: np.ndarray, kind: int, trigger: bool, y: float, s: int, o: bool,
                arc: float = 0.0) -> None:
            poses.append(T)
            kk.append(int(kind))
            tt.append(bool(trigger))
            yy.append(float(y))
            arcs.append(float(arc))
            src.append(int(s))
            orig.append(bool(o))

        def backed(T: np.ndarray, y: float) -> np.ndarray:
            # backed off along the viewing axis; at the edge of the reach (where the back-off
            # point has no solution) the pose itself
            out = T.copy()
            out[:3, 3] = T[:3, 3] - d * T[:3, 2]
            return out if self._reachable(out[None], np.array([y]))[0] else T.copy()

        i = 0
        while i < n:
            if i not in bad:
                add(P[i], kinds[i], trig[i], yaw[i], i, True)
                i += 1
                continue
            j = i
            while j + 1 < n and j + 1 in bad:
                j += 1
            a = i - 1 if i > 0 else None
            b = j + 1 if j + 1 < n else None
            for k in range(i, min(j + 2, n)):
                if kinds[k] == SCAN and trig[k]:
                    why = reasons.get(k) or reasons.get(k - 1) or 'unreachable'
                    culprit = k if k in bad else k - 1
                    skipped.append((k, f'touches unreachable pose {culprit} ({why})'))
            R = None if a is None else backed(P[a], yaw[a])
            if R is not None:
                add(R, RETREAT, False, yaw[a], a, False)
            if b is not None:
                A = backed(P[b], yaw[b])
                arc = 0.0 if R is None else self._arc_choice(R, A, yaw[a], yaw[b])
                add(A, APPROACH, False, yaw[b], b, False, arc)
                add(P[b], APPROACH, False, yaw[b], b, True)
            i = j + 2
        P_exec = np.array(poses)
        path = PosePath(P_exec[:, :3, 3].copy(), tf.quat_from_matrix(P_exec[:, :3, :3]),
                        np.array(kk, dtype=np.uint8), np.array(tt, dtype=bool),
                        self.rings[np.array(src)], np.array(yy), float(plan.speed),
                        float(plan.adjust_time), np.array(arcs))
        return path, np.array(src, dtype=np.int64), np.array(orig, dtype=bool), skipped

    # ------------------------------------------------------------------ world
    def _set_world(self, q: np.ndarray, yaw: float) -> None:
        """Put the world into a state (the turntable only when its yaw changed)."""
        if self._world_yaw is None or yaw != self._world_yaw:
            self.world.set_positioner_yaw(float(yaw))
            self._world_yaw = float(yaw)
        self.world.set_joints(q)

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

    def _ik_nearest(self, T_base_tool0: np.ndarray, q_ref: np.ndarray
                    ) -> Tuple[Optional[np.ndarray], str]:
        res = self.kinematics.inverse_nearest(T_base_tool0, q_ref)
        q = getattr(res, 'q', None)
        return (None if q is None else np.asarray(q, dtype=float)), str(getattr(res, 'reason',
                                                                                ''))

    def _segment_ends(self, upto: int, done_all: bool, q_ref: np.ndarray
                      ) -> List[Tuple[int, str]]:
        """Complete the segments before ``upto`` (and ``upto`` when ``done_all``).

        Each completed segment's end pose is collision-checked.
        """
        new: List[Tuple[int, str]] = []
        last = upto if done_all else upto - 1
        for k in range(self._next_segment, last + 1):
            seg = self.program.segments[k]
            src = int(self._src[seg.pose_index])
            if seg.duration > 0.0:
                end = self.program.sample_many(np.array([seg.t_end]))
                q, _ = self._ik_nearest(self._targets(end.pose, end.yaw)[0], q_ref)
                if q is not None:
                    self._set_world(q, float(end.yaw[0]))
                    new += self._collide(src)
            if seg.kind != mo.KIND_POSITIONER and self._original[seg.pose_index] \
                    and src not in self._pose_done:
                self._pose_done.add(src)
                self.stats.poses_executed += 1
                self.stats.last_completed_index = src
        self._next_segment = max(self._next_segment, last + 1)
        return new

    # ------------------------------------------------------------------ chunks
    def _compute_chunk(self, m0: int, m1: int, first: bool) -> _Chunk:
        """Compute motion frames ``m0 .. m1 - 1`` (program time ``m dt``) in batches."""
        opt = self.options
        dt = 1.0 / opt.frame_rate
        kin = self.kinematics
        t = np.minimum(np.arange(m0, m1) * dt, self.program.duration)
        done = np.nonzero(t >= self.program.duration)[0]
        if done.size:
            t = t[:done[0] + 1]
        batch = self.program.sample_many(t)
        batch.pose_index = self._src[batch.pose_index]
        k_frames = len(batch)
        q_all, valid, reason = kin.classify(self._targets(batch.pose, batch.yaw))
        assert self._q is not None
        q, ok = kin.follow(q_all, valid, self._q)
        for k in np.flatnonzero(~ok):
            self.stats.ik_failures += 1
            key = (int(batch.pose_index[k]), str(reason[k]) or 'no inverse kinematics '
                   'solution')
            if key not in self.stats.unreachable:
                self.stats.unreachable.append(key)
        # joint speeds between consecutive frames (the first frame of the run has none)
        q_prev = np.vstack([self._q[None], q])
        speed = np.abs(np.diff(q_prev, axis=0)) / dt
        if first:
            speed[0] = 0.0
        self.stats.joint_speed_violations += speed_violations(
            speed, self.speed_limits, batch.t, batch.pose_index)
        T_world_s = np.asarray(self.layout.robot_base)[None] @ kin.forward(q) \
            @ self._mount[None]
        W = self.layout.world_from_workpiece_batch(batch.yaw)
        T_ws = np.linalg.inv(W) @ T_world_s
        # tracker: volume and facing for all frames, lines of sight every tracker_stride
        pts, nrm, inside, facing = self.tracker.geometry_many(T_world_s)
        test = inside & facing
        tracked = np.zeros(k_frames, dtype=bool)
        n_vis = np.zeros(k_frames, dtype=np.int64)
        reasons: List[str] = [''] * k_frames
        collisions: List[List[Tuple[int, str]]] = [[] for _ in range(k_frames)]
        stride_t = int(opt.tracker_stride)
        stride_c = int(opt.collision_stride)
        min_t = int(self.tracker.min_targets)
        for k in range(k_frames):
            m = m0 + k
            do_los = self._los is None or k == 0 or m % stride_t == 0
            do_coll = m % stride_c == 0
            if do_los or do_coll:
                self._set_world(q[k], float(batch.yaw[k]))
            if do_los:
                self._los, self._los_blockers = self.tracker.line_of_sight(
                    pts[k], nrm[k], test[k], self.world)
            if do_coll:
                collisions[k] += self._collide(int(batch.pose_index[k]))
            vis = test[k] & self._los
            n_vis[k] = int(np.count_nonzero(vis))
            tracked[k] = n_vis[k] >= min_t
            if not tracked[k]:
                from casescan_scanner_sim.core.tracker import TrackerVisibility
                reasons[k] = TrackerVisibility(vis, inside[k], facing[k], self._los,
                                               self._los_blockers, pts[k], False).reason()
        # laser: frames in triggered scan moves with the scanner tracked
        points: List[Optional[Any]] = [None] * k_frames
        meas = np.nonzero((batch.kind == SCAN) & batch.trigger & tracked & ok)[0]
        per_frame = opt.point_rate / opt.frame_rate
        counts = np.zeros(k_frames, dtype=np.int64)
        for k in meas:
            self._point_debt += per_frame
            counts[k] = int(self._point_debt)
            self._point_debt -= counts[k]
        for n_rays in np.unique(counts[meas]):
            if n_rays <= 0:
                continue
            sel = meas[counts[meas] == n_rays]
            for a in range(0, sel.size, int(opt.batch_frames)):
                part = sel[a:a + int(opt.batch_frames)]
                frames = self.laser.scan_frames(T_ws[part], int(n_rays), self.rng,
                                                noise=opt.noise)
                for k, fr in zip(part, frames):
                    points[k] = fr
        self._q = q[-1].copy()
        measured = self.tracker.measure_many(T_ws, self.rng, noise=opt.noise)
        return _Chunk(batch, q, T_ws, tracked, n_vis, reasons, points, collisions, measured)

    # ------------------------------------------------------------------ run
    def frames(self) -> Iterator[FrameResult]:
        """Run the plan; yield one :class:`FrameResult` per simulated frame.

        The generator ends when the program is complete, canceled or aborted; the outcome
        is in :attr:`stats`.
        """
        opt = self.options
        dt = 1.0 / opt.frame_rate
        stats = self.stats
        stats.unreachable = list(self._unreachable)
        if stats.unreachable and opt.unreachable == 'abort':
            listed = ', '.join(f'{i} ({r})' for i, r in stats.unreachable[:5])
            more = len(stats.unreachable) - 5
            stats.state = ABORTED
            stats.message = (f'{len(stats.unreachable)} plan poses are unreachable: '
                             f'{listed}' + (f' and {more} more' if more > 0 else ''))
            return
        start = self.program.sample_many(np.array([0.0]))
        q0, reason = self._ik_nearest(self._targets(start.pose, start.yaw)[0], self.q_home)
        if q0 is None:
            stats.state = ABORTED
            stats.message = (f'start pose {int(self._src[start.pose_index[0]])} unreachable: '
                             f'{reason}')
            return
        self._q = q0
        self._set_world(q0, float(start.yaw[0]))
        tracker_phase = 0.0
        hb_period = 1.0 / opt.heartbeat_rate
        next_hb = 0.0
        hb_bit = False
        was_tracked = True
        frame = 0
        m_next = 0
        chunk: Optional[_Chunk] = None
        empty3 = np.zeros((0, 3), np.float32)
        empty1 = np.zeros(0, np.float32)
        empty_line = np.zeros(0, np.uint16)
        message = 'started' if self.start_index == 0 else f'resumed at pose {self.start_index}'
        if stats.skipped_scan_moves:
            message += (f'; {len(stats.skipped_scan_moves)} scan moves skipped '
                        f'({len(stats.unreachable)} unreachable poses)')
        cur: Optional[tuple] = None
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
            paused = bool(pause_reason) and cur is not None
            fresh = False
            if not paused:
                if chunk is None or chunk.next >= len(chunk.batch):
                    chunk = self._compute_chunk(m_next, m_next + int(opt.batch_frames),
                                                m_next == 0)
                    m_next += len(chunk.batch)
                k = chunk.next
                chunk.next += 1
                cur = (chunk, k)
                fresh = True
            assert cur is not None
            ch, k = cur
            sample = ch.batch.sample(k)
            if fresh:
                new_coll += ch.collisions[k]
                new_coll += self._segment_ends(int(sample.segment), sample.finished, ch.q[k])
            tracked = bool(ch.tracked[k])
            triggered = bool(self._trigger(sample)) and not paused
            measuring = triggered and tracked
            in_scan = (not paused and sample.kind == SCAN and sample.trigger)
            if in_scan:
                stats.scan_time += dt
                if tracked:
                    stats.tracked_scan_time += dt
                elif was_tracked:
                    stats.tracking_losses += 1
                    message = f'tracking lost at pose {sample.pose_index}: {ch.reasons[k]}'
                was_tracked = tracked
            else:
                was_tracked = True
            points, inten, line = empty3, empty1, empty_line
            scan = ch.points[k] if fresh else None
            if measuring and scan is not None and len(scan.points):
                points, inten, line = scan.points, scan.intensity, scan.line
                stats.points += int(len(points))
                stats.point_frames += 1
            T_ws = ch.T_ws[k]
            measured = None
            tracker_phase += dt * float(self.tracker.rate)
            if tracker_phase >= 1.0 - 1e-9:
                tracker_phase -= math.floor(tracker_phase + 1e-9)
                if tracked:
                    measured = ch.measured[k] if fresh else \
                        self.tracker.measure(T_ws, self.rng, noise=opt.noise)
            heartbeat = None
            if sim_time >= next_hb - 1e-12:
                hb_bit = not hb_bit
                heartbeat = hb_bit
                next_hb += hb_period
            if new_coll:
                message = f'collision at pose {new_coll[0][0]}: {new_coll[0][1]}'
            stats.frames += 1
            stats.simulated_duration = sim_time
            stats.motion_time = sample.t
            yield FrameResult(
                index=frame, sim_time=sim_time, motion_time=sample.t, sample=sample,
                joints=ch.q[k].copy(), yaw=sample.yaw, scanner_pose=T_ws, tracked=tracked,
                visible_targets=int(ch.n_visible[k]), measured_pose=measured,
                triggered=triggered, measuring=measuring, points=points, intensity=inten,
                line=line, ring=int(self.rings[sample.pose_index]), new_collisions=new_coll,
                paused=paused, pause_reason=pause_reason if paused else '',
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
        if s.skipped_scan_moves:
            parts.append(f'{len(s.skipped_scan_moves)} scan moves skipped '
                         f'({s.skipped_scan_length:.2f} m)')
        if s.joint_speed_violations:
            parts.append(f'{len(s.joint_speed_violations)} joint speed violations')
        return '; '.join(parts)
