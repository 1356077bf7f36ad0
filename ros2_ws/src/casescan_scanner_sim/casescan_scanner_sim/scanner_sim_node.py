"""ROS 2 node ``casescan_scanner_sim``: executes scan plans in the simulated cell.

Thin wrapper over :mod:`casescan_scanner_sim.core`: parameters, topics, the
``execute_scan`` action and the ``sim/snapshot`` service. The simulation loop runs inside
the action's execute callback (a thread of the multi-threaded executor), so
subscriptions, services and cancel requests stay responsive; every topic is published from
that loop while a goal runs, and from one idle thread otherwise (a lock guards the shared
heartbeat and clock publishers).

The cell as a frame tree (:mod:`casescan_scanner_sim.core.scene`): ``/tf_static`` and
``robot_description`` (latched) whenever the cell or the frame parameters change, ``/tf``
(robot links and positioner base -> workpiece) with every ``joint_states`` message and once
a second while idle.
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from typing import Any, Callable, List, Optional, Tuple

import numpy as np

from casescan_msgs.action import ExecuteScan
from casescan_msgs.msg import IoState, ScanPlan, ScanProgress
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

from casescan_common.core.params import ParamSpec
from casescan_common.node import run_node
from casescan_common.params import declare_parameters
from casescan_planner.conversions import SCANNER_FIELDS, plan_from_msg
from casescan_planner.core.kinds import SCAN
from casescan_planner.core.plan import ScanPlan as ScanPlanCore
from casescan_planner.core.scanner import paper_scanner
from casescan_planner.core.cell import CellLayout, cell_or_default
from casescan_planner.errors import CellError, PlannerError
from casescan_scanner_sim import conversions as cv
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core import motion as mo
from casescan_scanner_sim.core.intake import cell_note, plan_refusal
from casescan_scanner_sim.core.robot_model import JOINT_NAMES, build_urdf
from casescan_scanner_sim.core.scene import CellScene, SceneFrames
from casescan_scanner_sim.core.tracker import TrackerModel
from casescan_scanner_sim.errors import SceneError, SimError

NODE_NAME = 'casescan_scanner_sim'
#: The largest point_rate: the paper's scanner (defined in the planner core).
_PAPER_SCANNER = paper_scanner()
TRIGGER_SOURCES = ('io', 'plan')

#: Period of the idle loop (/clock, heartbeat, sim/status while no goal runs), s (wall).
IDLE_PERIOD = 0.05

#: Parameters that need the world (casing mesh, cell, tracker) to be rebuilt.
_WORLD_PREFIXES = ('casing.', 'cell_file', 'tracker.')
#: Parameters of the frame tree (/tf_static, robot_description; rebuilt at once when idle).
_SCENE_PREFIXES = ('cell_file', 'frames.')
_SCENE_NAMES = ('frame_id',)
#: Wall period of /tf while idle (the last state), so viewers show the cell between goals, s.
IDLE_TF_PERIOD = 1.0


def _parameter_table() -> Tuple[ParamSpec, ...]:
    """Return the simulator's parameters (the cell comes from ``cell_file``)."""
    specs: list[ParamSpec] = []

    def fl(name: str, value: float, lo: float, hi: float, text: str) -> None:
        specs.append(ParamSpec(name, float(value), text, (float(lo), float(hi))))

    def it(name: str, value: int, lo: int, hi: int, text: str) -> None:
        specs.append(ParamSpec(name, int(value), text, (int(lo), int(hi))))

    def other(name: str, value: Any, text: str, choices: Tuple[str, ...] = ()) -> None:
        specs.append(ParamSpec(name, value, text, choices=choices))

    fl('time_scale', 1.0, 0.0, 1000.0,
       '1 = real time, k = k x real time, 0 = as fast as possible')
    specs.append(ParamSpec(
        'clock_start', 0.0, 'simulated time at start-up, s since the epoch (0 = the wall '
        'clock); a restarted simulator given the last /clock time continues the time line',
        (0.0, 2.0e9), read_only=True))
    other('trigger_source', 'io', "scanner trigger: 'io' (io/scanner/trigger) or 'plan' "
          '(the plan trigger flags, standalone runs)', TRIGGER_SOURCES)
    fl('frame_rate', 60.0, 1.0, 1000.0, 'simulation frames per second, Hz')
    fl('point_rate', 60000.0, 1.0, _PAPER_SCANNER.point_rate,
       'scanner measurements per second')
    it('points_qos_depth', 1000, 1, 10000, 'keep-last depth of the points topic (reliable)')
    other('noise', True, 'add scanner and tracker noise')
    other('positioner.mode', 'follow', "plans without positioner_yaw: 'follow' (the "
          'turntable presents every scan move to the robot, turning during adjustments, '
          "rises and approaches only) or 'fixed' (the casing stays at the cell's turntable home, "
          'the paper set-up; unreachable poses are then reported and skipped)',
          tuple(ex.POSITIONER_MODES))
    other('unreachable', 'skip', "unreachable plan poses: 'skip' (leave them and the scan "
          'moves touching them out, retreat and approach around them, report them in the '
          "result) or 'abort' (refuse to run the plan)", tuple(ex.UNREACHABLE_MODES))
    it('tracker_stride', 3, 1, 1000, 'tracker line-of-sight test every N frames (volume '
       'and facing every frame)')
    it('batch_frames', 30, 1, 1000, 'frames computed per batch (IK, tracker, laser)')
    fl('state_rate', 60.0, 0.0, 1000.0, 'scanner_pose and joint_states rate in simulated '
       'time, Hz (0 = every frame); bounds the DDS load when time_scale is 0')
    fl('collision_margin', 0.005, 0.0, 0.5, 'collision clearance margin, m')
    it('collision_stride', 6, 1, 10000, 'collision check every N frames (and at '
       'every segment end)')
    other('frame_id', 'workpiece', 'frame of points, scanner_pose and plans (the workpiece '
          'frame of /tf)')
    other('frames.world', 'world', 'fixed frame of the cell: /tf_static parent of the robot '
          'base, the positioner base and the tracker')
    other('frames.positioner', 'positioner_base', 'frame of the positioner base (/tf_static); '
          'its child on /tf is the workpiece (turntable yaw)')
    other('frames.tracker', 'tracker', 'frame of the optical tracker (/tf_static)')
    other('frames.robot_prefix', '', 'prefix of the robot link frames on /tf and /tf_static '
          "(as robot_state_publisher's frame_prefix, e.g. 'robot1/'); '' = the URDF link names")
    other('publish_tf', True, 'publish /tf at the state rate (robot links from the joint '
          'values, positioner base -> workpiece from the turntable yaw); /tf_static and '
          'robot_description are published in any case')
    fl('heartbeat_rate', 10.0, 1.0, 100.0, 'robot heartbeat messages per second, Hz')
    fl('heartbeat_stall_limit', 3.0, 0.1, 60.0,
       'the heartbeat stops when the simulation loop made no progress for this long, s '
       '(wall clock)')
    fl('feedback_rate', 4.0, 0.1, 50.0, 'action feedback and sim/status rate (wall), Hz')
    fl('trigger_wait', 0.5, 0.0, 5.0,
       "trigger_source 'io', time_scale != 1: at the start of a scan move, hold simulated "
       'time until the io trigger rises, at most this long (wall), s; 0 = never hold')
    other('wait_for_ready', True, "trigger_source 'io': hold the robot while the io "
          'module is DISARMED (after a fault reset, before arming)')
    fl('transit_speed', mo.DEFAULT_TRANSIT_SPEED, 0.001, 2.0,
       'speed of rises, approaches and retreats, m/s')
    fl('accel', mo.DEFAULT_ACCEL, 0.01, 10.0, 'acceleration limit of linear moves, m/s^2')
    fl('casing.mesh_spacing', 0.01, 0.001, 0.1, "grid spacing of the simulated mesh of a "
       "plan's parametric casing, m (the casing itself comes from the plan)")
    other('cell_file', '', "cell file (YAML, docs/cells.md): robot, positioner, tracker, "
          "scanner mount, obstacles; '' = the default cell (casescan_bringup/config/"
          'cell.yaml)')
    fl('tracker.sigma_position', 3e-5, 0.0, 0.01, 'tracker position noise, m')
    fl('tracker.sigma_orientation', 5e-6, 0.0, 0.01, 'tracker orientation noise, rad')
    it('seed', -1, -1, 2 ** 31 - 1, 'random seed, -1 = random')
    other('snapshot_dir', '/tmp/casescan_snapshots', 'directory of sim/snapshot PNGs')
    other('program_dir', '', "directory the robot program of every goal is written to (the "
          "plan as executed: mount flip and positioner yaw applied): <module>.mod (RAPID, "
          "this cell) and plan.json; '' = off")
    return tuple(specs)


