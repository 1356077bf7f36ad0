"""The cell as a tree of frames (SPEC 4.2, REP-105): what ``/tf_static`` and ``/tf`` carry.

ROS-free. The robot's part of the tree is read from the URDF the simulator loads into
PyBullet (:func:`~casescan_scanner_sim.core.robot_model.build_urdf` of the cell's scanner
mount), joint by joint, as ``robot_state_publisher`` would: fixed joints are static
transforms, revolute joints move with the joint values. The cell's part comes from the
cell layout::

    world ─┬─ base_link ─ link_1 ─ … ─ link_6 ─ flange ─ tool0 ─┬─ scanner_bracket
           │                                                     └─ scanner
           ├─ positioner_base ─ workpiece      (turntable yaw: dynamic)
           └─ tracker

Static: ``world -> base_link``, ``world -> positioner_base``, ``world -> tracker`` and the
URDF's fixed joints (``link_6 -> flange``, ``flange -> tool0``, ``tool0 -> scanner``, ...).
Dynamic: one transform per revolute joint (parent link -> child link) and
``positioner_base -> workpiece``. Frame names are :class:`SceneFrames` (the robot's link
names come from the URDF, with an optional prefix as ``robot_state_publisher``'s
``frame_prefix``). Transforms are ``(4, 4)`` parent <- child, m; quaternions (x, y, z, w).
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from casescan_planner.core import transforms as tf

from casescan_scanner_sim.errors import SceneError

#: A ROS frame id: letters, digits, ``_`` and ``/`` separated names, no leading ``/``
#: (tf2 refuses frame ids that start with a slash).
_FRAME_ID = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$')


@dataclass(frozen=True)
class UrdfJoint:
    """One joint of a URDF.

    :param name: joint name.
    :param kind: URDF joint type (``'revolute'``, ``'continuous'``, ``'fixed'``, ...).
    :param parent: parent link.
    :param child: child link.
    :param origin: parent link <- joint frame at zero joint value, ``(4, 4)``, m.
    :param axis: unit rotation axis in the joint frame, ``(3,)``.
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray


def _floats(text: Optional[str], count: int, what: str) -> np.ndarray:
    values = (text or ' '.join(['0'] * count)).split()
    try:
        arr = np.array([float(v) for v in values], dtype=float)
    except ValueError:
        raise SceneError(f'URDF {what} must be {count} numbers, got {text!r}') from None
    if arr.shape != (count,) or not np.all(np.isfinite(arr)):
        raise SceneError(f'URDF {what} must be {count} finite numbers, got {text!r}')
    return arr


def urdf_joints(urdf: str) -> Tuple[UrdfJoint, ...]:
    """Parse the joints of a URDF.

    :param urdf: URDF XML text.
    :returns: the joints in file order.
    :raises SceneError: on malformed XML, a joint without parent/child, a moving joint type
        other than revolute/continuous, or bad numbers.
    """
    try:
        root = ET.fromstring(urdf)
    except ET.ParseError as exc:
        raise SceneError(f'robot description is not valid XML: {exc}') from None
    if root.tag != 'robot':
        raise SceneError(f'robot description root element must be <robot>, got <{root.tag}>')
    joints = []
    for el in root.findall('joint'):
        name, kind = el.get('name', ''), el.get('type', '')
        parent, child = el.find('parent'), el.find('child')
        if parent is None or child is None or not parent.get('link') or not child.get('link'):
            raise SceneError(f'URDF joint {name!r} needs <parent link=...> and <child link=...>')
        if kind not in ('fixed', 'revolute', 'continuous'):
            raise SceneError(f'URDF joint {name!r}: type {kind!r} not supported (fixed, '
                             'revolute, continuous)')
        origin = el.find('origin')
        xyz = _floats(origin.get('xyz') if origin is not None else None, 3, f'{name} xyz')
        rpy = _floats(origin.get('rpy') if origin is not None else None, 3, f'{name} rpy')
        T = np.eye(4)
        T[:3, :3] = tf.matrix_from_rpy(*rpy)
        T[:3, 3] = xyz
        axis_el = el.find('axis')
        axis = _floats(axis_el.get('xyz') if axis_el is not None else '1 0 0', 3,
                       f'{name} axis')
        if kind != 'fixed':
            norm = float(np.linalg.norm(axis))
            if norm < 1e-12:
                raise SceneError(f'URDF joint {name!r} has a zero axis')
            axis = axis / norm
        joints.append(UrdfJoint(name, kind, parent.get('link'), child.get('link'), T, axis))
    return tuple(joints)


