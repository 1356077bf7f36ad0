"""Integration tests of scanner_sim_node (started as an executable, as ``ros2 run`` does)."""
import math
import signal

import numpy as np
import pytest

from casescan_planner.core import transforms as tf

AZIMUTH = math.radians(135.0)


def _pose(z: float, s: float):
    """Scanner pose (position, quaternion) facing the paper casing's outer wall."""
    r = 0.425 + z / 8.0 + 0.30
    er = np.array([math.cos(AZIMUTH), math.sin(AZIMUTH), 0.0])
    et = np.array([-math.sin(AZIMUTH), math.cos(AZIMUTH), 0.0])
    R = np.column_stack([et, np.cross(-er, et), -er])
    return r * er + np.array([0.0, 0.0, z]) + s * et, tf.quat_from_matrix(R)


def _plan_msg():
    from casescan_msgs.msg import ScanPlan
    from geometry_msgs.msg import Pose

    from casescan_planner.conversions import casing_to_msg, scanner_to_msg
    from casescan_planner.core.casing import paper_casing
    from casescan_planner.core.scanner import paper_scanner

    msg = ScanPlan()
    msg.header.frame_id = 'workpiece'
    msg.method = 'test'
    msg.casing = casing_to_msg(paper_casing(with_features=False), 'workpiece')
    msg.scanner = scanner_to_msg(paper_scanner())
    msg.speed = 0.04
    msg.adjust_time = 0.5
    for z, s in ((0.3, -0.06), (0.3, 0.06), (0.36, 0.06)):
        p, q = _pose(z, s)
        pose = Pose()
        pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
        (pose.orientation.x, pose.orientation.y, pose.orientation.z,
         pose.orientation.w) = (float(v) for v in q)
        msg.poses.append(pose)
    msg.segment_kinds = [ScanPlan.KIND_APPROACH, ScanPlan.KIND_SCAN, ScanPlan.KIND_RETREAT]
    msg.trigger = [False, True, False]
    msg.ring_index = [0, 0, 0]
    return msg


def _goal(ros_node, client, **fields):
    from casescan_msgs.action import ExecuteScan

    goal = ExecuteScan.Goal(**fields)
    feedback = []
    handle = ros_node.wait_future(client.send_goal_async(
        goal, feedback_callback=lambda fb: feedback.append(fb.feedback.progress)), 10.0)
    return handle, feedback


@pytest.fixture
def sim(launch_node):
    proc = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                       params={'trigger_source': 'plan', 'time_scale': 0.0,
                               'point_rate': 12000.0, 'seed': 5,
                               # every frame of the run fits the queues: none may be lost
                               'points_qos_depth': 1000})
    proc.wait_for_node('/casescan_scanner_sim', 30.0)
    return proc


