"""Model of the ABB IRB 6700-200/2.60 with the scanner tool (SPEC section 6), ROS-free.

This module is the single source of truth for the robot: the joint table (origins, axes,
limits, speeds), the ortho-parallel-wrist (OPW) parameters of the closed-form kinematics,
the simple collision shapes of every link and the scanner tool, and the URDF generated from
them (the files in ``urdf/`` are this generator's output; a test keeps them in sync).

Frames: ``base_link`` is the robot base on the floor (z up, x forward = the direction the
arm points at ``q = 0``); ``link_1`` .. ``link_6`` follow the joints; ``flange`` coincides
with ``link_6``; ``tool0`` = ``flange`` rotated rpy(0, 90 deg, 0), so ``tool0`` z points out
of the flange. The scanner tool hangs on ``tool0``: a bracket (``scanner_bracket``) and the
scanner body whose ``scanner`` frame is the optical origin (z = viewing direction, x =
transverse field / travel direction, y = z x x, docs/DEVELOPING.md).

OPW model (Brandstoetter, Angerer, Hofbaur 2014): OPW joint angles ``theta`` and URDF joint
values ``q`` are related by ``theta = sign * q + offset`` with the :data:`IRB6700_OPW`
signs and offsets. In the OPW zero pose the arm stands straight up; the URDF zero pose has
the forearm horizontal, hence the offset of +90 deg on joint 3.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple
from xml.sax.saxutils import escape

import numpy as np

from casescan_planner.core import cell as cell_description
from casescan_planner.core import transforms as tf

from casescan_scanner_sim.errors import KinematicsError

#: Joint names of the robot in chain order (as in ROS-Industrial's ABB support packages).
JOINT_NAMES: Tuple[str, ...] = ('joint_1', 'joint_2', 'joint_3', 'joint_4', 'joint_5',
                                'joint_6')
#: Link names from the base to the flange.
LINK_NAMES: Tuple[str, ...] = ('base_link', 'link_1', 'link_2', 'link_3', 'link_4', 'link_5',
                               'link_6')


@dataclass(frozen=True)
class JointSpec:
    """One revolute joint of the robot (SPEC section 6).

    :param name: joint name.
    :param parent: parent link name.
    :param child: child link name.
    :param origin: joint origin in the parent link frame, m, ``(3,)``; the joint frame has
        the parent's orientation (all origin rpy are zero on this robot).
    :param axis: rotation axis in the joint frame, unit ``(3,)``.
    :param lower: lower position limit, rad.
    :param upper: upper position limit, rad.
    :param velocity: maximum speed, rad/s.
    """

    name: str
    parent: str
    child: str
    origin: Tuple[float, float, float]
    axis: Tuple[float, float, float]
    lower: float
    upper: float
    velocity: float


def _deg(x: float) -> float:
    return math.radians(x)


#: Joint table of the IRB 6700-200/2.60 (SPEC section 6; limits and speeds in rad, rad/s).
IRB6700_JOINTS: Tuple[JointSpec, ...] = (
    JointSpec('joint_1', 'base_link', 'link_1', (0.0, 0.0, 0.780), (0.0, 0.0, 1.0),
              _deg(-170.0), _deg(170.0), _deg(110.0)),
    JointSpec('joint_2', 'link_1', 'link_2', (0.320, 0.0, 0.0), (0.0, 1.0, 0.0),
              _deg(-65.0), _deg(85.0), _deg(110.0)),
    JointSpec('joint_3', 'link_2', 'link_3', (0.0, 0.0, 1.125), (0.0, 1.0, 0.0),
              _deg(-180.0), _deg(70.0), _deg(110.0)),
    JointSpec('joint_4', 'link_3', 'link_4', (0.0, 0.0, 0.200), (1.0, 0.0, 0.0),
              _deg(-300.0), _deg(300.0), _deg(190.0)),
    JointSpec('joint_5', 'link_4', 'link_5', (1.1425, 0.0, 0.0), (0.0, 1.0, 0.0),
              _deg(-130.0), _deg(130.0), _deg(150.0)),
    JointSpec('joint_6', 'link_5', 'link_6', (0.200, 0.0, 0.0), (1.0, 0.0, 0.0),
              _deg(-360.0), _deg(360.0), _deg(210.0)),
)

#: Joint position limits, rad, ``(6, 2)`` rows (lower, upper).
IRB6700_LIMITS: np.ndarray = np.array([[j.lower, j.upper] for j in IRB6700_JOINTS])
IRB6700_LIMITS.setflags(write=False)
#: Joint speed limits, rad/s, ``(6,)``.
IRB6700_SPEED_LIMITS: np.ndarray = np.array([j.velocity for j in IRB6700_JOINTS])
IRB6700_SPEED_LIMITS.setflags(write=False)
#: Orientation of ``tool0`` relative to ``flange`` (rpy, rad).
TOOL0_RPY: Tuple[float, float, float] = (0.0, math.pi / 2.0, 0.0)


@dataclass(frozen=True)
class OPWParameters:
    """Geometry of an ortho-parallel-wrist robot (Brandstoetter et al. 2014, Fig. 1).

    :param a1: horizontal offset of joint 2 from the joint-1 axis, m.
    :param a2: offset of the forearm axis from joint 3, perpendicular to the forearm, m
        (negative when the forearm lies above joint 3 in the URDF zero pose).
    :param b: lateral offset of the arm plane from the joint-1 axis, m.
    :param c1: height of joint 2 above the base, m.
    :param c2: upper arm length (joint 2 to joint 3), m.
    :param c3: forearm length (joint 3 to the wrist centre, along the forearm), m.
    :param c4: wrist centre to flange (``tool0`` origin), m.
    :param offsets: ``theta - sign * q`` per joint, rad, ``(6,)``.
    :param signs: +1 or -1 per joint, ``(6,)``.
    """

    a1: float
    a2: float
    b: float
    c1: float
    c2: float
    c3: float
    c4: float
    offsets: Tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    signs: Tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        """Validate the parameters."""
        vals = (self.a1, self.a2, self.b, self.c1, self.c2, self.c3, self.c4)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise KinematicsError(f'OPW parameters must be finite numbers, got {vals}')
        if self.c2 <= 0.0 or self.c3 <= 0.0 or self.c4 < 0.0:
            raise KinematicsError('OPW parameters need c2 > 0, c3 > 0 and c4 >= 0, got '
                                  f'c2={self.c2}, c3={self.c3}, c4={self.c4}')
        if len(self.offsets) != 6 or len(self.signs) != 6:
            raise KinematicsError('OPW offsets and signs need 6 entries each')
        if not all(s in (1.0, -1.0) for s in self.signs):
            raise KinematicsError(f'OPW signs must be +1 or -1, got {self.signs}')


#: OPW parameters of the IRB 6700-200/2.60 that reproduce the URDF chain exactly.
IRB6700_OPW = OPWParameters(a1=0.320, a2=-0.200, b=0.0, c1=0.780, c2=1.125, c3=1.1425,
                            c4=0.200, offsets=(0.0, 0.0, math.pi / 2.0, 0.0, 0.0, 0.0),
                            signs=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0))


# ----------------------------------------------------------------------------- shapes
@dataclass(frozen=True)
class Shape:
    """A primitive collision/visual shape of a link.

    :param kind: ``'box'`` (``size`` = full extents x, y, z, m) or ``'cylinder'``
        (``size`` = (radius, length), m, axis along the shape's local z).
    :param size: dimensions, see ``kind``.
    :param xyz: shape origin in the link frame, m.
    :param rpy: shape orientation in the link frame, rad (URDF convention).
    """

    kind: str
    size: Tuple[float, ...]
    xyz: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: Tuple[float, float, float] = (0.0, 0.0, 0.0)


_ALONG_X = (0.0, math.pi / 2.0, 0.0)
_ALONG_Y = (math.pi / 2.0, 0.0, 0.0)

#: Collision shapes of the robot links (sizes from the IRB 6700 dimension drawings,
#: rounded up: each shape envelopes the real casting of its link).
LINK_SHAPES: Dict[str, Tuple[Shape, ...]] = {
    # Foot of the robot: 1.0 x 0.72 m footprint, 0.45 m high.
    'base_link': (Shape('box', (1.00, 0.72, 0.45), (-0.05, 0.0, 0.225)),),
    # Rotating base (frame at the shoulder height 0.78 m) and the joint-2 gear housing.
    'link_1': (Shape('box', (0.90, 0.80, 0.38), (0.05, 0.0, -0.14)),
               Shape('cylinder', (0.30, 0.70), (0.32, 0.0, 0.0), _ALONG_Y)),
    # Upper arm, joint 2 to joint 3 (1.125 m).
    'link_2': (Shape('box', (0.32, 0.36, 1.30), (0.0, 0.0, 0.5625)),),
    # Elbow housing with the wrist motors behind it (joint-4 axis 0.2 m above joint 3).
    'link_3': (Shape('box', (0.72, 0.44, 0.44), (-0.09, 0.0, 0.17)),),
    # Forearm tube along x, then the wrist fork: two cheeks beside the joint-5 housing
    # (|y| 0.13-0.18 m), so the flange can swing through the fork up to q5 = +/-130 deg.
    'link_4': (Shape('cylinder', (0.14, 0.58), (0.56, 0.0, 0.0), _ALONG_X),
               Shape('box', (0.34, 0.05, 0.22), (1.02, 0.155, 0.0)),
               Shape('box', (0.34, 0.05, 0.22), (1.02, -0.155, 0.0))),
    # Wrist housing around joint 5 and the neck to the flange.
    'link_5': (Shape('cylinder', (0.12, 0.26), (0.0, 0.0, 0.0), _ALONG_Y),
               Shape('cylinder', (0.10, 0.17), (0.085, 0.0, 0.0), _ALONG_X)),
    # Tool flange disc (frame at the flange face).
    'link_6': (Shape('cylinder', (0.10, 0.03), (-0.015, 0.0, 0.0), _ALONG_X),),
}

#: Link masses, kg: an estimated split of the robot's 1170 kg (ABB 3HAC044265), 1.3 kg for
#: the MetraSCAN-class scanner and 0.6 kg for its bracket. The simulator is kinematic; the
#: masses only make the URDF complete (PyBullet and Gazebo expect inertials). Frame-only
#: links (``flange``, ``tool0``) carry 1 g so no importer substitutes a default of 1 kg.
LINK_MASSES: Dict[str, float] = {'base_link': 260.0, 'link_1': 330.0, 'link_2': 230.0,
                                 'link_3': 190.0, 'link_4': 110.0, 'link_5': 40.0,
                                 'link_6': 10.0, 'flange': 0.001, 'tool0': 0.001,
                                 'scanner_bracket': 0.6, 'scanner': 1.3}

#: Scanner body (MetraSCAN 3D class): full extents in the ``scanner`` frame, m: 0.30 along x
#: (transverse, the stereo baseline), 0.15 along y, 0.10 deep along -z behind the optical
#: origin (the optical origin is the centre of the front face).
SCANNER_BODY_SIZE: Tuple[float, float, float] = (0.30, 0.15, 0.10)
#: Radius of the bracket strut between the flange and the back of the scanner, m.
SCANNER_BRACKET_RADIUS = 0.045
#: Length of the straight bracket between the flange face and the scanner's back face, m.
SCANNER_BRACKET_LENGTH = 0.06


def _box_exit(direction: np.ndarray) -> np.ndarray:
    """Point where a ray from the body centre along ``direction`` leaves the scanner body.

    :param direction: unit vector in the ``scanner`` frame.
    :returns: the point, ``scanner`` frame, m.
    """
    centre = np.array([0.0, 0.0, -SCANNER_BODY_SIZE[2] / 2.0])
    half = np.asarray(SCANNER_BODY_SIZE, dtype=float) / 2.0
    with np.errstate(divide='ignore'):
        t = np.where(np.abs(direction) > 1e-12, half / np.abs(direction), np.inf)
    return centre + float(t.min()) * direction


def angled_mount(angle: float, gap: float = SCANNER_BRACKET_LENGTH) -> np.ndarray:
    """Scanner mount ``tool0 -> scanner`` of a bracket tilted by ``angle`` about scanner x.

    ``tool0`` z (the flange axis, pointing from the flange into the tool) is
    ``cos(angle) z_s + sin(angle) y_s`` in the scanner frame and ``tool0`` x = scanner x: at
    0 the scanner looks straight along the flange axis; at 90 deg it looks sideways and the
    flange sits on the scanner's ``-y`` face (the robot holds it from "above" when scanner y
    points down the wall). The flange is ``gap`` in front of the point where the flange
    axis enters the scanner body (the bracket strut).

    :param angle: bracket angle, rad, in [0, pi/2].
    :param gap: flange-to-body distance along the flange axis, m (>= 0).
    :returns: (4, 4) transform ``tool0 <- scanner``.
    :raises KinematicsError: on values out of range.
    """
    if not (math.isfinite(angle) and 0.0 <= angle <= math.pi / 2.0 + 1e-12):
        raise KinematicsError(f'bracket angle must be in [0, pi/2] rad, got {angle}')
    if not (math.isfinite(gap) and gap >= 0.0):
        raise KinematicsError(f'bracket gap must be >= 0 m, got {gap}')
    z_t = np.array([0.0, math.sin(angle), math.cos(angle)])       # tool0 z in scanner
    entry = _box_exit(-z_t)
    R = tf.rot_x(-angle)                                            # scanner <- tool0
    T_st = np.eye(4)
    T_st[:3, :3] = R
    T_st[:3, 3] = entry - gap * z_t
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ T_st[:3, 3]
    return T


#: Bracket angle of the default cell's mount, rad (see the cell layout study in docs/ and
#: ``casescan_planner.core.cell.default_cell``).
DEFAULT_BRACKET_ANGLE = math.radians(90.0)
#: Mount ``tool0 -> scanner`` (4, 4) of the default cell (defined in the cell description;
#: :func:`angled_mount` at :data:`DEFAULT_BRACKET_ANGLE` with a 0.06 m strut gives it, a test
#: checks that); the shipped URDF with the scanner is built with it.
DEFAULT_SCANNER_MOUNT: np.ndarray = cell_description.DEFAULT_SCANNER_MOUNT

#: Links that move rigidly together with the flange (no joint between them).
TOOL_LINKS: Tuple[str, ...] = ('link_6', 'flange', 'tool0', 'scanner_bracket', 'scanner')


def scanner_shapes(scanner_mount: np.ndarray) -> Tuple[Tuple[Shape, ...], Tuple[Shape, ...]]:
    """Collision shapes of the bracket (in ``tool0``) and of the scanner (in ``scanner``).

    The bracket is a strut along the flange axis from the flange face (``tool0`` origin) to
    the point where that axis enters the scanner body (see :func:`angled_mount`).

    :param scanner_mount: ``tool0 -> scanner`` transform, (4, 4), m.
    :returns: ``(bracket_shapes, scanner_shapes)``; the bracket tuple is empty when the back
        face touches the flange.
    :raises KinematicsError: on a malformed mount.
    """
    mount = _check_transform(scanner_mount, 'scanner_mount')
    depth = SCANNER_BODY_SIZE[2]
    body = (Shape('box', SCANNER_BODY_SIZE, (0.0, 0.0, -depth / 2.0)),)
    # Where the flange axis enters the body, in tool0 coordinates.
    inv = np.linalg.inv(mount)
    origin_s = inv[:3, 3]                  # tool0 origin in the scanner frame
    z_s = inv[:3, 2]                       # tool0 z in the scanner frame
    entry_s = _box_exit(-z_s)
    if np.dot(entry_s - origin_s, z_s) <= 1e-6:
        return (), body
    back = mount[:3, :3] @ entry_s + mount[:3, 3]
    length = float(np.linalg.norm(back))
    if length < 1e-6:
        return (), body
    axis = back / length
    # Orientation that maps the cylinder's local z onto the strut direction.
    pitch = math.atan2(math.hypot(axis[0], axis[1]), axis[2])
    yaw = math.atan2(axis[1], axis[0])
    rpy = tf.rpy_from_matrix(tf.rot_z(yaw) @ tf.rot_y(pitch))
    centre = back / 2.0
    bracket = (Shape('cylinder', (SCANNER_BRACKET_RADIUS, length),
                     (float(centre[0]), float(centre[1]), float(centre[2])),
                     (float(rpy[0]), float(rpy[1]), float(rpy[2]))),)
    return bracket, body


def _check_transform(T: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(T, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise KinematicsError(f'{name} must be a finite (4, 4) transform, got shape '
                              f'{arr.shape}')
    R = arr[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
        raise KinematicsError(f'{name} rotation part is not a proper rotation matrix')
    return arr


# ------------------------------------------------------------------------ chain FK
def chain_forward(q: Sequence[float]) -> Dict[str, np.ndarray]:
    """Forward kinematics by walking the URDF joint table (reference implementation).

    :param q: joint values, rad, ``(6,)``.
    :returns: link name -> (4, 4) pose in ``base_link`` for every link of the chain plus
        ``flange`` and ``tool0``.
    :raises KinematicsError: on a wrong shape.
    """
    qa = np.asarray(q, dtype=float)
    if qa.shape != (6,):
        raise KinematicsError(f'q must have shape (6,), got {qa.shape}')
    poses = {'base_link': np.eye(4)}
    T = np.eye(4)
    for j, val in zip(IRB6700_JOINTS, qa):
        origin = np.eye(4)
        origin[:3, 3] = j.origin
        rot = np.eye(4)
        rot[:3, :3] = _axis_rotation(np.asarray(j.axis), float(val))
        T = T @ origin @ rot
        poses[j.child] = T.copy()
    poses['flange'] = T.copy()
    tool = np.eye(4)
    tool[:3, :3] = tf.matrix_from_rpy(*TOOL0_RPY)
    poses['tool0'] = T @ tool
    return poses


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    if np.allclose(axis, (1.0, 0.0, 0.0)):
        return tf.rot_x(angle)
    if np.allclose(axis, (0.0, 1.0, 0.0)):
        return tf.rot_y(angle)
    if np.allclose(axis, (0.0, 0.0, 1.0)):
        return tf.rot_z(angle)
    raise KinematicsError(f'joint axis {axis} is not a principal axis')


# --------------------------------------------------------------------------- URDF
_COLORS = {'orange': (0.93, 0.45, 0.0, 1.0), 'grey': (0.35, 0.35, 0.38, 1.0),
           'dark': (0.12, 0.12, 0.14, 1.0), 'silver': (0.75, 0.75, 0.78, 1.0)}
_LINK_COLOR = {'base_link': 'grey', 'link_1': 'orange', 'link_2': 'orange', 'link_3': 'orange',
               'link_4': 'orange', 'link_5': 'orange', 'link_6': 'grey',
               'scanner_bracket': 'silver', 'scanner': 'dark'}


def _fmt(values: Sequence[float]) -> str:
    # + 0.0 turns -0.0 into 0.0 so the files carry no negative zeros.
    return ' '.join(f'{round(float(v), 12) + 0.0:.10g}' for v in values)


def _geometry_xml(shape: Shape) -> str:
    if shape.kind == 'box':
        return f'<box size="{_fmt(shape.size)}"/>'
    if shape.kind == 'cylinder':
        return f'<cylinder radius="{shape.size[0]:.10g}" length="{shape.size[1]:.10g}"/>'
    raise KinematicsError(f'unknown shape kind {shape.kind!r}')


def _inertial_xml(name: str, shapes: Sequence[Shape]) -> List[str]:
    """Inertial block: the link mass spread over the bounding box of its shapes."""
    mass = LINK_MASSES.get(name, 0.001)
    if shapes:
        lo, hi = _shapes_bounds(shapes)
    else:
        lo, hi = np.full(3, -0.005), np.full(3, 0.005)
    c = (lo + hi) / 2.0
    e = np.maximum(hi - lo, 1e-3)
    ixx = mass * (e[1] ** 2 + e[2] ** 2) / 12.0
    iyy = mass * (e[0] ** 2 + e[2] ** 2) / 12.0
    izz = mass * (e[0] ** 2 + e[1] ** 2) / 12.0
    return ['    <inertial>',
            f'      <origin xyz="{_fmt(c)}" rpy="0 0 0"/>',
            f'      <mass value="{mass:.10g}"/>',
            f'      <inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" '
            f'izz="{izz:.6g}"/>',
            '    </inertial>']


def _shapes_bounds(shapes: Sequence[Shape]) -> Tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounds (link frame) of the corners of every shape's box envelope."""
    pts = []
    for s in shapes:
        if s.kind == 'box':
            half = np.asarray(s.size, dtype=float) / 2.0
        else:
            half = np.array([s.size[0], s.size[0], s.size[1] / 2.0])
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1)
                            for sz in (-1, 1)]) * half
        R = tf.matrix_from_rpy(*s.rpy)
        pts.append(corners @ R.T + np.asarray(s.xyz))
    allp = np.vstack(pts)
    return allp.min(axis=0), allp.max(axis=0)