#: The simulator's parameters (declared from this table; docs/parameters/scanner_sim_node.md
#: is generated from it: python tools/gen_param_docs.py).
PARAMETERS = _parameter_table()


def executor_options(param: Callable[[str], Any], layout: CellLayout) -> ex.ExecutorOptions:
    """Return the executor options of a goal from the simulator's parameters.

    :param param: the value of a parameter by name (the node's, or a params file's values
        over the :data:`PARAMETERS` defaults, as the session benchmark runs the core).
    :param layout: the cell (its turntable's speed limits).
    :returns: the options.
    """
    seed = int(param('seed'))
    return ex.ExecutorOptions(
        frame_rate=float(param('frame_rate')), point_rate=float(param('point_rate')),
        noise=bool(param('noise')), collision_margin=float(param('collision_margin')),
        collision_stride=int(param('collision_stride')),
        heartbeat_rate=float(param('heartbeat_rate')),
        unreachable=str(param('unreachable')),
        positioner_mode=str(param('positioner.mode')),
        tracker_stride=int(param('tracker_stride')),
        batch_frames=int(param('batch_frames')),
        seed=None if seed < 0 else seed,
        motion=mo.cell_motion(layout, accel=float(param('accel')),
                              transit_speed=float(param('transit_speed'))))


class ScannerSimNode(Node):
    """The simulator node (see the module docstring and SPEC section 4)."""

    def __init__(self) -> None:
        """Declare parameters, build the simulated cell, create topics and servers."""
        super().__init__(NODE_NAME)
        declare_parameters(self, PARAMETERS)
        self._lock = threading.Lock()
        self._pub_lock = threading.Lock()
        # the heartbeat state has its own lock, so the heartbeat thread never waits for the
        # loop's publishing (a real controller's heartbeat does not depend on the scanner's
        # data link either)
        self._hb_lock = threading.Lock()
        self._stop = threading.Event()
        self._busy = False
        # the one way a plan comes in besides a goal's own: the latest scan_plan message
        self._latest_plan: Optional[ScanPlanCore] = None
        self._latest_plan_source = ''
        self._io_trigger = False
        self._io_state: Optional[IoState] = None
        self._io_state_wall = 0.0
        self._world_dirty = True
        self._sim: Optional[dict] = None
        self._sim_error = ''
        self._hb_bit = False
        self._hb_wall = 0.0
        self._clock_s = float(self._p('clock_start')) or time.time()
        self._clock_wall = time.monotonic()
        self._executor_run: Optional[ex.ScanExecutor] = None

        sub_group = MutuallyExclusiveCallbackGroup()
        action_group = ReentrantCallbackGroup()
        latched = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        points_qos = QoSProfile(depth=int(self._p('points_qos_depth')),
                                history=HistoryPolicy.KEEP_LAST,
                                reliability=ReliabilityPolicy.RELIABLE)
        self._pub_points = self.create_publisher(PointCloud2, 'points', points_qos)
        self._pub_pose = self.create_publisher(PoseStamped, 'scanner_pose', 10)
        self._pub_joints = self.create_publisher(JointState, 'joint_states', 10)
        self._pub_status = self.create_publisher(ScanProgress, 'sim/status', reliable)
        self._pub_clock = self.create_publisher(Clock, '/clock', 10)
        self._pub_running = self.create_publisher(Bool, 'io/robot/program_running', reliable)
        self._pub_scan = self.create_publisher(Bool, 'io/robot/scan_active', reliable)
        self._pub_pstop = self.create_publisher(Bool, 'io/robot/protective_stop', reliable)
        self._pub_hb = self.create_publisher(Bool, 'io/robot/heartbeat', reliable)
        self._pub_tracking = self.create_publisher(Bool, 'io/tracker/tracking', reliable)
        # the scene, with the QoS of tf2_ros' broadcasters and robot_state_publisher
        self._pub_tf = self.create_publisher(TFMessage, '/tf', QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self._pub_tf_static = self.create_publisher(TFMessage, '/tf_static', latched)
        self._pub_description = self.create_publisher(String, 'robot_description', latched)
        self._scene: Optional[CellScene] = None
        self._tf_encoder: Optional[cv.TfEncoder] = None
        self._scene_dirty = True
        self._state_q = np.zeros(len(JOINT_NAMES))
        self._state_yaw = 0.0
        self._tf_wall = 0.0
        self._outputs: dict = {}

        self.create_subscription(ScanPlan, 'scan_plan', self._on_plan, latched,
                                 callback_group=sub_group)
        self.create_subscription(Bool, 'io/scanner/trigger', self._on_trigger, latched,
                                 callback_group=sub_group)
        self.create_subscription(IoState, 'io/state', self._on_io_state, reliable,
                                 callback_group=sub_group)
        self.create_service(Trigger, 'sim/snapshot', self._on_snapshot,
                            callback_group=sub_group)
        self._action = ActionServer(
            self, ExecuteScan, 'execute_scan', execute_callback=self._execute,
            goal_callback=self._on_goal, cancel_callback=self._on_cancel,
            callback_group=action_group)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._hb_sim = -1e9
        self._status_wall = 0.0
        # One thread keeps the cell's clock: idle, it publishes /clock, the heartbeat and
        # sim/status (no executor timer: waking a MultiThreadedExecutor at 50 Hz cost about
        # 6 % of a core); while a goal executes it sends the robot controller's heartbeat on
        # its own (wall clock), so a slow simulation batch does not look like a dead
        # controller to the io node's watchdog; a simulation loop that makes no progress for
        # heartbeat_stall_limit s does.
        self._loop_wall = time.monotonic()
        self._hb_thread = threading.Thread(target=self._clock_worker, daemon=True,
                                           name='cell_clock')
        self._build_scene()
        self._hb_thread.start()
        try:
            cell = self._layout()
            cell_text = f'cell {cell.identity}'
        except CellError as exc:
            self._sim_error = f'cannot build the simulated cell: {exc}'
            cell_text = 'NO usable cell'
            self.get_logger().error(self._sim_error)
        self._set_outputs(program_running=False, scan_active=False, protective_stop=False,
                          tracking=False, force=True)
        self.get_logger().info(
            f'ready: trigger_source={self._p("trigger_source")}, time_scale='
            f'{self._p("time_scale")}, point_rate={self._p("point_rate")}, {cell_text}; the '
            'casing and scanner come with each plan')

    # ------------------------------------------------------------------ parameters
    def _p(self, name: str) -> Any:
        """Return the current value of a parameter."""
        return self.get_parameter(name).value

    def _on_set_parameters(self, params: List[Parameter]) -> SetParametersResult:
        """Validate parameter changes (ranges are enforced by the descriptors)."""
        world_change = scene_change = False
        for p in params:
            v = p.value
            if p.name == 'trigger_source' and v not in TRIGGER_SOURCES:
                return SetParametersResult(successful=False,
                                           reason="trigger_source must be 'io' or 'plan'")
            if p.name == 'positioner.mode' and v not in ex.POSITIONER_MODES:
                return SetParametersResult(successful=False,
                                           reason="positioner.mode must be 'follow' or 'fixed'")
            if p.name == 'unreachable' and v not in ex.UNREACHABLE_MODES:
                return SetParametersResult(successful=False,
                                           reason="unreachable must be 'skip' or 'abort'")
            if isinstance(v, float) and not math.isfinite(v):
                return SetParametersResult(successful=False,
                                           reason=f'{p.name} must be finite, got {v}')
            if p.name == 'cell_file':
                try:
                    cell_or_default(str(v))
                except CellError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
                self._sim_error = ''
            if p.name == 'points_qos_depth' and self._busy:
                return SetParametersResult(successful=False,
                                           reason='points_qos_depth applies at start only')
            if p.name.startswith(_WORLD_PREFIXES):
                if self._busy:
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} cannot change during a scan')
                world_change = True
            if p.name.startswith(_SCENE_PREFIXES) or p.name in _SCENE_NAMES:
                if self._busy:
                    return SetParametersResult(successful=False,
                                               reason=f'{p.name} cannot change during a scan')
                scene_change = True
        if scene_change:
            try:
                self._scene_frames({p.name: p.value for p in params})
            except SceneError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            self._scene_dirty = True
        if world_change:
            self._world_dirty = True
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ the cell
    def _layout(self) -> CellLayout:
        """Return the cell description of ``cell_file`` ('' = the default cell).

        :raises CellError: on a bad file (at start; a set of a bad file is refused).
        """
        return cell_or_default(str(self._p('cell_file')))

    def _scene_frames(self, changes: Optional[dict] = None) -> SceneFrames:
        """Frame ids from the parameters (``changes``: values about to be set).

        :raises SceneError: on a bad frame id.
        """
        values = {name: self._p(name) for name in ('frames.world', 'frames.positioner',
                                                   'frames.tracker', 'frames.robot_prefix',
                                                   'frame_id')}
        values.update({k: v for k, v in (changes or {}).items() if k in values})
        return SceneFrames(world=str(values['frames.world']),
                           positioner=str(values['frames.positioner']),
                           tracker=str(values['frames.tracker']),
                           workpiece=str(values['frame_id']),
                           robot_prefix=str(values['frames.robot_prefix']))

    def _build_scene(self) -> None:
        """(Re)build the frame tree; publish /tf_static, robot_description and the state.

        The robot description is the URDF the simulated world loads
        (:func:`~casescan_scanner_sim.core.robot_model.build_urdf` of the cell's mount).
        """
        self._scene_dirty = False
        try:
            layout = self._layout()
            scene = CellScene(layout, build_urdf(layout.scanner_mount), self._scene_frames())
            if scene.joint_names != tuple(JOINT_NAMES):
                raise SceneError(f'robot description joints {scene.joint_names} are not the '
                                 f'joints of the kinematics {tuple(JOINT_NAMES)}')
        except (SimError, ValueError) as exc:
            self.get_logger().error(f'cannot build the frame tree (/tf): {exc}')
            return
        encoder = cv.TfEncoder(scene.dynamic_frames())
        stamp = cv.time_msg(self._clock_s)
        with self._pub_lock:
            self._scene, self._tf_encoder = scene, encoder
            self._state_yaw = float(layout.yaw) if self._sim is None else self._state_yaw
            self._publish(self._pub_description, cv.robot_description_msg(scene.urdf))
            self._publish(self._pub_tf_static, cv.tf_msg(scene.static_transforms(), stamp))
        self._publish_state_tf(self._clock_s)

    def _publish_state_tf(self, stamp_s: float, q: Optional[np.ndarray] = None,
                          yaw: Optional[float] = None) -> None:
        """Publish /tf of a state (default: the last one), stamped ``stamp_s``."""
        if q is not None:
            self._state_q, self._state_yaw = q, float(yaw if yaw is not None else 0.0)
        scene, encoder = self._scene, self._tf_encoder
        if scene is None or encoder is None or not bool(self._p('publish_tf')):
            return
        self._tf_wall = time.monotonic()
        trans, quats = scene.dynamic(self._state_q, self._state_yaw)
        self._publish(self._pub_tf, encoder.encode(stamp_s, trans, quats))

    def _build_sim(self, plan: ScanPlanCore) -> bool:
        """Have the simulated cell ready for a plan: its casing, its scanner, this cell.

        The world, laser and tracker are kept while the cell, the plan's casing and scanner
        and the simulation parameters stay the same (a new casing costs its mesh, a
        PyBullet world and a laser scene).

        :param plan: an accepted plan (:func:`~.core.intake.plan_refusal` said '').
        :returns: whether the cell is usable; the reason is kept in ``_sim_error``.
        """
        from casescan_scanner_sim.core.kinematics import OPWKinematics
        from casescan_scanner_sim.core.laser import LaserScanner
        from casescan_scanner_sim.core.world import SimWorld
        try:
            layout = self._layout()
        except CellError as exc:
            self._sim_error = f'cannot build the simulated cell: {exc}'
            return False
        scanner = plan.scanner
        key = (layout.identity.sha256, plan.casing.identity.sha256,
               tuple(float(getattr(scanner, f)) for f in SCANNER_FIELDS),
               float(self._p('casing.mesh_spacing')), float(self._p('frame_rate')),
               float(self._p('tracker.sigma_position')),
               float(self._p('tracker.sigma_orientation')))
        if not self._world_dirty and self._sim is not None and self._sim['key'] == key:
            return True
        old = self._sim
        self._sim = None
        if old is not None:
            old['world'].close()
        try:
            mesh = plan.casing.mesh(float(self._p('casing.mesh_spacing')))
            world = SimWorld(layout, mesh)
            try:
                laser = LaserScanner(mesh, scanner, frame_rate=float(self._p('frame_rate')))
            except SimError as exc:
                world.close()
                raise SimError(f"the plan's scanner cannot be simulated: {exc}") from exc
            if laser.native_error:
                self.get_logger().warning(
                    f'laser on the slower numpy/embreex path: {laser.native_error}')
            tracker = TrackerModel.from_cell(
                layout, sigma_position=float(self._p('tracker.sigma_position')),
                sigma_orientation=float(self._p('tracker.sigma_orientation')))
            self._sim = dict(layout=layout, world=world, laser=laser, tracker=tracker,
                             kinematics=OPWKinematics(), mesh=mesh, key=key)
            self._world_dirty = False
            self._sim_error = ''
            self.get_logger().info(f'simulated cell {layout.identity} built for casing '
                                   f'{plan.casing.identity}')
            return True
        except (SimError, ValueError, OSError) as exc:
            self._sim_error = f'cannot build the simulated cell: {exc}'
            self.get_logger().error(self._sim_error)
            return False

    def _refusal(self, plan: ScanPlanCore) -> str:
        """Why this simulator does not run ``plan`` ('' = it does), see ``core/intake.py``."""
        try:
            layout = self._layout()
        except CellError as exc:
            return f'no usable cell: {exc}'
        return plan_refusal(plan, layout, float(self._p('point_rate')))

    # ------------------------------------------------------------------ inputs
    def _on_plan(self, msg: ScanPlan) -> None:
        """Keep the latest plan of ``scan_plan`` (a refused one leaves no plan, and why)."""
        try:
            plan: Optional[ScanPlanCore] = plan_from_msg(msg)
            source = f'scan_plan ({len(msg.poses)} poses, {msg.method})'
        except PlannerError as exc:
            plan, source = None, f'scan_plan refused ({exc})'
        if plan is not None and len(plan):
            reason = self._refusal(plan)
            if reason:
                plan, source = None, f'scan_plan refused ({reason})'
        with self._lock:
            self._latest_plan, self._latest_plan_source = plan, source
        if plan is not None:  # rclpy: one severity per logging call site
            self.get_logger().info(f'received {source}')
            if len(plan) and not self._busy:
                self._build_sim(plan)           # ready before the goal comes
        else:
            self.get_logger().error(f'received {source}')

    def _on_trigger(self, msg: Bool) -> None:
        self._io_trigger = bool(msg.data)

    def _io_trigger_source(self, scale: float) -> Any:
        """Return the executor's trigger callable for ``trigger_source`` ``'io'``.

        The real chain (scan_active out, io module latency, trigger in) answers within
        milliseconds of real time; faster than real time that would cost a large share of
        every scan move's simulated start. So at the first sample of a scan move the
        callable raises ``scan_active`` at once and holds simulated time until the trigger
        rises (at most ``trigger_wait`` s of wall time, once per move), as a robot program
        that waits for the scanner-ready input before it moves. Nothing is held at
        ``time_scale`` 1 or when the io module is not ARMED/ACQUIRING.

        While it holds, ``/clock`` goes on (1 ms of simulated time per ms of wall time, up
        to just before the frame being computed): an io node on ``use_sim_time`` runs its
        debounce and switching latency on that clock, so the trigger it raises can arrive
        (7 ms with the defaults, less than one 60 Hz frame).

        :param scale: the goal's time scale (0 = as fast as possible).
        :returns: ``(sample) -> bool``.
        """
        held = {'segment': -1}
        ready = (IoState.STATE_ARMED, IoState.STATE_ACQUIRING)
        frame = 1.0 / float(self._p('frame_rate'))

        def trigger(sample: Any) -> bool:
            if self._io_trigger:
                return True
            wait = float(self._p('trigger_wait'))
            seg = int(sample.segment)
            state = self._io_state.state if self._io_state is not None else None
            if (wait <= 0.0 or scale == 1.0 or sample.kind != SCAN
                    or not sample.trigger or held['segment'] == seg or state not in ready):
                return False
            held['segment'] = seg
            self._set_outputs(program_running=True, scan_active=True)
            deadline = time.monotonic() + wait
            clock = self._clock_s                  # the stamp of the frame before this one
            limit = clock + 0.999 * frame
            while not self._io_trigger and time.monotonic() < deadline \
                    and not self._stop.is_set():
                if clock < limit:
                    clock = min(limit, clock + 0.001)
                    with self._pub_lock:
                        self._publish(self._pub_clock, cv.clock_msg(clock))
                time.sleep(0.001)
            self._loop_wall = time.monotonic()
            return self._io_trigger
        return trigger

    def _on_io_state(self, msg: IoState) -> None:
        self._io_state = msg
        self._io_state_wall = time.monotonic()

    def _on_snapshot(self, request: Trigger.Request, response: Trigger.Response
                     ) -> Trigger.Response:
        if self._sim is None:
            response.success, response.message = False, self._sim_error or (
                'no simulated cell yet: it is built for the casing of the first plan')
            return response
        directory = str(self._p('snapshot_dir'))
        try:
            os.makedirs(directory, exist_ok=True)
            path = os.path.join(directory, time.strftime('cell_%Y%m%d_%H%M%S') +
                                f'_{int(time.time() * 1000) % 1000:03d}.png')
            with self._lock:
                self._sim['world'].render_png(path)
            response.success, response.message = True, path
        except (SimError, OSError, ValueError) as exc:
            response.success, response.message = False, f'snapshot failed: {exc}'
        return response

    # ------------------------------------------------------------------ outputs
    def _publish(self, pub: Any, msg: Any) -> None:
        """Publish, ignoring errors once the context is shutting down."""
        try:
            pub.publish(msg)
        except Exception:  # noqa: BLE001 - rclpy raises various errors after shutdown
            if self.context.ok() and not self._stop.is_set():
                raise

    def _set_outputs(self, force: bool = False, **values: bool) -> None:
        """Publish robot/tracker outputs to the io node on change (or when forced)."""
        pubs = {'program_running': self._pub_running, 'scan_active': self._pub_scan,
                'protective_stop': self._pub_pstop, 'tracking': self._pub_tracking}
        with self._pub_lock:
            for name, value in values.items():
                if force or self._outputs.get(name) != bool(value):
                    self._outputs[name] = bool(value)
                    self._publish(pubs[name], Bool(data=bool(value)))

    def _heartbeat(self, bit: Optional[bool] = None) -> None:
        """Send one robot heartbeat.

        :param bit: the bit the executor scheduled (at ``heartbeat_rate`` of simulated time,
            always sent: dropping one would open a gap in simulated time when the loop
            catches up after a slow frame); None = toggle (idle, rate-limited to 100 Hz wall).
        """
        now = time.monotonic()
        with self._hb_lock:
            if bit is None and now - self._hb_wall < 0.01:
                return
            gap = now - self._hb_wall
            if self._busy and self._hb_wall > 0.0 and gap > 1.0:
                self.get_logger().warning(
                    f'robot heartbeat delayed: {gap:.2f} s since the last one (simulation loop '
                    f'last progressed {now - self._loop_wall:.2f} s ago)')
            self._hb_wall = now
            self._hb_bit = (not self._hb_bit) if bit is None else bit
            self._publish(self._pub_hb, Bool(data=self._hb_bit))

    def _clock_worker(self) -> None:
        """Idle ticks (:meth:`_idle_period`); heartbeats at ``heartbeat_rate`` (wall) in a goal."""
        while not self._stop.is_set():
            period = 1.0 / float(self._p('heartbeat_rate'))
            if not self._busy:
                self._stop.wait(self._idle_period())
                if self._stop.is_set():
                    return
                try:
                    self._idle_tick()
                except Exception as exc:  # noqa: BLE001 - the loop must outlive one bad tick
                    if self._stop.is_set() or not self.context.ok():
                        return
                    self.get_logger().error(f'idle tick failed: {exc!r}',
                                            throttle_duration_sec=5.0)
                continue
            self._stop.wait(period / 2.0)
            if not self._busy or self._stop.is_set():
                continue
            now = time.monotonic()
            alive = now - self._loop_wall < float(self._p('heartbeat_stall_limit'))
            if alive and now - self._hb_wall >= period:
                try:
                    self._heartbeat()
                except Exception:  # noqa: BLE001 - the context may be shutting down
                    return

    def _idle_period(self) -> float:
        """Wall period of the idle tick, s.

        :data:`IDLE_PERIOD` at ``time_scale`` <= 1 (0 runs the idle clock at real time); a
        faster idle clock ticks more often (down to 0.01 s), so one tick advances simulated
        time by at most :data:`IDLE_PERIOD` up to ``time_scale`` 5; never longer than one
        heartbeat period.
        """
        scale = float(self._p('time_scale'))
        period = IDLE_PERIOD / max(scale, 1.0)
        return min(max(period, 0.01), IDLE_PERIOD, 1.0 / float(self._p('heartbeat_rate')))

    def _idle_tick(self) -> None:
        """Idle: /clock, heartbeat at heartbeat_rate of the clock, sim/status at 10 Hz (wall).

        Also the frame tree: rebuilt (and /tf_static republished) after a parameter change,
        and /tf of the last state every :data:`IDLE_TF_PERIOD`.

        The idle clock runs at ``time_scale`` (real time for 0); the heartbeat follows that
        clock so an io node on ``use_sim_time`` sees it at ``heartbeat_rate``.
        """
        if self._busy:
            return
        now = time.monotonic()
        # a starved tick advances the idle clock by at most two periods x scale, so the
        # clock never jumps past the io node's heartbeat watchdog
        elapsed = min(now - self._clock_wall, 2.0 * self._idle_period())
        self._clock_wall = now
        scale = float(self._p('time_scale'))
        self._clock_s += elapsed * (scale if scale > 0 else 1.0)
        if scale != 1.0:
            with self._pub_lock:
                self._publish(self._pub_clock, cv.clock_msg(self._clock_s))
        if self._clock_s - self._hb_sim >= 1.0 / float(self._p('heartbeat_rate')) - 1e-6:
            self._hb_sim = self._clock_s
            self._heartbeat()
        if self._scene_dirty:
            self._build_scene()
        elif now - self._tf_wall >= IDLE_TF_PERIOD:
            with self._pub_lock:
                self._publish_state_tf(self._clock_s)
        if now - self._status_wall < 0.1:
            return
        self._status_wall = now
        st = ScanProgress(state=ScanProgress.STATE_IDLE)
        st.header.stamp = cv.time_msg(self._clock_s)
        plan_text = self._latest_plan_source or 'none'
        st.message = self._sim_error or f'idle; latest plan: {plan_text}'
        self._publish(self._pub_status, st)

    # ------------------------------------------------------------------ action
    def _on_goal(self, goal: ExecuteScan.Goal) -> GoalResponse:
        if self._busy:
            self.get_logger().warn('execute_scan goal rejected: another goal is running '
                                   '(one goal at a time)')
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_cancel(self, goal_handle: Any) -> CancelResponse:
        return CancelResponse.ACCEPT

    def _abort(self, goal_handle: Any, message: str) -> ExecuteScan.Result:
        """Abort a goal with a message (never raises)."""
        self.get_logger().error(f'execute_scan aborted: {message}')
        res = ExecuteScan.Result(success=False, message=message)
        st = ScanProgress(state=ScanProgress.STATE_ABORTED, message=message)
        st.header.stamp = cv.time_msg(self._clock_s)
        self._publish(self._pub_status, st)
        goal_handle.abort()
        return res

    def _execute(self, goal_handle: Any) -> ExecuteScan.Result:
        """Run one goal: validate, build the executor, loop over frames."""
        with self._lock:
            if self._busy:
                goal_handle.abort()
                return ExecuteScan.Result(success=False, message='another goal is running')
            self._loop_wall = time.monotonic()
            self._busy = True
        try:
            return self._run_goal(goal_handle)
        except Exception as exc:  # noqa: BLE001 - a goal must never kill the node
            if self._stop.is_set() or not self.context.ok():
                try:
                    goal_handle.abort()
                except Exception:  # noqa: BLE001
                    pass
                return ExecuteScan.Result(success=False, message='node shutting down')
            self.get_logger().error(f'execute_scan failed: {exc!r}')
            try:
                return self._abort(goal_handle, f'internal error: {exc!r}')
            except Exception:  # noqa: BLE001
                return ExecuteScan.Result(success=False, message=f'internal error: {exc!r}')
        finally:
            self._busy = False
            self._executor_run = None
            try:
                self._set_outputs(program_running=False, scan_active=False,
                                  protective_stop=False)
            except Exception:  # noqa: BLE001 - shutting down
                pass

    def _run_goal(self, goal_handle: Any) -> ExecuteScan.Result:
        goal = goal_handle.request
        if len(goal.plan.poses) > 0:
            try:
                plan = plan_from_msg(goal.plan)
            except PlannerError as exc:
                return self._abort(goal_handle, f'bad plan in the goal: {exc}')
            source = f'goal plan ({len(goal.plan.poses)} poses)'
        else:
            with self._lock:
                plan, source = self._latest_plan, self._latest_plan_source
            if plan is None:
                return self._abort(goal_handle, 'no plan: the goal has no poses and ' + (
                    f'the latest {source}' if source else 'no plan was received on scan_plan'))
        n = len(plan)
        if n == 0:
            return self._abort(goal_handle, f'empty plan ({source}): nothing to execute')
        k = int(goal.start_index)
        if not 0 <= k < n:
            return self._abort(goal_handle, f'start_index {k} out of range: the plan has {n} '
                               f'poses, allowed 0..{n - 1}')
        scale = float(goal.time_scale) if goal.time_scale >= 0.0 else float(
            self._p('time_scale'))
        if not math.isfinite(scale) or scale > 1000.0:
            return self._abort(goal_handle, f'time_scale {goal.time_scale} invalid: allowed '
                               '< 0 (parameter), 0 (as fast as possible) or (0, 1000]')
        reason = self._refusal(plan)
        if reason:
            return self._abort(goal_handle, f'plan refused ({source}): {reason}')
        if not self._build_sim(plan):
            return self._abort(goal_handle, self._sim_error)
        sim = self._sim
        assert sim is not None
        options = executor_options(self._p, sim['layout'])
        io_mode = self._p('trigger_source') == 'io'
        trigger = self._io_trigger_source(scale) if io_mode else 'plan'
        try:
            runner = ex.ScanExecutor(plan, sim['layout'], sim['laser'], sim['tracker'],
                                     sim['kinematics'], sim['world'], options=options,
                                     trigger_source=trigger, start_index=k)
        except SimError as exc:
            return self._abort(goal_handle, str(exc))
        if runner.stats.skipped_scan_moves:
            self.get_logger().warn(
                f'{len(runner._unreachable)} plan poses unreachable '
                f'(positioner {runner.stats.positioner}): skipping '
                f'{len(runner.stats.skipped_scan_moves)} scan moves '
                f'({runner.stats.skipped_scan_length:.2f} m)')
        self._executor_run = runner
        note = cell_note(plan, sim['layout'])
        written = self._write_program(runner, sim['layout'])
        if written:
            note = f'{note}; {written}'
        self.get_logger().info(f'executing {source} from pose {k} (time_scale {scale}); '
                               f'{note}')
        res = self._loop(goal_handle, runner, n, scale, io_mode)
        res.cell_name, res.cell_sha256 = sim['layout'].name, sim['layout'].identity.sha256
        res.message = f'{res.message}; {note}' if res.message else note
        return res

    def _write_program(self, runner: ex.ScanExecutor, layout: CellLayout) -> str:
        """Write the run's robot program into ``program_dir`` (when set).

        :returns: what was written or why not ('' when ``program_dir`` is empty); a failure
            to write does not stop the goal.
        """
        folder = str(self._p('program_dir'))
        if not folder:
            return ''
        from casescan_planner.core.export import write_plan
        try:
            os.makedirs(folder, exist_ok=True)
            executed = runner.executed_plan()
            paths = [write_plan(executed, os.path.join(folder, name), cell=layout)
                     for name in (f'{layout.controller.module}.mod', 'plan.json')]
        except (OSError, PlannerError) as exc:
            self.get_logger().error(f'robot program not written to {folder}: {exc}')
            return f'robot program NOT written: {exc}'
        self.get_logger().info(f'robot program written: {", ".join(paths)}')
        return f'robot program in {folder}'

    def _io_hold(self, io_mode: bool) -> tuple:
        """Whether the io module holds the robot: ``(hold, protective, reason)``."""
        st = self._io_state
        if st is None:
            return False, False, ''
        if st.state == IoState.STATE_FAULT:
            return True, True, (f'protective stop: io module in FAULT ({st.fault_cause or "fault"}'
                                '); waiting for the fault to be reset')
        if io_mode and bool(self._p('wait_for_ready')) and st.state == IoState.STATE_DISARMED:
            return True, False, 'holding: io module DISARMED, waiting for it to be armed'
        return False, False, ''

    def _loop(self, goal_handle: Any, runner: ex.ScanExecutor, n: int, scale: float,
              io_mode: bool) -> ExecuteScan.Result:
        """Run the simulation loop of one goal and return its result."""
        # the per-frame topics go out as serialized messages (see cv.FrameSerializer)
        ser = cv.FrameSerializer(str(self._p('frame_id')), JOINT_NAMES)
        dt = 1.0 / runner.options.frame_rate
        fb_period = 1.0 / float(self._p('feedback_rate'))
        wall0 = time.monotonic()
        # the goal's first frame comes one frame after the last idle /clock, so the clock a
        # trigger hold publishes before it (up to the frame's time) never runs backwards
        clock0 = self._clock_s + dt
        last_fb = -1e9
        state_rate = float(self._p('state_rate'))
        state_period = 1.0 / state_rate if state_rate > 0.0 else 0.0
        next_state = 0.0
        last_paused: Optional[bool] = None
        last: Optional[ex.FrameResult] = None
        hold_reason = ''
        self._loop_wall = time.monotonic()
        for fr in runner.frames():
            self._loop_wall = time.monotonic()
            if self._stop.is_set() or not self.context.ok():
                runner.cancel('node shutting down')
                break
            last = fr
            stamp_s = clock0 + fr.sim_time
            self._clock_s = stamp_s
            with self._pub_lock:
                if scale != 1.0:
                    self._publish(self._pub_clock, ser.clock(stamp_s))
                if fr.points.shape[0]:
                    self._publish(self._pub_points,
                                  ser.cloud(fr.points, fr.intensity, fr.line, stamp_s))
                if fr.sim_time >= next_state - 1e-9:
                    next_state = fr.sim_time + state_period
                    if fr.measured_pose is not None:
                        self._publish(self._pub_pose, ser.pose(fr.measured_pose, stamp_s))
                    self._publish(self._pub_joints, ser.joints(fr.joints, stamp_s))
                    self._publish_state_tf(stamp_s, fr.joints, fr.yaw)
            self._set_outputs(program_running=fr.program_running, scan_active=fr.scan_active,
                              protective_stop=fr.protective_stop, tracking=fr.tracked)
            if fr.heartbeat is not None:
                self._heartbeat(fr.heartbeat)
            elif time.monotonic() - self._hb_wall > 1.0 / float(self._p('heartbeat_rate')):
                self._heartbeat()
            if goal_handle.is_cancel_requested:
                runner.cancel('canceled by the client')
            hold, protective, reason = self._io_hold(io_mode)
            changed = False
            if hold and (not runner.paused or reason != hold_reason):
                runner.pause(reason, protective)
                self.get_logger().warn(reason)
                changed = fr.paused != hold or fr.pause_reason != reason
            elif not hold and hold_reason:
                runner.resume()
                self.get_logger().info('io module ready again: resuming')
            hold_reason = reason if hold else ''
            # a stop or a resumption is reported at once (from the frame where it shows)
            changed = changed or (last_paused is not None and fr.paused != last_paused)
            last_paused = fr.paused
            now = time.monotonic()
            if now - last_fb >= fb_period or changed:
                last_fb = now
                prog = cv.progress_msg(runner.stats, fr, n, cv.time_msg(stamp_s))
                self._publish(self._pub_status, prog)
                goal_handle.publish_feedback(ExecuteScan.Feedback(progress=prog))
            # pacing: simulated time runs at scale x real time; a halted robot is simulated
            # at real time at most even with time_scale 0 (no busy loop while waiting)
            if scale > 0.0:
                delay = wall0 + (fr.sim_time + dt) / scale - time.monotonic()
                if delay > 0.0:
                    self._stop.wait(delay)
                elif delay < -0.05:
                    # behind by more than 50 ms wall (a slow batch): let simulated time slip
                    # instead of catching up in a burst, which would advance /clock past the
                    # io node's heartbeat watchdog before the heartbeats arrive
                    wall0 -= delay + 0.05
            elif fr.paused:
                self._stop.wait(dt)
        stats = runner.stats
        wall = time.monotonic() - wall0
        if self._stop.is_set() or not self.context.ok():
            goal_handle.abort()
            return cv.result_msg(stats, wall, False, 'node shutting down')
        final = cv.progress_msg(stats, last, n, cv.time_msg(self._clock_s))
        self._publish(self._pub_status, final)
        res = cv.result_msg(stats, wall)
        if stats.state == ex.SUCCEEDED:
            goal_handle.succeed()
            self.get_logger().info(stats.message)
        elif stats.state == ex.CANCELED:
            goal_handle.canceled()
            self.get_logger().info(f'execute_scan canceled: {stats.message}')
        else:
            goal_handle.abort()
            self.get_logger().error(f'execute_scan aborted: {stats.message}')
        return res

    def shutdown(self) -> None:
        """Stop a running goal loop and release the simulated cell."""
        self._stop.set()
        self._hb_thread.join(1.0)
        run = self._executor_run
        if run is not None:
            run.cancel('node shutting down')
        deadline = time.monotonic() + 3.0
        while self._busy and time.monotonic() < deadline:
            time.sleep(0.01)
        if self._sim is not None:
            try:
                self._sim['world'].close()
            except SimError:
                pass
            self._sim = None


def main(args: Optional[list] = None) -> int:
    """Entry point of ``ros2 run casescan_scanner_sim scanner_sim_node``.

    :returns: exit code 0 after SIGINT / SIGTERM.
    """
    return run_node(ScannerSimNode, label=NODE_NAME, close=ScannerSimNode.shutdown,
                    executor=lambda: MultiThreadedExecutor(num_threads=4), args=args)


if __name__ == '__main__':
    sys.exit(main())
