"""The serialized /tf messages equal the messages built field by field."""
from __future__ import annotations

import numpy as np
import pytest

from casescan_scanner_sim import conversions as cv
from casescan_planner.core.cell import default_cell
from casescan_scanner_sim.core.robot_model import build_urdf
from casescan_scanner_sim.core.scene import CellScene, FrameTransform, SceneFrames


def _fields(t):
    tr, rot = t.transform.translation, t.transform.rotation
    return (t.header.frame_id, t.child_frame_id, t.header.stamp.sec, t.header.stamp.nanosec,
            tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w)


def test_encoded_tf_decodes_like_the_built_message() -> None:
    """The encoder's bytes are rclpy's serialization of the TFMessage of the same values."""
    from rclpy.serialization import deserialize_message, serialize_message
    from tf2_msgs.msg import TFMessage

    layout = default_cell()
    scene = CellScene(layout, build_urdf(layout.scanner_mount),
                      SceneFrames(robot_prefix='robot_with_a_long_prefix/'))
    encoder = cv.TfEncoder(scene.dynamic_frames())
    rng = np.random.default_rng(11)
    for seconds in (0.0, 1.5, 1797480000.123456789, 2147483647.5):
        q, yaw = rng.uniform(-3, 3, 6), float(rng.uniform(-3, 3))
        trans, quats = scene.dynamic(q, yaw)
        data = encoder.encode(seconds, trans, quats)
        expected = cv.tf_msg([FrameTransform(p, c, np.eye(4)) for p, c in
                              scene.dynamic_frames()], cv.time_msg(seconds))
        for t, p, qt in zip(expected.transforms, trans, quats):
            tr, rot = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z = (float(v) for v in p)
            rot.x, rot.y, rot.z, rot.w = (float(v) for v in qt)
        assert data == bytes(serialize_message(expected))
        got = deserialize_message(data, TFMessage)
        assert [_fields(t) for t in got.transforms] == [_fields(t) for t in expected.transforms]


def test_encoder_refuses_values_of_another_shape() -> None:
    encoder = cv.TfEncoder([('a', 'b'), ('b', 'c')])
    with pytest.raises(ValueError, match='frame pairs'):
        encoder.encode(0.0, np.zeros((3, 3)), np.zeros((3, 4)))


def test_static_message_and_description() -> None:
    layout = default_cell()
    scene = CellScene(layout, build_urdf(layout.scanner_mount))
    msg = cv.tf_msg(scene.static_transforms(), cv.time_msg(2.0))
    first = msg.transforms[0]
    assert (first.header.frame_id, first.child_frame_id) == ('world', 'base_link')
    assert first.transform.translation.x == pytest.approx(layout.robot_base[0, 3])
    assert cv.robot_description_msg(scene.urdf).data == build_urdf(layout.scanner_mount)
