"""Conversions between the simulator core types and ROS messages (the only such module).

Plan messages are decoded by the planner's one decoder,
:func:`casescan_planner.conversions.plan_from_msg`.

Poses are scanner poses in the workpiece frame (``(4, 4)`` transforms in the core,
``geometry_msgs/Pose`` in messages); quaternions (x, y, z, w); times in s (core) and
``builtin_interfaces/Time`` (messages).
"""
from __future__ import annotations

import array
import struct
from typing import Any, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from casescan_msgs.action import ExecuteScan
from casescan_msgs.msg import ScanProgress
from geometry_msgs.msg import Pose, PoseStamped, TransformStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core import pointcloud as pc
from casescan_scanner_sim.core.scene import FrameTransform

#: ScanProgress state of each executor outcome.
PROGRESS_STATE = {ex.RUNNING: ScanProgress.STATE_RUNNING,
                  ex.SUCCEEDED: ScanProgress.STATE_SUCCEEDED,
                  ex.ABORTED: ScanProgress.STATE_ABORTED,
                  ex.CANCELED: ScanProgress.STATE_CANCELED}


def time_msg(seconds: float) -> Time:
    """``builtin_interfaces/Time`` of a time in s (>= 0)."""
    ns = int(round(max(seconds, 0.0) * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def clock_msg(seconds: float) -> Clock:
    """``rosgraph_msgs/Clock`` of a time in s."""
    return Clock(clock=time_msg(seconds))


def pose_msg(T: np.ndarray) -> Pose:
    """``geometry_msgs/Pose`` of a ``(4, 4)`` transform."""
    p, q = tf.pose_from_matrix(T)
    out = Pose()
    out.position.x, out.position.y, out.position.z = (float(v) for v in p)
    (out.orientation.x, out.orientation.y, out.orientation.z,
     out.orientation.w) = (float(v) for v in q)
    return out


def pose_stamped_msg(T: np.ndarray, frame_id: str, stamp: Time) -> PoseStamped:
    """``geometry_msgs/PoseStamped`` of a ``(4, 4)`` pose in ``frame_id``."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.pose = pose_msg(T)
    return msg


def joint_state_msg(q: np.ndarray, names: Sequence[str], stamp: Time,
                    velocity: Optional[np.ndarray] = None) -> JointState:
    """``sensor_msgs/JointState`` of joint values (rad) and optional speeds (rad/s)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    return msg


_FIELDS_CACHE: dict = {}


def _point_fields(layout: pc.PointCloudLayout) -> list:
    """``sensor_msgs/PointField`` list of a layout (built once per layout)."""
    key = id(layout)
    if key not in _FIELDS_CACHE:
        _FIELDS_CACHE[key] = [PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                                         count=f.count) for f in layout.fields]
    return _FIELDS_CACHE[key]


def cloud_msg(points: np.ndarray, intensity: np.ndarray, line: np.ndarray, frame_id: str,
              stamp: Time) -> PointCloud2:
    """``sensor_msgs/PointCloud2`` (unordered, height 1) of one scanner frame.

    :param points: ``(M, 3)`` m in ``frame_id``.
    :param intensity: ``(M,)``.
    :param line: ``(M,)`` laser line index (the ``ring`` field).
    """
    layout = pc.LAYOUT
    records = pc.pack(points, intensity, line, layout=layout)
    msg = PointCloud2()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.height = 1
    msg.width = int(records.shape[0])
    msg.fields = _point_fields(layout)
    msg.is_bigendian = False
    msg.point_step = layout.point_step
    msg.row_step = layout.row_step(msg.width)
    data = array.array('B')
    data.frombytes(pc.to_bytes(records))
    msg.data = data
    msg.is_dense = True
    return msg


def progress_msg(stats: ex.ExecutionStats, frame: Optional[ex.FrameResult], pose_count: int,
                 stamp: Time, state: Optional[int] = None,
                 message: Optional[str] = None) -> ScanProgress:
    """``casescan_msgs/ScanProgress`` of a run's statistics and its latest frame."""
    msg = ScanProgress()
    msg.header.stamp = stamp
    if state is None:
        state = PROGRESS_STATE.get(stats.state, ScanProgress.STATE_IDLE)
        if frame is not None and frame.paused and stats.state == ex.RUNNING:
            state = ScanProgress.STATE_PROTECTIVE_STOP
    msg.state = int(state)
    msg.pose_count = int(pose_count)
    if frame is not None:
        msg.pose_index = int(frame.sample.pose_index)
        msg.ring_index = int(max(frame.ring, 0))
        msg.segment_kind = int(min(frame.sample.kind, 255))
        msg.progress = float(frame.sample.progress)
        msg.triggered = bool(frame.triggered)
        msg.tracking = bool(frame.tracked)
    msg.sim_time = float(stats.simulated_duration)
    msg.points = int(stats.points)
    msg.tracking_losses = int(stats.tracking_losses)
    msg.collisions = int(len(stats.collisions))
    msg.unreachable = int(len(stats.unreachable))
    if message is not None:
        msg.message = message
    elif frame is not None:
        msg.message = frame.message
    else:
        msg.message = stats.message
    return msg


def result_msg(stats: ex.ExecutionStats, wall_duration: float,
               success: Optional[bool] = None, message: Optional[str] = None
               ) -> Any:
    """``ExecuteScan.Result`` of a run's statistics."""
    res = ExecuteScan.Result()
    res.success = bool(stats.state == ex.SUCCEEDED) if success is None else bool(success)
    res.message = stats.message if message is None else message
    res.points = int(stats.points)
    res.frames = int(stats.point_frames)
    res.simulated_duration = float(stats.simulated_duration)
    res.wall_duration = float(wall_duration)
    res.poses_executed = int(stats.poses_executed)
    res.last_completed_index = int(max(stats.last_completed_index, 0))
    res.unreachable_poses = [int(i) for i, _ in stats.unreachable]
    res.unreachable_reasons = [str(r) for _, r in stats.unreachable]
    res.collision_poses = [int(i) for i, _ in stats.collisions]
    res.collision_bodies = [str(b) for _, b in stats.collisions]
    res.tracking_losses = int(stats.tracking_losses)
    res.tracked_fraction = float(stats.tracked_fraction)
    res.protective_stops = int(stats.protective_stops)
    return res


# ----------------------------------------------------------------------------- the scene
def transform_stamped_msg(transform: FrameTransform, stamp: Time) -> TransformStamped:
    """``geometry_msgs/TransformStamped`` of a frame-tree transform (parent <- child)."""
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = transform.parent
    msg.child_frame_id = transform.child
    p, q = transform.translation_quat()
    t = msg.transform
    t.translation.x, t.translation.y, t.translation.z = (float(v) for v in p)
    t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w = (float(v) for v in q)
    return msg


def tf_msg(transforms: Sequence[FrameTransform], stamp: Time) -> TFMessage:
    """``tf2_msgs/TFMessage`` of transforms, all with one stamp (e.g. ``/tf_static``)."""
    return TFMessage(transforms=[transform_stamped_msg(t, stamp) for t in transforms])


def robot_description_msg(urdf: str) -> String:
    """``std_msgs/String`` holding the URDF (the ``robot_description`` topic)."""
    return String(data=urdf)


class TfEncoder:
    """Serialized ``tf2_msgs/TFMessage`` (CDR) of a fixed list of moving frames.

    The simulator publishes ``/tf`` at the state rate, up to thousands of times a second of
    wall time at ``time_scale`` 0. Filling a TFMessage of seven TransformStamped and letting
    rclpy convert it costs about 25 times what :meth:`encode` does: the message is
    serialized once with sentinel values, the byte offsets of every stamp and every
    translation/rotation block are located, and each call writes the new numbers into a
    copy of those bytes (published with ``Publisher.publish(bytes)``). Frame ids and layout
    are those of rclpy's own serialization, so the bytes decode as the message would.

    :param frames: ``(parent, child)`` per transform, in the order of the values.
    :raises ValueError: when a sentinel cannot be located exactly once (never expected).
    """

    _SEC, _NSEC, _VALUE = 0x5A5A0000, 0x3C3C0000, 123456.0

    def __init__(self, frames: Sequence[tuple]) -> None:
        """Serialize the sentinel message and locate its fields."""
        self.frames = [(str(a), str(b)) for a, b in frames]
        msg = TFMessage()
        for i, (parent, child) in enumerate(self.frames):
            t = TransformStamped()
            t.header.frame_id, t.child_frame_id = parent, child
            t.header.stamp = Time(sec=self._SEC + i, nanosec=self._NSEC + i)
            v = [self._sentinel(i, j) for j in range(7)]
            tr, rot = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w = v
            msg.transforms.append(t)
        blob = bytes(serialize_message(msg))
        self._stamps: list = []
        self._values: list = []
        for i in range(len(self.frames)):
            stamp = struct.pack('<iI', self._SEC + i, self._NSEC + i)
            values = np.array([self._sentinel(i, j) for j in range(7)], '<f8').tobytes()
            for key, out in ((stamp, self._stamps), (values, self._values)):
                if blob.count(key) != 1:
                    raise ValueError(f'TfEncoder: cannot locate transform {i} in the '
                                     'serialized message')
                out.append(blob.index(key))
        self._template = blob

    @classmethod
    def _sentinel(cls, i: int, j: int) -> float:
        return cls._VALUE + 0.015625 * (7 * i + j)

    def encode(self, seconds: float, translations: np.ndarray, quats: np.ndarray) -> bytes:
        """Return the serialized TFMessage of one state.

        :param seconds: stamp of every transform, s (>= 0).
        :param translations: ``(K, 3)`` m, one row per frame pair.
        :param quats: ``(K, 4)`` (x, y, z, w).
        :returns: CDR bytes of ``tf2_msgs/msg/TFMessage``.
        """
        buf = bytearray(self._template)
        ns = int(round(max(seconds, 0.0) * 1e9))
        stamp = struct.pack('<iI', ns // 1_000_000_000, ns % 1_000_000_000)
        values = np.concatenate((translations, quats), axis=1)
        if values.shape != (len(self.frames), 7):
            raise ValueError(f'TfEncoder: values of shape {values.shape} for '
                             f'{len(self.frames)} frame pairs (K, 3) + (K, 4)')
        rows = values.astype('<f8', copy=False).tobytes()
        for i, (s_off, v_off) in enumerate(zip(self._stamps, self._values)):
            buf[s_off:s_off + 8] = stamp
            buf[v_off:v_off + 56] = rows[56 * i:56 * (i + 1)]
        return bytes(buf)

    def decode(self, data: bytes) -> TFMessage:
        """Return the message of serialized bytes (tests, debugging)."""
        return deserialize_message(data, TFMessage)