def _link_xml(name: str, shapes: Sequence[Shape]) -> List[str]:
    out = [f'  <link name="{escape(name)}">']
    out += _inertial_xml(name, shapes)
    color = _LINK_COLOR.get(name, 'grey')
    for tag in ('visual', 'collision'):
        for s in shapes:
            out.append(f'    <{tag}>')
            out.append(f'      <origin xyz="{_fmt(s.xyz)}" rpy="{_fmt(s.rpy)}"/>')
            out.append(f'      <geometry>{_geometry_xml(s)}</geometry>')
            if tag == 'visual':
                out.append(f'      <material name="{color}"/>')
            out.append(f'    </{tag}>')
    out.append('  </link>')
    return out


def _fixed_joint_xml(name: str, parent: str, child: str, T: np.ndarray) -> List[str]:
    rpy = tf.rpy_from_matrix(T[:3, :3])
    return [f'  <joint name="{name}" type="fixed">',
            f'    <parent link="{parent}"/>',
            f'    <child link="{child}"/>',
            f'    <origin xyz="{_fmt(T[:3, 3])}" rpy="{_fmt(rpy)}"/>',
            '  </joint>']


def build_urdf(scanner_mount: Optional[np.ndarray] = None,
               name: str = 'abb_irb6700_200_260') -> str:
    """Generate the URDF of the robot, optionally with the scanner tool.

    :param scanner_mount: ``tool0 -> scanner`` transform (4, 4), m; ``None`` gives the bare
        robot ending in ``tool0``.
    :param name: robot name attribute.
    :returns: URDF XML text. Joint efforts are written as 0 (not modelled: the simulator is
        kinematic and ABB does not publish joint torques in 3HAC044265).
    """
    lines = ['<?xml version="1.0"?>',
             '<!-- Generated by casescan_scanner_sim.core.robot_model.build_urdf: edit the',
             '     generator, not this file. ABB IRB 6700-200/2.60 (SPEC section 6) with simple',
             '     collision shapes; efforts are 0 (not modelled), masses estimated. -->',
             f'<robot name="{escape(name)}">']
    for cname, rgba in _COLORS.items():
        lines.append(f'  <material name="{cname}"><color rgba="{_fmt(rgba)}"/></material>')
    for link in LINK_NAMES:
        lines += _link_xml(link, LINK_SHAPES[link])
    lines += _link_xml('flange', ()) + _link_xml('tool0', ())
    for j in IRB6700_JOINTS:
        lines += [f'  <joint name="{j.name}" type="revolute">',
                  f'    <parent link="{j.parent}"/>',
                  f'    <child link="{j.child}"/>',
                  f'    <origin xyz="{_fmt(j.origin)}" rpy="0 0 0"/>',
                  f'    <axis xyz="{_fmt(j.axis)}"/>',
                  f'    <limit lower="{j.lower:.10g}" upper="{j.upper:.10g}" effort="0" '
                  f'velocity="{j.velocity:.10g}"/>',
                  '  </joint>']
    lines += _fixed_joint_xml('joint_6-flange', 'link_6', 'flange', np.eye(4))
    tool = np.eye(4)
    tool[:3, :3] = tf.matrix_from_rpy(*TOOL0_RPY)
    lines += _fixed_joint_xml('flange-tool0', 'flange', 'tool0', tool)
    if scanner_mount is not None:
        mount = _check_transform(scanner_mount, 'scanner_mount')
        bracket, body = scanner_shapes(mount)
        lines += _link_xml('scanner_bracket', bracket)
        lines += _link_xml('scanner', body)
        lines += _fixed_joint_xml('tool0-scanner_bracket', 'tool0', 'scanner_bracket',
                                  np.eye(4))
        lines += _fixed_joint_xml('tool0-scanner', 'tool0', 'scanner', mount)
    lines.append('</robot>')
    return '\n'.join(lines) + '\n'


