"""Conversions between the simulator core types and ROS messages (the only such module).

Plan messages are decoded by the planner's one decoder,
:func:`casescan_planner.conversions.plan_from_msg`.

Poses are scanner poses in the workpiece frame (``(4, 4)`` transforms in the core,
``geometry_msgs/Pose`` in messages); quaternions (x, y, z, w); times in s (core) and
``builtin_interfaces/Time`` (messages).
"""
from __future__ import annotations

import array
from typing import Any, Optional, Sequence

import numpy as np
from builtin_interfaces.msg import Time
from casescan_msgs.action import ExecuteScan
from casescan_msgs.msg import ScanProgress
from geometry_msgs.msg import Pose, PoseStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField

from casescan_planner.core import transforms as tf
from casescan_scanner_sim.core import executor as ex
from casescan_scanner_sim.core import pointcloud as pc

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
