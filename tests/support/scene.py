"""Reading a session bag's scene and time line back, independently of the code that wrote it.

Used by the scene system tests: the transforms of ``/tf_static`` and ``/tf`` are composed here
(a walk from child to parent, matrices from translation + quaternion), never through
``casescan_scanner_sim.core.scene``; the time line is the bag's own ``/clock`` messages.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Optional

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


def _header_offset(typestore: Any, msgtype: str) -> Optional[int]:
    """Byte offset of the first stamp of a ``msgtype`` CDR message, or None (no header).

    A message whose first field is a std_msgs/Header has its stamp (int32 sec, uint32 nanosec)
    right after the 4-byte CDR encapsulation header; one whose first field is a sequence of
    such messages (TFMessage, MarkerArray) has it after the uint32 length too. A
    rosgraph_msgs/Clock's value sits where a header stamp would.
    """
    fields = typestore.fielddefs[msgtype][1]
    if not fields:
        return None
    name, (kind, desc) = fields[0]
    if name == 'header' and desc == 'std_msgs/msg/Header' or msgtype == 'rosgraph_msgs/msg/Clock':
        return 4
    if kind.name == 'SEQUENCE' and desc[0][0].name == 'NAME':
        inner = typestore.fielddefs[desc[0][1]][1]
        if inner and inner[0][0] == 'header':
            return 8
    return None


@dataclass
class SceneBag:
    """What a session bag holds, read with rosbags.

    Every message's receive time and first header stamp come from its raw bytes (fast);
    messages are decoded in full only for the small latched topics, every ``sample``-th
    message of the others, and the ``/tf`` messages that match a decoded ``scanner_pose``.

    :ivar times: topic (relative to the namespace) -> (N, 2) receive time and first header
        stamp (NaN when the type has no header or an empty sequence), simulated s.
    :ivar messages: topic -> list of (receive time s, decoded message) of the decoded ones.
    :ivar types: topic -> message type.
    :ivar tf_by_stamp: (sec, nanosec) -> decoded ``/tf`` message at that stamp (only those
        matching a decoded ``scanner_pose``).
    """

    times: dict[str, np.ndarray] = field(default_factory=dict)
    messages: dict[str, list[tuple[float, Any]]] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    tf_by_stamp: dict[tuple[int, int], Any] = field(default_factory=dict)

    #: Topics decoded in full (few messages).
    FULL = ('/tf_static', 'robot_description', 'scan_plan', 'scan_path')

    @classmethod
    def read(cls, bag: Path, namespace: str = '/casescan', sample: int = 50,
             skip: tuple = ('points',)) -> 'SceneBag':
        """Read the bag.

        :param sample: decode every ``sample``-th message of the other topics.
        :param skip: topics never decoded in full (clouds: their stamps come from the raw
            bytes alone).
        """
        from rosbags.highlevel import AnyReader

        out = cls()
        times: dict[str, list[tuple[float, float]]] = {}
        tf_raw: dict[tuple[int, int], tuple[Any, bytes]] = {}
        wanted: list[tuple[int, int]] = []
        store = _typestore()
        offsets: dict[str, Optional[int]] = {}
        with AnyReader([Path(bag)], default_typestore=store) as reader:
            for conn, t_ns, raw in reader.messages():
                topic = conn.topic
                if topic.startswith(namespace + '/'):
                    topic = topic[len(namespace) + 1:]
                out.types[topic] = conn.msgtype
                if conn.msgtype not in offsets:
                    offsets[conn.msgtype] = _header_offset(store, conn.msgtype)
                at = offsets[conn.msgtype]
                stamp = float('nan')
                key = None
                if at is not None and len(raw) >= at + 8 and \
                        (at == 4 or struct.unpack_from('<I', raw, 4)[0] > 0):
                    key = struct.unpack_from('<iI', raw, at)
                    stamp = key[0] + 1e-9 * key[1]
                rows = times.setdefault(topic, [])
                rows.append((t_ns * 1e-9, stamp))
                if topic == '/tf' and key is not None:
                    tf_raw[key] = (conn, raw)
                decode = topic in cls.FULL or (
                    topic not in skip and topic != '/tf' and (len(rows) - 1) % sample == 0)
                if decode:
                    msg = reader.deserialize(raw, conn.msgtype)
                    out.messages.setdefault(topic, []).append((t_ns * 1e-9, msg))
                    if topic == 'scanner_pose':
                        wanted.append(key)
            for key in wanted:
                if key in tf_raw:
                    conn, raw = tf_raw[key]
                    out.tf_by_stamp[key] = reader.deserialize(raw, conn.msgtype)
        out.times = {t: np.array(rows, dtype=float) for t, rows in times.items()}
        return out

    def clock(self) -> np.ndarray:
        """(K, 2) receive time and /clock value of every /clock message, s."""
        return self.times['/clock']


def matrix(transform: Any) -> np.ndarray:
    """(4, 4) of a geometry_msgs/Transform or Pose."""
    if hasattr(transform, 'translation'):
        p, q = transform.translation, transform.rotation
    else:
        p, q = transform.position, transform.orientation
    return tf.pose_matrix((p.x, p.y, p.z), (q.x, q.y, q.z, q.w))


def lookup(edges: dict[str, Any], root: str, frame: str) -> np.ndarray:
    """Return root <- frame through edges child -> TransformStamped (walking to the parents)."""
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
    by_stamp = bag.tf_by_stamp
    errors = []
    for _, pose in bag.messages['scanner_pose']:
        key = (pose.header.stamp.sec, pose.header.stamp.nanosec)
        dyn = by_stamp.get(key)
        if dyn is None:
            raise KeyError(f'no /tf at the stamp of scanner_pose {key}')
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

    :returns: ``clock`` (first, last /clock value) and per topic ``count``, ``receive``
        (range of the receive times), ``stamps`` (range of the first header stamps; of the
        values for /clock; None without headers) and ``offset`` (range of header stamp -
        receive time over every message's first stamp and every header of the decoded ones;
        None without headers).
    """
    clock = bag.clock()
    out: dict[str, Any] = {'clock': (float(clock[:, 1].min()), float(clock[:, 1].max())),
                           'topics': {}}
    for topic, rows in bag.times.items():
        known = np.isfinite(rows[:, 1])
        offsets = list(rows[known, 1] - rows[known, 0])
        offsets += [stamp_s(h.stamp) - r for r, m in bag.messages.get(topic, [])
                    for h in headers(m)]
        out['topics'][topic] = {
            'count': len(rows), 'receive': (float(rows[:, 0].min()), float(rows[:, 0].max())),
            'stamps': (float(rows[known, 1].min()), float(rows[known, 1].max()))
            if known.any() else None,
            'offset': (min(offsets), max(offsets)) if offsets else None}
    return out
