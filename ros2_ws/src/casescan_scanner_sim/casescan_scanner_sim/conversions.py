"""Conversions between the simulator core types and ROS messages (the only such module).

Plan messages are decoded by the planner's one decoder,
:func:`casescan_planner.conversions.plan_from_msg`.

Poses are scanner poses in the workpiece frame (``(4, 4)`` transforms in the core,
``geometry_msgs/Pose`` in messages); quaternions (x, y, z, w); times in s (core) and
``builtin_interfaces/Time`` (messages).

The simulation loop's per-frame topics (``points``, ``scanner_pose``, ``joint_states``,
``/clock``, ``/tf``) are published as serialized messages (``Publisher.publish`` takes the CDR
bytes), up to thousands a second of wall time at ``time_scale`` 0. Filling message objects
field by field and letting rclpy convert and serialize them costs 0.1-0.2 ms of Python per
message; :class:`SerializedTemplate` does that once, with sentinel numbers, and locates the
bytes of every number that changes, so each message is a copy of the template with its
numbers packed in (:class:`FrameSerializer`, :class:`TfEncoder`). The bytes are rclpy's own
serialization of the message of the same values (tested), so subscribers and the bag see
the same data.
"""
from __future__ import annotations

import struct
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from builtin_interfaces.msg import Time
from casescan_msgs.action import ExecuteScan
from casescan_msgs.msg import ScanProgress
from geometry_msgs.msg import PoseStamped, TransformStamped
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