def test_execute_plan_points_and_bad_goals(sim, ros_node):
    from casescan_msgs.action import ExecuteScan
    from casescan_msgs.msg import ScanPlan
    from rclpy.action import ActionClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    node = ros_node.node
    client = ActionClient(node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)
    # no plan yet: an empty goal is aborted with a message
    handle, _ = _goal(ros_node, client)
    res = ros_node.wait_future(handle.get_result_async(), 10.0).result
    assert not res.success and 'no plan' in res.message

    clouds = []
    node.create_subscription(PointCloud2, 'points', clouds.append, 1000)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(ScanPlan, 'scan_plan', latched)
    # a latest plan that does not decode leaves no plan, and the empty goal says why
    bad = _plan_msg()
    bad.trigger = [True]
    pub.publish(bad)
    ros_node.spin_for(1.0)
    handle, _ = _goal(ros_node, client)
    res = ros_node.wait_future(handle.get_result_async(), 10.0).result
    assert not res.success and 'scan_plan refused' in res.message, res.message
    assert 'ScanPlan.trigger has 1 entries for 3 poses' in res.message, res.message
    pub.publish(_plan_msg())
    ros_node.spin_for(1.0)

    handle, _ = _goal(ros_node, client, start_index=7)
    res = ros_node.wait_future(handle.get_result_async(), 10.0).result
    assert not res.success and 'out of range' in res.message

    handle, feedback = _goal(ros_node, client)
    assert handle.accepted
    res = ros_node.wait_future(handle.get_result_async(), 60.0).result
    assert res.success, res.message
    assert res.points > 0 and res.frames > 0
    from casescan_planner.core.cell import default_cell
    assert (res.cell_name, res.cell_sha256) == ('default cell',
                                                default_cell().identity.sha256)
    assert "plan not made for a cell (method 'test')" in res.message, res.message
    assert res.last_completed_index == 2 and res.tracked_fraction == 1.0
    from casescan_scanner_sim.core.motion import trapezoid_duration
    expected = trapezoid_duration(0.12, 0.04, 0.5) + trapezoid_duration(0.06, 0.25, 0.5)
    assert res.simulated_duration == pytest.approx(expected, abs=2.0 / 60)
    assert ros_node.spin_until(lambda: sum(c.width for c in clouds) >= res.points, 10.0)
    cloud = clouds[0]
    assert cloud.header.frame_id == 'workpiece'
    assert [f.name for f in cloud.fields] == ['x', 'y', 'z', 'intensity', 'ring']
    assert cloud.point_step * cloud.width == len(cloud.data)
    assert len(clouds) == res.frames
    assert sum(c.width for c in clouds) == res.points
    assert feedback and feedback[-1].pose_count == 3
    assert sim.running()
    assert sim.stop(signal.SIGTERM) == 0
    assert 'Traceback' not in sim.output()


def test_sigterm_mid_goal_exits_cleanly(launch_node, ros_node):
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient

    proc = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                       params={'trigger_source': 'plan', 'time_scale': 1.0})
    proc.wait_for_node('/casescan_scanner_sim', 30.0)
    client = ActionClient(ros_node.node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)
    handle, feedback = _goal(ros_node, client, plan=_plan_msg())
    assert handle.accepted
    assert ros_node.spin_until(lambda: len(feedback) > 2, 15.0)
    # a second goal while the first runs is rejected
    second, _ = _goal(ros_node, client, plan=_plan_msg())
    assert not second.accepted
    assert proc.stop(signal.SIGTERM) == 0
    assert 'Traceback' not in proc.output()


def _set_params(ros_node, values):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    client = ros_node.node.create_client(SetParameters, '/casescan_scanner_sim/set_parameters')
    request = SetParameters.Request()
    request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    return list(ros_node.call(client, request).results)


def test_cell_file_bad_at_start_then_refused_then_good(launch_node, ros_node, tmp_path):
    """A malformed cell file at start: goals abort naming the field; a bad set is refused."""
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient

    broken = tmp_path / 'broken.yaml'
    broken.write_text('name: broken\ntracker: {near: -1}\n')
    typo = tmp_path / 'typo.yaml'
    typo.write_text('name: typo\nrobot: {bse_xyz: [0, 0, 0]}\n')
    good = tmp_path / 'good.yaml'
    good.write_text('name: good\nangles: deg\nobstacles:\n'
                    '  - {name: cabinet, center: [1.5, -1.8, 0.9], size: [0.6, 0.8, 1.8]}\n')
    proc = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                       params={'trigger_source': 'plan', 'time_scale': 0.0,
                               'cell_file': str(broken)})
    proc.wait_for_node('/casescan_scanner_sim', 30.0)
    client = ActionClient(ros_node.node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)
    handle, _ = _goal(ros_node, client, plan=_plan_msg())
    res = ros_node.wait_future(handle.get_result_async(), 20.0).result
    assert not res.success and 'tracker.near must be a number' in res.message, res.message
    (result,) = _set_params(ros_node, {'cell_file': str(typo)})
    assert not result.successful and 'robot.bse_xyz is not a cell key' in result.reason
    (result,) = _set_params(ros_node, {'cell_file': str(tmp_path / 'missing.yaml')})
    assert not result.successful and 'cannot read cell file' in result.reason
    (result,) = _set_params(ros_node, {'cell_file': str(good)})
    assert result.successful, result.reason
    handle, _ = _goal(ros_node, client, plan=_plan_msg())
    res = ros_node.wait_future(handle.get_result_async(), 60.0).result
    assert res.success, res.message
    assert proc.running() and proc.stop(signal.SIGTERM) == 0


