"""The simulator's serialized per-frame messages (conversions.FrameSerializer).

Oracle: rclpy's own CDR deserializer must read the bytes as the message built field by field
from the same arrays (with the message classes, in this test), for frame ids of every length
modulo the CDR alignment and clouds of 0, 1, odd and many points.
"""
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField

from casescan_planner.core import transforms as tf
from casescan_scanner_sim import conversions as cv
from casescan_scanner_sim.core.robot_model import JOINT_NAMES

FRAME_IDS = ('workpiece', '', 'w', 'ab', 'abc', 'abcd', 'frame_with_a_long_name_')
STAMP = 12.345678901


def _stamp(seconds):
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def _frame(m, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.0, 1.0, (m, 3)).astype(np.float32),
            rng.uniform(0.0, 2.0, m).astype(np.float32),
            rng.integers(0, 14, m).astype(np.uint16))


@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_cloud_bytes_read_back_as_the_cloud(frame_id):
    ser = cv.FrameSerializer(frame_id, JOINT_NAMES)
    for m in (0, 1, 7, 1000):
        pts, inten, ring = _frame(m, m)
        data = ser.cloud(pts, inten, ring, STAMP)
        msg = deserialize_message(data, PointCloud2)
        assert msg.header.frame_id == frame_id and msg.header.stamp == _stamp(STAMP)
        assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, m, 20, 20 * m)
        assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
            ('x', 0, PointField.FLOAT32, 1), ('y', 4, PointField.FLOAT32, 1),
            ('z', 8, PointField.FLOAT32, 1), ('intensity', 12, PointField.FLOAT32, 1),
            ('ring', 16, PointField.UINT16, 1)]
        assert not msg.is_bigendian and msg.is_dense
        rec = np.frombuffer(bytes(msg.data), dtype=np.dtype(
            {'names': ['x', 'y', 'z', 'intensity', 'ring'],
             'formats': ['<f4', '<f4', '<f4', '<f4', '<u2'],
             'offsets': [0, 4, 8, 12, 16], 'itemsize': 20}))
        assert np.array_equal(np.stack([rec['x'], rec['y'], rec['z']], axis=1), pts)
        assert np.array_equal(rec['intensity'], inten) and np.array_equal(rec['ring'], ring)
        # the size of rclpy's serialization of that message: nothing before or after (the
        # alignment padding is not compared: rclpy leaves it uninitialised)
        assert len(data) == len(serialize_message(msg))


@pytest.mark.parametrize('frame_id', FRAME_IDS)
def test_pose_joints_clock_bytes_read_back_as_the_messages(frame_id):
    ser = cv.FrameSerializer(frame_id, JOINT_NAMES)
    rng = np.random.default_rng(len(frame_id))
    for _ in range(20):
        T = np.eye(4)
        T[:3, :3] = tf.matrix_from_quat(rng.normal(size=4))
        T[:3, 3] = rng.uniform(-2.0, 2.0, 3)
        t = float(rng.uniform(0.0, 1e5))
        pose = deserialize_message(ser.pose(T, t), PoseStamped)
        assert pose.header.frame_id == frame_id and pose.header.stamp == _stamp(t)
        p, q = tf.pose_from_matrix(T)
        got_p = [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z]
        o = pose.pose.orientation
        assert got_p == p.tolist() and [o.x, o.y, o.z, o.w] == q.tolist()
        joints = rng.uniform(-3.0, 3.0, 6)
        js = deserialize_message(ser.joints(joints, t), JointState)
        assert js.header.frame_id == '' and js.header.stamp == _stamp(t)
        assert list(js.name) == list(JOINT_NAMES)
        assert list(js.position) == joints.tolist()
        assert len(js.velocity) == 0 and len(js.effort) == 0
        clock = deserialize_message(ser.clock(t), Clock)
        assert clock.clock == _stamp(t)
        for data, msg in ((ser.pose(T, t), pose), (ser.clock(t), clock)):
            assert len(data) == len(serialize_message(msg))
        # joint_states: rclpy's serialize_message pads the empty velocity and effort to 8
        # bytes (the DDS path does not): the bytes end with the two zero counts
        assert len(ser.joints(joints, t)) == len(serialize_message(js)) - 8
    assert cv.sec_nanosec(-1.0) == (0, 0)
    assert cv.sec_nanosec(2.9999999999) == (3, 0)