@dataclass(frozen=True)
class SceneFrames:
    """Frame ids of the cell (SPEC 4.2; parameters of the simulator).

    :param world: the cell's fixed frame (floor, z up).
    :param positioner: the positioner's base on the floor.
    :param tracker: the optical tracker (z = viewing axis).
    :param workpiece: the casing (origin at its bottom centre, z up its axis); plans, points
        and ``scanner_pose`` are in it.
    :param robot_prefix: prefix of every robot link frame (``base_link`` ... ``scanner``),
        as ``robot_state_publisher``'s ``frame_prefix``; '' = the URDF's link names.
    :raises SceneError: on an empty, malformed or repeated frame id.
    """

    world: str = 'world'
    positioner: str = 'positioner_base'
    tracker: str = 'tracker'
    workpiece: str = 'workpiece'
    robot_prefix: str = ''

    def __post_init__(self) -> None:
        """Validate the frame ids."""
        names = {'world': self.world, 'positioner': self.positioner, 'tracker': self.tracker,
                 'workpiece': self.workpiece}
        for key, value in names.items():
            if not isinstance(value, str) or not _FRAME_ID.match(value):
                raise SceneError(f'frame {key} must be a frame id (letters, digits, _ and / '
                                 f'between names, no leading /), got {value!r}')
        if len(set(names.values())) != len(names):
            raise SceneError(f'frame ids must differ, got {names}')
        p = self.robot_prefix
        if not isinstance(p, str) or (p and not _FRAME_ID.match(p.rstrip('/'))):
            raise SceneError(f'robot frame prefix must be empty or a frame id prefix such as '
                             f"'robot1/', got {p!r}")

    def robot(self, link: str) -> str:
        """Frame id of a robot link (with the prefix)."""
        return self.robot_prefix + link