def _matrix(t):
    """(4, 4) of a geometry_msgs/Transform."""
    tr, rot = t.translation, t.rotation
    return tf.pose_matrix((tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w))


def _lookup(static, dynamic, root, frame):
    """root <- frame by walking child -> parent through the static and one dynamic message."""
    edges = {t.child_frame_id: t for t in list(static.transforms) + list(dynamic.transforms)}
    T = np.eye(4)
    while frame != root:
        t = edges[frame]
        T = _matrix(t.transform) @ T
        frame = t.header.frame_id
    return T


def test_scene_on_tf_matches_the_scanner_pose(launch_node, ros_node):
    """/tf_static + /tf composed (world -> ... -> tool0 -> scanner and world -> positioner ->
    workpiece) give every scanner_pose of the run (noise off: exactly); frame names follow
    the frames.* parameters; robot_description is the URDF of the simulated robot."""
    from casescan_msgs.action import ExecuteScan
    from casescan_msgs.msg import ScanPlan
    from geometry_msgs.msg import PoseStamped
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from rclpy.action import ActionClient
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from tf2_msgs.msg import TFMessage

    from casescan_scanner_sim.core.robot_model import DEFAULT_SCANNER_MOUNT, build_urdf

    sim = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                      params={'trigger_source': 'plan', 'time_scale': 0.0, 'noise': False,
                              'point_rate': 2000.0,
                              'frames.world': 'cell', 'frames.robot_prefix': 'r1/'})
    sim.wait_for_node('/casescan_scanner_sim', 30.0)
    node = ros_node.node
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    static, tfs, poses, joints, description = [], [], [], [], []
    node.create_subscription(TFMessage, '/tf_static', static.append, latched)
    node.create_subscription(TFMessage, '/tf', tfs.append, 1000)
    node.create_subscription(String, 'robot_description', description.append, latched)
    node.create_subscription(PoseStamped, 'scanner_pose', poses.append, 1000)
    node.create_subscription(JointState, 'joint_states', joints.append, 1000)
    assert ros_node.spin_until(lambda: static and description and tfs, 15.0)
    assert description[-1].data == build_urdf(DEFAULT_SCANNER_MOUNT)
    pairs = {(t.header.frame_id, t.child_frame_id) for t in static[-1].transforms}
    assert {('cell', 'r1/base_link'), ('cell', 'positioner_base'), ('cell', 'tracker'),
            ('r1/tool0', 'r1/scanner')} <= pairs

    pub = node.create_publisher(ScanPlan, 'scan_plan', latched)
    pub.publish(_plan_msg())
    client = ActionClient(node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)
    ros_node.spin_for(1.0)
    idle = len(tfs)
    handle, _ = _goal(ros_node, client)
    res = ros_node.wait_future(handle.get_result_async(), 60.0).result
    assert res.success, res.message
    assert ros_node.spin_until(lambda: len(joints) >= 10 and len(poses) >= 10, 10.0)
    ros_node.spin_for(0.5)

    def stamp(m):
        return (m.header.stamp.sec, m.header.stamp.nanosec)

    by_stamp = {stamp(m.transforms[0]): m for m in tfs[idle:]}
    assert {stamp(j) for j in joints} <= set(by_stamp)
    checked = 0
    for pose in poses:
        dyn = by_stamp[stamp(pose)]
        W = _lookup(static[-1], dyn, 'cell', 'workpiece')
        T = _lookup(static[-1], dyn, 'cell', 'r1/scanner')
        p = pose.pose
        measured = tf.pose_matrix((p.position.x, p.position.y, p.position.z),
                                  (p.orientation.x, p.orientation.y, p.orientation.z,
                                   p.orientation.w))
        assert np.allclose(np.linalg.inv(W) @ T, measured, atol=1e-7)
        checked += 1
    assert checked >= 10

    # frame names are parameters: a bad one is refused, a good one republishes /tf_static
    params = node.create_client(SetParameters, '/casescan_scanner_sim/set_parameters')

    def set_world(name):
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=name)
        req = SetParameters.Request(parameters=[ParameterMsg(name='frames.world', value=value)])
        return ros_node.call(params, req).results[0]

    assert not set_world('/cell').successful
    assert set_world('floor').successful
    assert ros_node.spin_until(lambda: any(t.header.frame_id == 'floor'
                                           for t in static[-1].transforms), 10.0)
    assert sim.stop(signal.SIGTERM) == 0
    assert 'Traceback' not in sim.output()