def sec_nanosec(seconds: float) -> Tuple[int, int]:
    """``(sec, nanosec)`` of ``builtin_interfaces/Time`` for a time in s (< 0 gives 0)."""
    ns = int(round(max(seconds, 0.0) * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


def time_msg(seconds: float) -> Time:
    """``builtin_interfaces/Time`` of a time in s (>= 0)."""
    sec, nanosec = sec_nanosec(seconds)
    return Time(sec=sec, nanosec=nanosec)


def clock_msg(seconds: float) -> Clock:
    """``rosgraph_msgs/Clock`` of a time in s."""
    return Clock(clock=time_msg(seconds))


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


# ------------------------------------------------------------------- serialized messages
#: Sentinel numbers of a template: stamp ``i`` is (_SEC + i, _NSEC + i), value ``k`` is
#: _VALUE + k / 64 (exact in binary), a uint32 count is _COUNT + k.
_SEC, _NSEC, _VALUE, _COUNT = 0x5A5A0000, 0x3C3C0000, 123456.0, 0x5A5A5A00
_STAMP = struct.Struct('<iI')
_U32 = struct.Struct('<I')


def _sentinel_stamp(i: int = 0) -> Time:
    return Time(sec=_SEC + i, nanosec=_NSEC + i)


def _sentinel_values(start: int, n: int) -> list:
    return [_VALUE + (start + k) / 64.0 for k in range(n)]


class SerializedTemplate:
    """A message serialized once by rclpy, with the byte offsets of the numbers that change.

    The message is filled with sentinel numbers; :meth:`offset` finds the bytes of one of
    them, which must occur exactly once. Users copy :attr:`blob`, pack the numbers of a
    message at those offsets (``struct.pack_into``) and publish the bytes: the layout, the
    alignment and the strings are rclpy's own.

    :param msg: the message with its sentinels.
    :param what: name for errors (the class that builds the template).
    """

    def __init__(self, msg: Any, what: str) -> None:
        """Serialize the message."""
        self.blob = bytes(serialize_message(msg))
        self.what = what

    def offset(self, key: bytes) -> int:
        """Return the byte offset of a sentinel's bytes in :attr:`blob`.

        :raises ValueError: when the bytes are not found exactly once (never expected).
        """
        n = self.blob.count(key)
        if n != 1:
            raise ValueError(f'{self.what}: sentinel {key.hex()} found {n} times in the '
                             'serialized message (expected once)')
        return self.blob.index(key)

    def stamp_offset(self, i: int = 0) -> int:
        """Return the offset of sentinel stamp ``i`` (``_sentinel_stamp(i)``)."""
        return self.offset(_STAMP.pack(_SEC + i, _NSEC + i))

    def values_offset(self, start: int, n: int) -> int:
        """Return the offset of ``n`` consecutive float64 sentinels from number ``start``."""
        return self.offset(struct.pack(f'<{n}d', *_sentinel_values(start, n)))


class FrameSerializer:
    """Serialized per-frame messages of the simulator (CDR bytes for ``publish``).

    :param frame_id: frame of ``points`` and ``scanner_pose`` (``joint_states`` has none).
    :param joint_names: names of ``joint_states`` (in the order of the joint values), >= 1.
    :param layout: record layout of the clouds.
    :raises ValueError: without joint names, or when a sentinel cannot be located.
    """

    #: The data of the cloud template (located with its sequence length).
    _DATA = b'\xa5\xc3\x96\x69'

    def __init__(self, frame_id: str, joint_names: Sequence[str],
                 layout: pc.PointCloudLayout = pc.LAYOUT) -> None:
        """Serialize the templates and locate their numbers."""
        self.frame_id = frame_id
        self.joint_names = tuple(joint_names)
        self.layout = layout
        what = type(self).__name__
        clock = SerializedTemplate(Clock(clock=_sentinel_stamp()), what)
        self._clock, self._clock_at = clock.blob, clock.stamp_offset()

        pose = PoseStamped()
        pose.header.frame_id, pose.header.stamp = frame_id, _sentinel_stamp()
        p, o = pose.pose.position, pose.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = _sentinel_values(0, 7)
        tpl = SerializedTemplate(pose, what)
        self._pose, self._pose_stamp_at = tpl.blob, tpl.stamp_offset()
        self._pose_at = tpl.values_offset(0, 7)
        self._pose7 = struct.Struct('<7d')

        n = len(self.joint_names)
        if not n:
            raise ValueError(f'{what}: joint_states needs at least one joint name')
        js = JointState()
        js.header.stamp = _sentinel_stamp()                 # joint states name no frame
        js.name = list(self.joint_names)
        js.position = _sentinel_values(0, n)
        tpl = SerializedTemplate(js, what)
        self._joints_stamp_at = tpl.stamp_offset()
        self._joints_at = tpl.values_offset(0, n)
        # rclpy's serialize_message pads each empty float64 sequence (velocity, effort) to
        # the elements' alignment; the DDS path and the bag reader (rosbags, which checks
        # the size) do not: the template ends with the two empty sequences' zero counts
        self._joints = tpl.blob[:self._joints_at + 8 * n] + _U32.pack(0) * 2
        self._joints_n = struct.Struct(f'<{n}d')

        cloud = PointCloud2()
        cloud.header.frame_id, cloud.header.stamp = frame_id, _sentinel_stamp()
        cloud.height, cloud.width = 1, _COUNT + 1
        cloud.fields = [PointField(name=f.name, offset=f.offset, datatype=f.datatype,
                                   count=f.count) for f in layout.fields]
        cloud.is_bigendian = bool(layout.is_bigendian)
        cloud.point_step, cloud.row_step = layout.point_step, _COUNT + 2
        cloud.data = self._DATA
        cloud.is_dense = True
        tpl = SerializedTemplate(cloud, what)
        data_at = tpl.offset(_U32.pack(len(self._DATA)) + self._DATA)
        self._cloud_head = tpl.blob[:data_at + 4]           # through the data's length
        self._cloud_tail = tpl.blob[data_at + 4 + len(self._DATA):]     # is_dense
        self._cloud_stamp_at = tpl.stamp_offset()
        self._cloud_width_at = tpl.offset(_U32.pack(_COUNT + 1))
        self._cloud_row_at = tpl.offset(_U32.pack(_COUNT + 2))
        self._cloud_len_at = data_at

    def clock(self, seconds: float) -> bytes:
        """``rosgraph_msgs/Clock`` at ``seconds`` (s)."""
        buf = bytearray(self._clock)
        _STAMP.pack_into(buf, self._clock_at, *sec_nanosec(seconds))
        return bytes(buf)

    def pose(self, T: np.ndarray, seconds: float) -> bytes:
        """``geometry_msgs/PoseStamped`` of a ``(4, 4)`` pose in ``frame_id`` at ``seconds``."""
        p, q = tf.pose_from_matrix(T)
        buf = bytearray(self._pose)
        _STAMP.pack_into(buf, self._pose_stamp_at, *sec_nanosec(seconds))
        self._pose7.pack_into(buf, self._pose_at, *p.tolist(), *q.tolist())
        return bytes(buf)

    def joints(self, q: np.ndarray, seconds: float) -> bytes:
        """``sensor_msgs/JointState`` of joint values (rad, order of ``joint_names``)."""
        buf = bytearray(self._joints)
        _STAMP.pack_into(buf, self._joints_stamp_at, *sec_nanosec(seconds))
        self._joints_n.pack_into(buf, self._joints_at, *np.asarray(q, dtype=float).tolist())
        return bytes(buf)

    def cloud(self, points: np.ndarray, intensity: np.ndarray, line: np.ndarray,
              seconds: float) -> bytes:
        """``sensor_msgs/PointCloud2`` (unordered, height 1, dense) of one scanner frame.

        :param points: ``(M, 3)`` m in ``frame_id``.
        :param intensity: ``(M,)``.
        :param line: ``(M,)`` laser line index (the ``ring`` field).
        :param seconds: stamp, s.
        """
        records = pc.pack(points, intensity, line, layout=self.layout)
        width = int(records.shape[0])
        row = self.layout.row_step(width)
        head = bytearray(self._cloud_head)
        _STAMP.pack_into(head, self._cloud_stamp_at, *sec_nanosec(seconds))
        _U32.pack_into(head, self._cloud_width_at, width)
        _U32.pack_into(head, self._cloud_row_at, row)
        _U32.pack_into(head, self._cloud_len_at, row)
        return b''.join((head, records.view(np.uint8), self._cloud_tail))


class TfEncoder:
    """Serialized ``tf2_msgs/TFMessage`` of a fixed list of moving frames (``/tf``).

    One :class:`SerializedTemplate` of seven TransformStamped; each call writes the stamp
    and the translation/rotation block of every transform into a copy (about 25 times
    cheaper than filling a TFMessage that rclpy converts).

    :param frames: ``(parent, child)`` per transform, in the order of the values.
    :raises ValueError: when a sentinel cannot be located exactly once (never expected).
    """

    def __init__(self, frames: Sequence[tuple]) -> None:
        """Serialize the sentinel message and locate its fields."""
        self.frames = [(str(a), str(b)) for a, b in frames]
        msg = TFMessage()
        for i, (parent, child) in enumerate(self.frames):
            t = TransformStamped()
            t.header.frame_id, t.child_frame_id = parent, child
            t.header.stamp = _sentinel_stamp(i)
            tr, rot = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z, rot.x, rot.y, rot.z, rot.w = _sentinel_values(7 * i, 7)
            msg.transforms.append(t)
        tpl = SerializedTemplate(msg, type(self).__name__)
        self._stamps = [tpl.stamp_offset(i) for i in range(len(self.frames))]
        self._values = [tpl.values_offset(7 * i, 7) for i in range(len(self.frames))]
        self._template = tpl.blob

    def encode(self, seconds: float, translations: np.ndarray, quats: np.ndarray) -> bytes:
        """Return the serialized TFMessage of one state.

        :param seconds: stamp of every transform, s (>= 0).
        :param translations: ``(K, 3)`` m, one row per frame pair.
        :param quats: ``(K, 4)`` (x, y, z, w).
        :returns: CDR bytes of ``tf2_msgs/msg/TFMessage``.
        """
        buf = bytearray(self._template)
        stamp = _STAMP.pack(*sec_nanosec(seconds))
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
