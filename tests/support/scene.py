"""Reading a session bag's scene and time line back, independently of the code that wrote it.

Used by the scene system tests: the transforms of ``/tf_static`` and ``/tf`` are composed here
(a walk from child to parent, matrices from translation + quaternion), never through
``casescan_scanner_sim.core.scene``; the time line is the bag's own ``/clock`` messages.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from casescan_planner.core import transforms as tf

SRC = Path(__file__).resolve().parents[2] / 'ros2_ws' / 'src'


def _typestore() -> Any:
    from casescan_bringup.core.bag import make_typestore
    return make_typestore([('casescan_msgs', SRC / 'casescan_msgs' / 'msg')])


def stamp_s(t: Any) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return float(t.sec) + 1e-9 * float(t.nanosec)


def headers(msg: Any) -> Iterator[Any]:
    """Every std_msgs/Header of a message: its own, and those of its transforms/markers."""
    if hasattr(msg, 'header'):
        yield msg.header
    for name in ('transforms', 'markers'):
        for item in getattr(msg, name, ()) or ():
            if hasattr(item, 'header'):
                yield item.header


@dataclass
class SceneBag:
    """What a session bag holds, read with rosbags.

    :ivar messages: topic (relative to the namespace) -> list of (receive time s, message).
    :ivar types: topic -> message type.
    """

    messages: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)

    @classmethod
    def read(cls, bag: Path, namespace: str = '/casescan', skip: tuple = ('points',)
             ) -> 'SceneBag':
        """Read every message (``skip``: topics whose bodies are not decoded, e.g. clouds:
        only their headers are kept, decoded from the raw bytes' leading Header)."""
        from rosbags.highlevel import AnyReader

        out = cls()
        with AnyReader([Path(bag)], default_typestore=_typestore()) as reader:
            for conn, t_ns, raw in reader.messages():
                topic = conn.topic
                if topic.startswith(namespace + '/'):
                    topic = topic[len(namespace) + 1:]
                out.types[topic] = conn.msgtype
                if topic in skip:
                    # a message that starts with a std_msgs/Header: its stamp follows the
                    # 4-byte CDR encapsulation header (int32 sec, uint32 nanosec)
                    sec, nsec = struct.unpack_from('<iI', raw, 4)
                    msg: Any = _HeaderOnly(_Header(_Time(sec, nsec)))
                else:
                    msg = reader.deserialize(raw, conn.msgtype)
                out.messages.setdefault(topic, []).append((t_ns * 1e-9, msg))
        return out

    def clock(self) -> np.ndarray:
        """(K, 2) receive time and /clock value of every /clock message, s."""
        return np.array([(r, stamp_s(m.clock)) for r, m in self.messages.get('/clock', [])])


@dataclass
class _Time:
    sec: int
    nanosec: int


@dataclass
class _Header:
    stamp: _Time


@dataclass
class _HeaderOnly:
    header: _Header


def matrix(transform: Any) -> np.ndarray:
    """(4, 4) of a geometry_msgs/Transform or Pose."""
    if hasattr(transform, 'translation'):
        p, q = transform.translation, transform.rotation
    else:
        p, q = transform.position, transform.orientation
    return tf.pose_matrix((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def lookup(edges: dict[str, Any], root: str, frame: str) -> np.ndarray:
    """root <- frame through edges child -> TransformStamped (walking to the parents)."""
    T = np.eye(4)
    seen = set()
    while frame != root:
        if frame in seen or frame not in edges:
            raise KeyError(f'{frame} does not reach {root}')
        seen.add(frame)
        t = edges[frame]
        T = matrix(t.transform) @ T
        frame = t.header.frame_id
    return T


def scanner_pose_errors(bag: SceneBag, world: str = 'world', workpiece: str = 'workpiece',
                        scanner: str = 'scanner') -> np.ndarray:
    """Position (m) and angle (rad) error of every scanner_pose against TF at its stamp.

    :returns: (N, 2): |dp| and the rotation angle between the pose from TF
        (world <- workpiece)^-1 (world <- scanner) and the recorded ``scanner_pose``.
    """
    static: dict[str, Any] = {}
    for _, msg in bag.messages['/tf_static']:
        for t in msg.transforms:
            static[t.child_frame_id] = t
    by_stamp: dict[tuple, Any] = {}
    for _, msg in bag.messages['/tf']:
        key = (msg.transforms[0].header.stamp.sec, msg.transforms[0].header.stamp.nanosec)
        by_stamp[key] = msg
    errors = []
    for _, pose in bag.messages['scanner_pose']:
        key = (pose.header.stamp.sec, pose.header.stamp.nanosec)
        dyn = by_stamp[key]
        edges = dict(static)
        edges.update({t.child_frame_id: t for t in dyn.transforms})
        T = np.linalg.inv(lookup(edges, world, workpiece)) @ lookup(edges, world, scanner)
        P = matrix(pose.pose)
        angle = tf.quat_angle_between(tf.quat_from_matrix(T[:3, :3]),
                                      tf.quat_from_matrix(P[:3, :3]))
        errors.append((np.linalg.norm(T[:3, 3] - P[:3, 3]), float(angle)))
    return np.array(errors)


def time_line(bag: SceneBag) -> dict[str, Any]:
    """How every stamp of the bag sits on the simulated time line of its /clock.

    :returns: ``clock`` (first, last /clock value), ``wall_span`` (the clock messages'
        receive-time span is simulated too, so this is the recorder's view), and per topic
        the worst ``stamp - receive`` offsets (header stamps against the recorder's receive
        time on the simulated clock) and the receive times' range.
    """
    clock = bag.clock()
    out: dict[str, Any] = {'clock': (float(clock[:, 1].min()), float(clock[:, 1].max())),
                           'clock_receive_offset': float(np.abs(clock[:, 0] - clock[:, 1])
                                                         .max()),
                           'topics': {}}
    for topic, items in bag.messages.items():
        offsets = [stamp_s(h.stamp) - r for r, m in items for h in headers(m)]
        receive = [r for r, _ in items]
        out['topics'][topic] = {
            'count': len(items), 'receive': (min(receive), max(receive)),
            'offset': (min(offsets), max(offsets)) if offsets else None}
    return out
