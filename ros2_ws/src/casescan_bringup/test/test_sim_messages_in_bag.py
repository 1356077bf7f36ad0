"""The simulator's serialized per-frame messages decode with the bag reader.

``casescan-report`` and the session checks read the bag with rosbags, whose CDR reader checks
that a message's bytes end with its last field (unlike rclpy's, which ignores bytes after it).
Oracle: rosbags' deserializer and serializer (an implementation independent of rclpy's):
the simulator's bytes must decode, hold the values they were made from and have the size of
rosbags' serialization of the decoded message.
"""
import numpy as np
import pytest

from casescan_bringup.conversions import typestore_for
from casescan_planner.core import transforms as tf
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim import conversions as cv
from casescan_scanner_sim.core.robot_model import JOINT_NAMES, build_urdf
from casescan_scanner_sim.core.scene import CellScene

TYPES = ('rosgraph_msgs/msg/Clock', 'geometry_msgs/msg/PoseStamped',
         'sensor_msgs/msg/JointState', 'sensor_msgs/msg/PointCloud2', 'tf2_msgs/msg/TFMessage')


def _read(store, data, msgtype):
    msg = store.deserialize_cdr(data, msgtype)
    assert len(bytes(store.serialize_cdr(msg, msgtype))) == len(data), msgtype
    return msg


@pytest.mark.parametrize('frame_id', ['workpiece', 'w', 'ab', 'abc', 'abcd'])
def test_frame_messages_decode_with_rosbags(frame_id):
    store = typestore_for(TYPES)
    ser = cv.FrameSerializer(frame_id, JOINT_NAMES)
    rng = np.random.default_rng(3)
    t = 1234.5
    stamp = (1234, 500_000_000)
    clock = _read(store, ser.clock(t), TYPES[0])
    assert (clock.clock.sec, clock.clock.nanosec) == stamp
    T = np.eye(4)
    T[:3, :3] = tf.matrix_from_quat(rng.normal(size=4))
    T[:3, 3] = rng.uniform(-1.0, 1.0, 3)
    pose = _read(store, ser.pose(T, t), TYPES[1])
    p, q = tf.pose_from_matrix(T)
    o = pose.pose.orientation
    assert pose.header.frame_id == frame_id
    assert [pose.pose.position.x, pose.pose.position.y, pose.pose.position.z] == p.tolist()
    assert [o.x, o.y, o.z, o.w] == q.tolist()
    joints = rng.uniform(-3.0, 3.0, len(JOINT_NAMES))
    js = _read(store, ser.joints(joints, t), TYPES[2])
    assert list(js.name) == list(JOINT_NAMES) and js.position.tolist() == joints.tolist()
    assert js.velocity.size == 0 and js.effort.size == 0
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == stamp
    for m in (0, 1, 3, 500):
        pts = rng.uniform(-1.0, 1.0, (m, 3)).astype(np.float32)
        cloud = _read(store, ser.cloud(pts, np.ones(m, np.float32), np.zeros(m, np.uint16), t),
                      TYPES[3])
        assert (cloud.width, cloud.row_step, cloud.data.size) == (m, 20 * m, 20 * m)
        assert cloud.is_dense and cloud.header.frame_id == frame_id


def test_tf_message_decodes_with_rosbags():
    store = typestore_for(TYPES)
    layout = default_cell()
    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    encoder = cv.TfEncoder(scene.dynamic_frames())
    trans, quats = scene.dynamic(np.linspace(-1.0, 1.0, 6), 0.3)
    msg = _read(store, encoder.encode(7.25, trans, quats), TYPES[4])
    assert [(t.header.frame_id, t.child_frame_id) for t in msg.transforms] == \
        [tuple(f) for f in scene.dynamic_frames()]
    got = np.array([[t.transform.translation.x, t.transform.translation.y,
                     t.transform.translation.z] for t in msg.transforms])
    assert np.array_equal(got, trans)