#: File names of the shipped URDFs (in the package's ``urdf/`` directory).
URDF_ROBOT = 'irb6700_200_260.urdf'
URDF_ROBOT_SCANNER = 'irb6700_200_260_metrascan.urdf'


def urdf_dir() -> Path:
    """Directory holding the package's URDF files.

    Looks next to the package sources first (works in the source tree and with
    ``colcon build --symlink-install``), then in ``share/casescan_scanner_sim/urdf`` of every
    prefix in ``AMENT_PREFIX_PATH``.

    :returns: the directory.
    :raises KinematicsError: when no such directory exists.
    """
    here = Path(__file__).resolve().parents[2] / 'urdf'
    if (here / URDF_ROBOT).is_file():
        return here
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        cand = Path(prefix) / 'share' / 'casescan_scanner_sim' / 'urdf'
        if prefix and (cand / URDF_ROBOT).is_file():
            return cand
    raise KinematicsError(f'URDF directory not found (looked in {here} and '
                          'AMENT_PREFIX_PATH/share/casescan_scanner_sim/urdf)')


def write_urdf_files(directory: Optional[Path] = None) -> List[Path]:
    """(Re)write the shipped URDF files from the generator.

    :param directory: target directory; default: the source tree's ``urdf/``.
    :returns: paths written.
    """
    target = Path(directory) if directory is not None else \
        Path(__file__).resolve().parents[2] / 'urdf'
    target.mkdir(parents=True, exist_ok=True)
    out = []
    for fname, mount in ((URDF_ROBOT, None), (URDF_ROBOT_SCANNER, DEFAULT_SCANNER_MOUNT)):
        path = target / fname
        path.write_text(build_urdf(mount))
        out.append(path)
    return out