@dataclass(frozen=True)
class FrameTransform:
    """A transform of the tree.

    :param parent: parent frame id.
    :param child: child frame id.
    :param matrix: parent <- child, ``(4, 4)``, m.
    """

    parent: str
    child: str
    matrix: np.ndarray

    def translation_quat(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return the translation (m) and quaternion (x, y, z, w) of :attr:`matrix`."""
        return tf.pose_from_matrix(self.matrix)


class CellScene:
    """The frame tree of one cell layout and robot description.

    :param layout: the cell (``robot_base``, ``positioner_base``, ``tracker``,
        ``world_from_workpiece(yaw)``, ``world_from_workpiece_batch(yaw)``), see
        :class:`~casescan_scanner_sim.core.cell.CellLayout`.
    :param urdf: the robot description the simulator uses (URDF XML).
    :param frames: frame ids.
    :raises SceneError: when the URDF's tree does not hang from one root link or two frames
        of the cell share a name with a robot link.
    """

    def __init__(self, layout: Any, urdf: str, frames: Optional[SceneFrames] = None) -> None:
        """Read the URDF's joints and check the tree."""
        self.layout = layout
        self.urdf = urdf
        self.frames = frames or SceneFrames()
        self.joints = urdf_joints(urdf)
        children = [j.child for j in self.joints]
        if len(set(children)) != len(children):
            raise SceneError('URDF: a link is the child of two joints')
        parents = {j.parent for j in self.joints}
        roots = sorted(parents - set(children))
        if len(roots) != 1:
            raise SceneError(f'URDF: the joints must form one tree, roots found: {roots}')
        self.root_link = roots[0]
        links = set(children) | parents
        fr = self.frames
        clash = sorted({fr.world, fr.positioner, fr.tracker, fr.workpiece}
                       & {fr.robot(link) for link in links})
        if clash:
            raise SceneError(f'cell frames {clash} are also robot links of the URDF')
        self.moving = tuple(j for j in self.joints if j.kind != 'fixed')
        #: Names of the moving joints (the order of the joint values ``q``).
        self.joint_names = tuple(j.name for j in self.moving)
        # The turntable is a revolute joint too: the cell composes world <- workpiece as
        # world_from_workpiece(0) @ Rz(yaw) (cell.py), so positioner <- workpiece is a fixed
        # origin followed by a rotation about the workpiece z axis. Checked here, so the
        # fast form below can never disagree with the layout.
        world_from_positioner = np.asarray(layout.positioner_base, dtype=float)
        turntable = tf.invert_transform(world_from_positioner) @ \
            np.asarray(layout.world_from_workpiece(0.0), dtype=float)
        probe = 1.0
        Rz = np.eye(4)
        Rz[:3, :3] = tf.rot_z(probe)
        if not np.allclose(np.asarray(layout.world_from_workpiece(probe)),
                           world_from_positioner @ turntable @ Rz, atol=1e-9):
            raise SceneError('cell layout: world_from_workpiece(yaw) is not '
                             'world_from_workpiece(0) turned by yaw about the workpiece z axis')
        self._world_from_positioner = world_from_positioner
        origins = [j.origin for j in self.moving] + [turntable]
        axes = np.array([j.axis for j in self.moving] + [[0.0, 0.0, 1.0]])
        self._origin_t = np.array([T[:3, 3] for T in origins])
        # origin * axis_angle(a) = sin(a/2) origin * (axis, 0) + cos(a/2) origin: the
        # quaternion of a moving frame is linear in (sin(a/2), cos(a/2)), with these two
        # constant quaternions (axis_angle(pi) = (axis, 0))
        origin_q = tf.quat_from_matrix(np.array([T[:3, :3] for T in origins]))
        self._q_sin = tf.quat_multiply(origin_q, tf.quat_from_axis_angle(
            axes, np.full(len(axes), np.pi)))
        self._q_cos = origin_q

    # ------------------------------------------------------------------ static
    def static_transforms(self) -> List[FrameTransform]:
        """Return every transform that does not move: cell frames, the URDF's fixed joints.

        :returns: transforms, parent <- child.
        """
        fr = self.frames
        out = [FrameTransform(fr.world, fr.robot(self.root_link),
                              np.asarray(self.layout.robot_base, dtype=float)),
               FrameTransform(fr.world, fr.positioner, self._world_from_positioner.copy()),
               FrameTransform(fr.world, fr.tracker,
                              np.asarray(self.layout.tracker, dtype=float))]
        out += [FrameTransform(fr.robot(j.parent), fr.robot(j.child), j.origin.copy())
                for j in self.joints if j.kind == 'fixed']
        return out

    # ------------------------------------------------------------------ dynamic
    def dynamic_frames(self) -> List[Tuple[str, str]]:
        """Return (parent, child) of every moving transform, in the order of :meth:`dynamic`.

        :returns: one pair per moving joint, then ``positioner -> workpiece``.
        """
        fr = self.frames
        return [(fr.robot(j.parent), fr.robot(j.child)) for j in self.moving] + \
            [(fr.positioner, fr.workpiece)]

    def dynamic(self, q: np.ndarray, yaw: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return the moving transforms for joint values and turntable yaws, vectorised.

        :param q: joint values, rad, ``(J,)`` or ``(N, J)`` in :attr:`joint_names` order.
        :param yaw: turntable yaw, rad, scalar or ``(N,)``.
        :returns: translations ``([N,] J + 1, 3)`` m and quaternions ``([N,] J + 1, 4)``
            (x, y, z, w) in :meth:`dynamic_frames` order.
        :raises SceneError: on shapes that do not match the joints.
        """
        qa = np.asarray(q, dtype=float)
        single = qa.ndim == 1
        qa = qa.reshape(1, -1) if single else qa
        n_j = len(self.moving)
        if qa.ndim != 2 or qa.shape[1] != n_j:
            raise SceneError(f'joint values must have shape ({n_j},) or (N, {n_j}), got '
                             f'{np.asarray(q).shape}')
        n = qa.shape[0]
        ya = np.broadcast_to(np.asarray(yaw, dtype=float).reshape(-1), (n,))
        half = 0.5 * np.concatenate([qa, ya[:, None]], axis=1)[..., None]    # (N, J + 1, 1)
        # each moving frame = its origin, then the rotation about its axis by its angle
        quats = np.sin(half) * self._q_sin + np.cos(half) * self._q_cos
        trans = np.broadcast_to(self._origin_t, quats.shape[:2] + (3,)).copy()
        if single:
            return trans[0], quats[0]
        return trans, quats

    # ------------------------------------------------------------------ lookups
    def world_poses(self, q: np.ndarray, yaw: float) -> Dict[str, np.ndarray]:
        """Return the world pose of every frame of the tree for one state (composed).

        :param q: joint values, rad, ``(J,)``.
        :param yaw: turntable yaw, rad.
        :returns: frame id -> world <- frame, ``(4, 4)``.
        """
        edges: Dict[str, Tuple[str, np.ndarray]] = {
            t.child: (t.parent, t.matrix) for t in self.static_transforms()}
        trans, quats = self.dynamic(np.asarray(q, dtype=float), yaw)
        for (parent, child), p, qt in zip(self.dynamic_frames(), trans, quats):
            edges[child] = (parent, tf.pose_matrix(p, qt))
        return compose_tree(edges, self.frames.world)


def compose_tree(edges: Dict[str, Tuple[str, np.ndarray]], root: str) -> Dict[str, np.ndarray]:
    """Return the pose in ``root`` of every frame of a tree: child -> (parent, parent <- child).

    :param edges: the tree.
    :param root: the frame every chain ends in.
    :returns: frame id -> root <- frame (``root`` itself included).
    :raises SceneError: on a cycle or a frame whose chain does not reach ``root``.
    """
    out: Dict[str, np.ndarray] = {root: np.eye(4)}

    def resolve(frame: str, seen: Sequence[str]) -> np.ndarray:
        if frame in out:
            return out[frame]
        if frame in seen:
            raise SceneError(f'frame tree has a cycle through {frame!r}')
        if frame not in edges:
            raise SceneError(f'frame {frame!r} is not connected to {root!r}')
        parent, T = edges[frame]
        out[frame] = resolve(parent, list(seen) + [frame]) @ T
        return out[frame]

    for frame in list(edges):
        resolve(frame, [])
    return out