def test_plan_intake_refuses_what_it_cannot_run(launch_node, ros_node, tmp_path):
    """No casing, no scanner, a scanner slower than point_rate, a plan for another cell;
    an accepted plan's robot program is written to program_dir."""
    from casescan_msgs.action import ExecuteScan
    from rclpy.action import ActionClient

    from casescan_msgs.msg import CasingGeometry, ScannerModel
    from casescan_planner.core.cell import default_cell

    proc = launch_node('casescan_scanner_sim', 'scanner_sim_node',
                       params={'trigger_source': 'plan', 'time_scale': 0.0,
                               'point_rate': 12000.0,
                               'program_dir': str(tmp_path / 'program')})
    proc.wait_for_node('/casescan_scanner_sim', 30.0)
    client = ActionClient(ros_node.node, ExecuteScan, 'execute_scan')
    assert ros_node.spin_until(client.server_is_ready, 15.0)

    def run(msg):
        handle, _ = _goal(ros_node, client, plan=msg)
        return ros_node.wait_future(handle.get_result_async(), 60.0).result

    no_casing = _plan_msg()
    no_casing.casing = CasingGeometry()
    no_scanner = _plan_msg()
    no_scanner.scanner = ScannerModel()
    slow = _plan_msg()
    slow.scanner.point_rate = 6000.0
    other_cell = _plan_msg()
    other_cell.cell_name, other_cell.cell_sha256 = 'side cell', 'ab' * 32
    for msg, words in ((no_casing, 'names no casing'), (no_scanner, 'names no scanner'),
                       (slow, 'above the plan\'s scanner rate 6000'),
                       (other_cell, "made and verified for cell 'side cell' (sha256:ababab")):
        res = run(msg)
        assert not res.success and words in res.message, res.message
    res = run(other_cell)
    assert default_cell().identity.short in res.message
    same_cell = _plan_msg()
    same_cell.cell_name = 'renamed default'
    same_cell.cell_sha256 = default_cell().identity.sha256
    res = run(same_cell)
    assert res.success and 'the cell the plan was verified for' in res.message, res.message
    # the program of the run: one robtarget per plan pose at the plan's positions (mm), the
    # turntable angle of plan.json in the positioner's external axis
    import json

    from casescan_common.testing.rapid import parse_rapid
    assert f"robot program in {tmp_path / 'program'}" in res.message
    mod = parse_rapid((tmp_path / 'program' / 'CasescanScan.mod').read_text())
    targets = list(mod.robtargets().values())
    sent = [(p.position.x, p.position.y, p.position.z) for p in same_cell.poses]
    assert len(targets) == len(sent)
    np.testing.assert_allclose([t.position_mm for t in targets], np.array(sent) * 1000.0,
                               atol=0.51e-3)
    poses = json.loads((tmp_path / 'program' / 'plan.json').read_text())['poses']
    np.testing.assert_allclose([t.extax[0] for t in targets],
                               np.degrees([p['positioner_yaw'] for p in poses]), atol=0.51e-6)
    assert proc.running() and proc.stop(signal.SIGTERM) == 0
