"""The robot cell: its description, the cell file (YAML) and the cell's identity (ROS-free).

One description of the cell serves the planner (the cell a method plans for), the simulator
(which builds its models from it: robot kinematics, PyBullet world with the obstacles,
optical tracker), the robot-program export (tool, work object, positioner unit, signal) and
the session runner. A plan names the cell it was made for by :attr:`CellLayout.identity`.

Frames. Every transform is a homogeneous ``(4, 4)`` array in m; each field says which frame
it places in which. The world frame is on the floor (z up) at the foot of the positioner.

Positioner model (paper section 2.1: the casing sits on a 6-DOF parallel platform; here the
platform carries a rotary table, the "turntable", whose yaw is the extra axis a plan may
use):
``world <- positioner_base`` (hexapod base on the floor) ``<- Tz(positioner_top_height)``
(nominal top face of the turntable) ``<- pose(positioner_pose)`` (the hexapod's 6-DOF
offset of that top, x, y, z, roll, pitch, yaw) ``<- workpiece_on_positioner`` (top face ->
workpiece frame: the fixture height) ``<- Rz(yaw)`` (turntable yaw about the workpiece z
axis). So :meth:`CellLayout.world_from_workpiece` = that product.

Cell file. A YAML mapping; ``casescan_bringup/config/cell.yaml`` is the default cell written
out with a comment on every key (:func:`cell_yaml` generates it from :func:`default_cell`;
a test keeps the shipped file current). Keys (SI lengths in m; angles in rad, or in degrees
with ``angles: deg``)::

    name: my cell                       # required: the cell's name in plans and messages
    angles: deg                         # rad (default) or deg: every angle in the file
    robot:
      model: ABB IRB 6700-200/2.60      # one of ROBOT_MODELS
      base_xyz: [-2.10, 0.0, 0.0]       # robot base_link origin in the world
      base_yaw: 0.0                     # about the world z axis (the robot stands upright)
    positioner:
      kind: hexapod_turntable           # one of POSITIONER_KINDS
      base_xyz: [0, 0, 0]               # hexapod base frame on the floor
      base_yaw: 0.0
      top_height: 0.49                  # turntable top face above the base, nominal pose
      pose: [0, 0, 0, 0, 0, 0]          # hexapod offset of the top: x y z, roll pitch yaw
      turntable: {limits: unlimited, speed: 30, accel: 120, home: 0}
                                        # limits: [lower, upper], or unlimited
      presentation: {outer: 180, inner: 0}   # optional, world azimuths (default: toward
                                        # the robot for the outer wall, away for the inner)
      geometry: {...}                   # optional body sizes (PositionerGeometry fields)
    fixture: {height: 0.16}             # turntable top -> casing bottom (workpiece origin)
    scanner:
      mount: {xyz: [0, -0.05, 0.135], rpy: [90, 0, 0]}   # tool0 -> scanner optical frame
      tcp: {xyz: [0, 0, 0], rpy: [0, 0, 0]}              # scanner -> robot-program TCP
      mass: 1.5                         # kg, scanner + bracket (RAPID tooldata)
      cog: [0, -0.05, 0.1]              # centre of gravity in tool0
    tracker:
      xyz: [-1.414, 1.685, 3.5]         # tracker frame origin (camera bar centre)
      look_at: [-0.30, 0.0, 1.00]       # the viewing axis points here (or rpy: [r, p, y])
      near: 1.5                         # working volume along the viewing axis
      far: 4.0
      half_angle_h: 25                  # field of view half-angles
      half_angle_v: 20
      baseline: 0.70                    # distance of the two cameras
      min_targets: 4                    # targets in view needed to track the scanner
      body: {...}                       # optional sizes (TrackerGeometry fields)
    clearance: 0.02                     # collision margin the planner keeps
    obstacles:                          # static bodies the robot and the tracker's view
      - {name: cabinet, center: [1.6, 1.9, 0.9], size: [0.6, 0.8, 1.8], rpy: [0, 0, 0]}
      - {name: guard, mesh: guard.stl, xyz: [0, 0, 0], rpy: [0, 0, 0], units: m}
    controller:                         # names in the robot program (RAPID)
      module: CasescanScan              # module name
      tool: tScanner                    # tooldata (from scanner.mount, .tcp, .mass, .cog)
      work_object: wCasing              # wobjdata, coordinated with the positioner unit
      scan_signal: doScanTrigger        # digital output high during every scan move
      positioner_unit: STN1             # mechanical unit of the turntable axis
      positioner_axis: a                # robtarget external axis (a..f) of the turntable

Every key is optional but ``name``; a missing key takes the default cell's value. Unknown
keys and bad values are refused naming the field, its value and what is allowed
(``cell file x.yaml: tracker.near must be a number in [0.01, 50] m, got -1``). A mesh
obstacle's file is relative to the cell file's folder; its bytes are hashed.

Identity. :attr:`CellLayout.identity` = the cell's name and the SHA-256 of the canonical JSON
of its normalised description (:meth:`CellLayout.definition`: every field, SI units, angles
in rad, the tracker orientation as rpy, floats rounded to 1e-9, the name left out): the same
cell written another way (degrees, a look-at point, reordered keys, another name) has the
same hash; any change of geometry, limits, obstacles or program names changes it.
"""
from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field, fields, replace
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import yaml

from casescan_planner.core import transforms as tf
from casescan_planner.core.identity import hash_definition, hash_file
from casescan_planner.errors import CellError

#: Robot models casescan has models of (kinematics, collision shapes: the simulator).
ROBOT_MODELS: Tuple[str, ...] = ('ABB IRB 6700-200/2.60',)
#: Positioner kinds casescan models: a hexapod whose top carries a turntable.
POSITIONER_KINDS: Tuple[str, ...] = ('hexapod_turntable',)
#: External axes of a RAPID robtarget.
EXTERNAL_AXES: Tuple[str, ...] = ('a', 'b', 'c', 'd', 'e', 'f')
#: Names the simulator uses for its own bodies (an obstacle may not take one).
RESERVED_BODY_NAMES: Tuple[str, ...] = ('robot', 'casing', 'positioner', 'turntable', 'floor',
                                        'tracker')
#: Angle units of a cell file.
ANGLE_UNITS = {'rad': 1.0, 'deg': math.pi / 180.0}
#: Length units of a mesh obstacle's file.
MESH_UNITS = {'m': 1.0, 'mm': 0.001}
#: Largest coordinate of a cell (|x|, |y|, |z|), m.
CELL_EXTENT = 50.0
#: Largest obstacle count of a cell file.
MAX_OBSTACLES = 200
#: Rounding of the normalised description before hashing (m, rad).
HASH_RESOLUTION_DIGITS = 9
#: Column of the comments in a written cell file.
COMMENT_COLUMN = 40


def _translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _rotation(R: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    return T


def pose6_matrix(pose: Sequence[float]) -> np.ndarray:
    """Transform of a 6-DOF pose ``(x, y, z, roll, pitch, yaw)`` (m, rad, URDF rpy).

    :param pose: six numbers.
    :returns: (4, 4) transform.
    :raises CellError: on a wrong length or non-finite values.
    """
    arr = np.asarray(pose, dtype=float)
    if arr.shape != (6,) or not np.all(np.isfinite(arr)):
        raise CellError(f'a 6-DOF pose needs 6 finite values (x, y, z, roll, pitch, yaw), '
                        f'got {pose!r}')
    T = _rotation(tf.matrix_from_rpy(arr[3], arr[4], arr[5]))
    T[:3, 3] = arr[:3]
    return T


def xyz_rpy_matrix(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """Transform from a translation (m) and URDF roll, pitch, yaw (rad).

    :param xyz: ``(3,)`` m.
    :param rpy: ``(3,)`` rad.
    :returns: (4, 4).
    """
    return pose6_matrix(tuple(xyz) + tuple(rpy))


def look_at(eye: Sequence[float], target: Sequence[float],
            up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """Frame at ``eye`` whose z axis points at ``target`` and whose x axis is horizontal.

    :param eye: frame origin, m, (3,).
    :param target: point the z axis looks at, m, (3,).
    :param up: world up direction; x = z x up (horizontal), y = z x x (downward-ish).
    :returns: (4, 4) transform world <- frame.
    :raises CellError: when eye == target or the view is parallel to ``up``.
    """
    e = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - e
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise CellError('look_at: eye and target coincide')
    z /= n
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise CellError('look_at: the view direction is parallel to up')
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, e
    return T


#: Scanner mount of the default cell, ``tool0`` <- ``scanner``: the 90 deg bracket (the
#: simulator's ``robot_model.angled_mount(pi / 2)`` with its 0.06 m strut gives these
#: numbers; a simulator test keeps them equal): translation (m) and rpy (rad).
DEFAULT_SCANNER_MOUNT_XYZ = (0.0, -0.05, 0.135)
DEFAULT_SCANNER_MOUNT_RPY = (math.pi / 2.0, 0.0, 0.0)
DEFAULT_SCANNER_MOUNT: np.ndarray = xyz_rpy_matrix(DEFAULT_SCANNER_MOUNT_XYZ,
                                                   DEFAULT_SCANNER_MOUNT_RPY)
DEFAULT_SCANNER_MOUNT.setflags(write=False)


def _positive(owner: str, name: str, value: Any) -> None:
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                       and value > 0.0):
        raise CellError(f'{owner}.{name} must be a positive number, got {value!r}')


@dataclass(frozen=True)
class PositionerGeometry:
    """Sizes of the positioner bodies (m), used for the collision model and rendering.

    :param base_radius: radius of the hexapod's base plate.
    :param base_thickness: thickness of the base plate.
    :param platform_radius: radius of the hexapod's moving platform.
    :param platform_thickness: thickness of the moving platform.
    :param leg_radius: radius of the six legs (struts with their actuators).
    :param leg_spread: half-angle between the two legs of a pair at the base, rad.
    :param table_radius: radius of the turntable on the platform.
    :param table_thickness: turntable height; its top face is the positioner top frame.
    :param fixture_radius: radius at which the four fixture posts hold the casing's bottom
        rim (under the wall).
    :param fixture_post: side of the square posts.
    :param fixture_bar: width of the two cross bars that carry the posts.
    :param fixture_bar_thickness: thickness of the cross bars.
    """

    base_radius: float = 0.50
    base_thickness: float = 0.08
    platform_radius: float = 0.34
    platform_thickness: float = 0.06
    leg_radius: float = 0.045
    leg_spread: float = math.radians(15.0)
    table_radius: float = 0.30
    table_thickness: float = 0.10
    fixture_radius: float = 0.421
    fixture_post: float = 0.06
    fixture_bar: float = 0.08
    fixture_bar_thickness: float = 0.04

    #: fields that are angles (rad)
    ANGLES = ('leg_spread',)

    def __post_init__(self) -> None:
        """Validate the sizes."""
        for f in fields(self):
            _positive('positioner.geometry', f.name, getattr(self, f.name))


@dataclass(frozen=True)
class TrackerGeometry:
    """Sizes of the optical tracker body (C-Track class) on its tripod, m.

    :param bar_length: length of the camera bar along the tracker x axis.
    :param bar_height: bar size along the tracker y axis.
    :param bar_depth: bar size along the viewing axis (behind the tracker origin).
    :param tripod_radius: radius of the tripod's foot circle.
    :param leg_radius: radius of the tripod legs and the mast.
    """

    bar_length: float = 1.00
    bar_height: float = 0.14
    bar_depth: float = 0.16
    tripod_radius: float = 0.55
    leg_radius: float = 0.02

    ANGLES = ()

    def __post_init__(self) -> None:
        """Validate the sizes."""
        for f in fields(self):
            _positive('tracker.body', f.name, getattr(self, f.name))


@dataclass(frozen=True)
class TrackerView:
    """Working volume and tracking rule of the optical tracker (C-Track class).

    The volume is a frustum along the tracker's z axis: a point ``p`` (tracker frame) is
    inside when ``near <= p_z <= far``, ``|p_x| <= p_z tan(half_angle_h)`` and
    ``|p_y| <= p_z tan(half_angle_v)``.

    :param near: nearest distance along the viewing axis, m.
    :param far: farthest distance, m.
    :param half_angle_h: horizontal half-angle (about the tracker's y axis), rad.
    :param half_angle_v: vertical half-angle (about the tracker's x axis), rad.
    :param baseline: distance between the two cameras along the tracker's x axis, m.
    :param min_targets: targets in view needed to track the scanner.
    """

    near: float = 1.5
    far: float = 4.0
    half_angle_h: float = math.radians(25.0)
    half_angle_v: float = math.radians(20.0)
    baseline: float = 0.70
    min_targets: int = 4

    ANGLES = ('half_angle_h', 'half_angle_v')

    def __post_init__(self) -> None:
        """Validate the volume."""
        for name in ('near', 'far', 'half_angle_h', 'half_angle_v'):
            _positive('tracker', name, getattr(self, name))
        if not self.near < self.far:
            raise CellError(f'tracker.near must be < tracker.far, got near {self.near} m, '
                            f'far {self.far} m')
        for name in ('half_angle_h', 'half_angle_v'):
            if not getattr(self, name) < math.pi / 2.0:
                raise CellError(f'tracker.{name} must be < 90 deg, got '
                                f'{math.degrees(getattr(self, name)):.3f} deg')
        if isinstance(self.baseline, bool) or not (
                isinstance(self.baseline, (int, float)) and math.isfinite(self.baseline)
                and 0.0 <= self.baseline <= 10.0):
            raise CellError(f'tracker.baseline must be a number in [0, 10] m, got '
                            f'{self.baseline!r}')
        if isinstance(self.min_targets, bool) or not isinstance(self.min_targets, int) \
                or not 1 <= self.min_targets <= 100:
            raise CellError(f'tracker.min_targets must be an integer in [1, 100], got '
                            f'{self.min_targets!r}')


@dataclass(frozen=True)
class TurntableAxis:
    """The turntable's yaw axis: limits, speed and acceleration (rad, rad/s, rad/s^2).

    The default turntable turns without limit, as the rotary axes of ABB's positioners do;
    plans that turn it the same way at every posture adjustment wind it up by a full turn
    per ring (the paper casing's six rings: 2160 deg).

    :param limits: ``(lower, upper)`` yaw limits, rad; ``(-inf, inf)`` = unlimited.
    :param speed: yaw speed limit, rad/s.
    :param accel: yaw acceleration limit, rad/s^2.
    """

    limits: Tuple[float, float] = (-math.inf, math.inf)
    speed: float = math.radians(30.0)
    accel: float = math.radians(120.0)

    @property
    def unlimited(self) -> bool:
        """Whether the axis turns without limit."""
        return math.isinf(self.limits[0])

    def check_yaw(self, yaw: np.ndarray, what: str = 'positioner_yaw') -> None:
        """Raise when a yaw leaves the limits.

        :param yaw: ``(N,)`` turntable yaw, rad.
        :param what: name of the values for the message.
        :raises CellError: naming the first value outside the limits.
        """
        y = np.asarray(yaw, dtype=float).reshape(-1)
        bad = (y < self.limits[0]) | (y > self.limits[1])
        if np.any(bad):
            i = int(np.argmax(bad))
            raise CellError(f'{what}[{i}] = {math.degrees(y[i]):.2f} deg is outside the '
                            f'turntable limits [{math.degrees(self.limits[0]):.2f}, '
                            f'{math.degrees(self.limits[1]):.2f}] deg of the cell')

    def __post_init__(self) -> None:
        """Validate the axis."""
        lim = tuple(float(v) for v in self.limits) if isinstance(
            self.limits, (list, tuple, np.ndarray)) else ()
        if len(lim) != 2 or any(math.isnan(v) for v in lim) or not lim[0] < lim[1] \
                or math.isinf(lim[0]) != math.isinf(lim[1]):
            raise CellError(f'positioner.turntable.limits must be [lower, upper] with lower '
                            f'< upper (both finite, or both infinite: unlimited), got '
                            f'{self.limits!r}')
        object.__setattr__(self, 'limits', lim)
        _positive('positioner.turntable', 'speed', self.speed)
        _positive('positioner.turntable', 'accel', self.accel)


@dataclass(frozen=True)
class Obstacle:
    """A static body of the cell: a box, or a mesh from a file.

    :param name: unique name (contacts and line-of-sight reports use it).
    :param center: box: centre in the world, m, ``(3,)``; mesh: origin of the mesh's frame.
    :param size: box: full extents along its own x, y, z, m; empty for a mesh.
    :param rpy: orientation of the box (mesh) frame in the world, rad.
    :param mesh: mesh file (absolute path), '' for a box.
    :param units: length unit of the mesh file, ``'m'`` or ``'mm'``.
    :param mesh_sha256: SHA-256 of the mesh file's bytes ('' for a box).
    """

    name: str
    center: Tuple[float, float, float]
    size: Tuple[float, ...] = ()
    rpy: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    mesh: str = ''
    units: str = 'm'
    mesh_sha256: str = ''

    @property
    def pose(self) -> np.ndarray:
        """World <- obstacle frame, (4, 4)."""
        return xyz_rpy_matrix(self.center, self.rpy)

    @property
    def is_mesh(self) -> bool:
        """Whether the obstacle is a mesh (else a box)."""
        return bool(self.mesh)


@dataclass(frozen=True)
class ControllerNames:
    """Names the robot program uses (RAPID identifiers) for the cell's controller.

    :param module: program module name.
    :param tool: ``tooldata`` of the scanner.
    :param work_object: ``wobjdata`` of the casing (coordinated with the positioner unit).
    :param scan_signal: digital output the robot sets during every scan move (SPEC 4.4).
    :param positioner_unit: mechanical unit of the turntable axis (``wobjdata.ufmec``).
    :param positioner_axis: external axis of a robtarget that holds the turntable angle.
    """

    module: str = 'CasescanScan'
    tool: str = 'tScanner'
    work_object: str = 'wCasing'
    scan_signal: str = 'doScanTrigger'
    positioner_unit: str = 'STN1'
    positioner_axis: str = 'a'

    def __post_init__(self) -> None:
        """Validate the names (RAPID identifiers, <= 32 characters)."""
        for name in ('module', 'tool', 'work_object', 'scan_signal', 'positioner_unit'):
            check_rapid_identifier(getattr(self, name), f'controller.{name}')
        if self.positioner_axis not in EXTERNAL_AXES:
            raise CellError(f'controller.positioner_axis must be one of {list(EXTERNAL_AXES)}, '
                            f'got {self.positioner_axis!r}')


_IDENT_OK = set('abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_')


def check_rapid_identifier(name: Any, what: str) -> None:
    """Raise unless ``name`` is a RAPID identifier (letter first, letters, digits, ``_``).

    :param name: the identifier.
    :param what: what it names, for the message.
    :raises CellError: if invalid.
    """
    if (not isinstance(name, str) or not name or len(name) > 32 or not name[0].isalpha()
            or not set(name) <= _IDENT_OK):
        raise CellError(f'{what} must be a RAPID identifier (letter first, then letters, '
                        f'digits or _; at most 32 characters), got {name!r}')


@dataclass(frozen=True)
class CellIdentity:
    """Name and content hash of a cell (see the module docstring).

    :param name: the cell's name.
    :param sha256: hex digest of the canonical JSON of the normalised description.
    """

    name: str
    sha256: str

    @property
    def short(self) -> str:
        """First 12 hex digits of the hash."""
        return self.sha256[:12]

    def __str__(self) -> str:
        """Return ``'name' (sha256:short)``."""
        return f'{self.name!r} (sha256:{self.short})'


def _rigid(name: str, value: Any) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise CellError(f'cell.{name} must be a finite (4, 4) transform, got shape '
                        f'{arr.shape}')
    R = arr[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0.0 \
            or not np.allclose(arr[3], (0.0, 0.0, 0.0, 1.0)):
        raise CellError(f'cell.{name} is not a rigid transform (rotation part must be '
                        'orthonormal with det +1, last row 0 0 0 1)')
    arr.setflags(write=False)
    return arr


def _upright_yaw(name: str, T: np.ndarray) -> float:
    """Yaw of a frame that must stand upright (z along the world z), rad."""
    if not np.allclose(T[:3, 2], (0.0, 0.0, 1.0), atol=1e-9):
        raise CellError(f'cell.{name} must stand upright on the floor (a rotation about the '
                        f'world z axis only), its z axis is {np.round(T[:3, 2], 6).tolist()}')
    return math.atan2(T[1, 0], T[0, 0])


@dataclass(frozen=True)
class CellLayout:
    """The cell's description; every transform is (4, 4), m (see the module docstring).

    :param robot_base: world <- ``base_link`` of the robot (upright: a yaw about z).
    :param positioner_base: world <- hexapod base frame (on the floor, z up, centre).
    :param positioner_top_height: height of the turntable's top face above the hexapod base
        frame in the nominal platform pose, m.
    :param positioner_pose: 6-DOF offset (x, y, z m, roll, pitch, yaw rad) of the hexapod
        top from its nominal pose.
    :param workpiece_on_positioner: positioner top face <- workpiece (bottom centre of the
        casing, z along its axis): the fixture.
    :param tracker: world <- tracker frame (z = viewing axis, x along the camera bar).
    :param scanner_mount: ``tool0`` <- ``scanner`` (optical origin).
    :param yaw: turntable yaw about the workpiece z axis when a plan gives none (home), rad.
    :param clearance: collision clearance margin the planner keeps, m.
    :param positioner: positioner sizes.
    :param tracker_body: tracker sizes.
    :param scan_azimuth: world azimuth (rad, about the workpiece axis at its origin) at
        which the turntable presents the surface being scanned to the robot
        (:func:`positioner_yaw_facing`).
    :param inner_scan_azimuth: the same for inner-wall poses (the wall seen from inside).
    :param name: the cell's name.
    :param robot_model: one of :data:`ROBOT_MODELS`.
    :param positioner_kind: one of :data:`POSITIONER_KINDS`.
    :param turntable: the turntable's yaw axis (limits, speed, acceleration).
    :param tracker_view: the tracker's working volume and tracking rule.
    :param scanner_tcp: ``scanner`` <- TCP of the robot program (the scanner frame itself by
        default).
    :param scanner_mass: scanner and bracket mass, kg.
    :param scanner_cog: their centre of gravity in ``tool0``, m, ``(3,)``.
    :param obstacles: static bodies of the cell.
    :param controller: names in the robot program.
    :param source: the file the description was read from ('' = built in code); not part
        of the identity.
    """

    robot_base: np.ndarray
    positioner_base: np.ndarray
    positioner_top_height: float
    positioner_pose: np.ndarray
    workpiece_on_positioner: np.ndarray
    tracker: np.ndarray
    scanner_mount: np.ndarray = field(default_factory=lambda: DEFAULT_SCANNER_MOUNT.copy())
    yaw: float = 0.0
    clearance: float = 0.02
    positioner: PositionerGeometry = field(default_factory=PositionerGeometry)
    tracker_body: TrackerGeometry = field(default_factory=TrackerGeometry)
    scan_azimuth: float = math.pi
    inner_scan_azimuth: float = math.pi
    name: str = 'cell'
    robot_model: str = ROBOT_MODELS[0]
    positioner_kind: str = POSITIONER_KINDS[0]
    turntable: TurntableAxis = field(default_factory=TurntableAxis)
    tracker_view: TrackerView = field(default_factory=TrackerView)
    scanner_tcp: np.ndarray = field(default_factory=lambda: np.eye(4))
    scanner_mass: float = 1.5
    scanner_cog: Tuple[float, float, float] = (0.0, -0.05, 0.1)
    obstacles: Tuple[Obstacle, ...] = ()
    controller: ControllerNames = field(default_factory=ControllerNames)
    source: str = field(default='', compare=False)

    def __post_init__(self) -> None:
        """Validate and freeze the arrays."""
        for name in ('robot_base', 'positioner_base', 'workpiece_on_positioner', 'tracker',
                     'scanner_mount', 'scanner_tcp'):
            object.__setattr__(self, name, _rigid(name, getattr(self, name)))
        _upright_yaw('robot_base', self.robot_base)
        _upright_yaw('positioner_base', self.positioner_base)
        wop = self.workpiece_on_positioner
        if not (np.allclose(wop[:3, :3], np.eye(3), atol=1e-12)
                and np.allclose(wop[:2, 3], 0.0, atol=1e-12) and wop[2, 3] >= 0.0):
            raise CellError('cell.workpiece_on_positioner (the fixture) must be a lift along '
                            'the turntable axis by the fixture height >= 0 m (the casing '
                            'axis is the turntable axis)')
        pose = np.array(self.positioner_pose, dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise CellError(f'cell.positioner_pose needs 6 finite values, got '
                            f'{self.positioner_pose!r}')
        pose.setflags(write=False)
        object.__setattr__(self, 'positioner_pose', pose)
        for name in ('positioner_top_height', 'yaw', 'clearance', 'scan_azimuth',
                     'inner_scan_azimuth', 'scanner_mass'):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise CellError(f'cell.{name} must be a finite number, got {v!r}')
        if self.positioner_top_height <= 0.0:
            raise CellError('cell.positioner_top_height must be > 0 m, got '
                            f'{self.positioner_top_height}')
        if not 0.0 <= self.clearance <= 0.5:
            raise CellError(f'cell.clearance must be in [0, 0.5] m, got {self.clearance}')
        if not self.scanner_mass > 0.0:
            raise CellError(f'cell.scanner_mass must be > 0 kg, got {self.scanner_mass}')
        cog = np.asarray(self.scanner_cog, dtype=float)
        if cog.shape != (3,) or not np.all(np.isfinite(cog)):
            raise CellError(f'cell.scanner_cog must be 3 finite numbers (m), got '
                            f'{self.scanner_cog!r}')
        object.__setattr__(self, 'scanner_cog', tuple(float(v) for v in cog))
        lo, hi = self.turntable.limits
        if not lo <= self.yaw <= hi:
            raise CellError(f'positioner.turntable.home must lie within the turntable limits '
                            f'[{lo:.6g}, {hi:.6g}] rad, got {self.yaw:.6g} rad')
        if not isinstance(self.name, str) or not self.name.strip():
            raise CellError(f'cell name must be a non-empty string, got {self.name!r}')
        if self.robot_model not in ROBOT_MODELS:
            raise CellError(f'robot.model must be one of {list(ROBOT_MODELS)}, got '
                            f'{self.robot_model!r}')
        if self.positioner_kind not in POSITIONER_KINDS:
            raise CellError(f'positioner.kind must be one of {list(POSITIONER_KINDS)}, got '
                            f'{self.positioner_kind!r}')
        obstacles = tuple(self.obstacles)
        names = [o.name for o in obstacles]
        for o in obstacles:
            if not isinstance(o, Obstacle):
                raise CellError(f'cell.obstacles must hold Obstacle objects, got '
                                f'{type(o).__name__}')
            if names.count(o.name) > 1:
                raise CellError(f'obstacle name {o.name!r} is used twice: names must be '
                                'unique')
        object.__setattr__(self, 'obstacles', obstacles)

    # ------------------------------------------------------------------ frames
    def hexapod_top(self) -> np.ndarray:
        """World <- positioner top face without turntable yaw (the hexapod's platform).

        :returns: (4, 4).
        """
        return self.positioner_base @ _translation(0.0, 0.0, self.positioner_top_height) \
            @ pose6_matrix(self.positioner_pose)

    def world_from_workpiece(self, yaw: Optional[float] = None) -> np.ndarray:
        """World <- workpiece for a turntable yaw.

        :param yaw: turntable yaw about the workpiece z axis, rad; None = ``self.yaw``.
        :returns: (4, 4).
        """
        y = self.yaw if yaw is None else float(yaw)
        return self.hexapod_top() @ self.workpiece_on_positioner @ _rotation(tf.rot_z(y))

    def world_from_workpiece_batch(self, yaw: np.ndarray) -> np.ndarray:
        """World <- workpiece for many yaws.

        :param yaw: ``(N,)`` rad.
        :returns: ``(N, 4, 4)``.
        """
        y = np.asarray(yaw, dtype=float).reshape(-1)
        c, s = np.cos(y), np.sin(y)
        Rz = np.zeros((y.size, 4, 4))
        Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1] = c, -s, s, c
        Rz[:, 2, 2] = Rz[:, 3, 3] = 1.0
        return (self.hexapod_top() @ self.workpiece_on_positioner)[None] @ Rz

    def turntable_top(self, yaw: Optional[float] = None) -> np.ndarray:
        """World <- turntable top face, turned by ``yaw`` (carries fixture and casing).

        :param yaw: rad; None = ``self.yaw``.
        :returns: (4, 4).
        """
        return self.world_from_workpiece(yaw) @ tf.invert_transform(self.workpiece_on_positioner)

    def base_from_world(self) -> np.ndarray:
        """``base_link`` <- world.

        :returns: (4, 4).
        """
        return tf.invert_transform(self.robot_base)

    @property
    def fixture_height(self) -> float:
        """Height of the workpiece origin above the turntable's top face, m."""
        return float(self.workpiece_on_positioner[2, 3])

    def tool_frame(self) -> np.ndarray:
        """``tool0`` <- TCP of the robot program (mount and TCP offset), (4, 4)."""
        return self.scanner_mount @ self.scanner_tcp

    def with_changes(self, **changes: object) -> 'CellLayout':
        """Copy with some fields replaced (validated again).

        :param changes: field name -> new value.
        :returns: new layout.
        """
        return replace(self, **changes)

    # ------------------------------------------------------------------ identity
    def definition(self) -> Dict[str, Any]:
        """Return the normalised description: plain data, SI units, angles in rad.

        Everything but the name and :attr:`source`; the form the identity hashes (see the
        module docstring) and :func:`cell_from_definition` reads back (with a name).

        :returns: nested dicts and lists of floats, ints and strings.
        """
        rb, pb = self.robot_base, self.positioner_base
        geo = {f.name: float(getattr(self.positioner, f.name))
               for f in fields(self.positioner)}
        body = {f.name: float(getattr(self.tracker_body, f.name))
                for f in fields(self.tracker_body)}
        view = self.tracker_view
        obstacles = []
        for o in self.obstacles:
            item: Dict[str, Any] = {'name': o.name, 'rpy': list(o.rpy)}
            if o.is_mesh:
                item.update(mesh_sha256=o.mesh_sha256, xyz=list(o.center), units=o.units)
            else:
                item.update(center=list(o.center), size=list(o.size))
            obstacles.append(item)
        c = self.controller
        return {
            'robot': {'model': self.robot_model, 'base_xyz': rb[:3, 3].tolist(),
                      'base_yaw': _upright_yaw('robot_base', rb)},
            'positioner': {
                'kind': self.positioner_kind, 'base_xyz': pb[:3, 3].tolist(),
                'base_yaw': _upright_yaw('positioner_base', pb),
                'top_height': float(self.positioner_top_height),
                'pose': self.positioner_pose.tolist(),
                'turntable': {'limits': ('unlimited' if self.turntable.unlimited
                                         else list(self.turntable.limits)),
                              'speed': float(self.turntable.speed),
                              'accel': float(self.turntable.accel), 'home': float(self.yaw)},
                'presentation': {'outer': float(self.scan_azimuth),
                                 'inner': float(self.inner_scan_azimuth)},
                'geometry': geo},
            'fixture': {'height': self.fixture_height},
            'scanner': {'mount': _xyz_rpy(self.scanner_mount),
                        'tcp': _xyz_rpy(self.scanner_tcp),
                        'mass': float(self.scanner_mass), 'cog': list(self.scanner_cog)},
            'tracker': {**_xyz_rpy(self.tracker), 'near': float(view.near),
                        'far': float(view.far), 'half_angle_h': float(view.half_angle_h),
                        'half_angle_v': float(view.half_angle_v),
                        'baseline': float(view.baseline), 'min_targets': int(view.min_targets),
                        'body': body},
            'clearance': float(self.clearance),
            'obstacles': obstacles,
            'controller': {f.name: getattr(c, f.name) for f in fields(c)},
        }

    @functools.cached_property
    def identity(self) -> CellIdentity:
        """Name and content hash of the normalised description."""
        return CellIdentity(self.name, hash_definition(_rounded(self.definition())))


def _xyz_rpy(T: np.ndarray) -> Dict[str, List[float]]:
    return {'xyz': [float(v) for v in T[:3, 3]],
            'rpy': [float(v) for v in tf.rpy_from_matrix(T[:3, :3])]}


def _rounded(data: Any) -> Any:
    """Floats rounded to :data:`HASH_RESOLUTION_DIGITS` decimals (-0.0 -> 0.0), recursively."""
    if isinstance(data, dict):
        return {k: _rounded(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [_rounded(v) for v in data]
    if isinstance(data, float):
        return round(data, HASH_RESOLUTION_DIGITS) + 0.0
    return data


# ---------------------------------------------------------------------- defaults
#: Distance of the robot base (j1 axis) from the casing axis in the default cell, m.
DEFAULT_ROBOT_DISTANCE = 2.10
#: Height of the casing's bottom (workpiece origin) above the floor in the default cell, m.
DEFAULT_WORKPIECE_HEIGHT = 0.65
#: Height of the fixture (cross bars + posts) between turntable top and casing, m.
DEFAULT_FIXTURE_HEIGHT = 0.16
#: Tracker placement in the default cell: horizontal distance from the casing axis (m),
#: world azimuth (rad; the robot stands at azimuth pi), height of the tracker origin (m).
DEFAULT_TRACKER_DISTANCE = 2.2
DEFAULT_TRACKER_AZIMUTH = math.radians(130.0)
DEFAULT_TRACKER_HEIGHT = 3.5
#: The point the default tracker looks at (between the outer and inner scan regions), m.
DEFAULT_TRACKER_TARGET = (-0.30, 0.0, DEFAULT_WORKPIECE_HEIGHT + 0.35)
#: Name of the default cell.
DEFAULT_CELL_NAME = 'default cell'


def default_cell() -> CellLayout:
    """Return the default cell, laid out so the paper's outer and inner rings are reachable.

    World frame on the floor at the foot of the positioner, z up. Numbers (m, rad):

    * robot base at ``(-2.10, 0, 0)``, facing +x (toward the casing axis);
    * hexapod base at the origin; turntable top face at 0.49 m; fixture 0.16 m; casing
      bottom (workpiece origin) at 0.65 m, so the paper's rings lie 0.71-1.11 m above the
      floor;
    * scanner on a 90 deg bracket (the simulator's ``robot_model.angled_mount`` at 90 deg
      gives this mount): the flange axis is the scanner's y axis, the flange sits on the
      scanner's -y face, so with scanner y pointing down the wall the robot holds the
      scanner from above - reaching over the rim into the casing for the inner rings;
    * the turntable presents the scanned patch to the robot: outer-wall poses at world
      azimuth pi (between casing and robot, scanner looking at the axis), inner-wall poses
      at azimuth 0 (the far wall, the scanner inside looking away from the robot);
    * tracker 2.2 m from the casing axis at azimuth 130 deg (beside the robot), 3.5 m high,
      looking at a point between the outer and inner scan regions (it sees the outer scan
      region from the side and looks over the rim into the casing). Chosen with the
      executor's tracked fraction: at 2.4 m / 115 deg / 3.3 m the line of sight to the
      lowest inner ring grazed the near rim and the back face of the scanner faced away;
      here every ring, the lowest inner one included, keeps six or more of the scanner's
      twenty targets in view;
    * clearance margin 0.02 m; no obstacles.

    The layout study (docs, reach tests) explains the choice: with a straight mount the
    outer rings need the robot >= 2.0 m away but the inner rings need it <= 1.7 m.
    ``casescan_bringup/config/cell.yaml`` is this cell written by :func:`cell_yaml`.

    :returns: the layout.
    """
    h = DEFAULT_WORKPIECE_HEIGHT
    fixture = DEFAULT_FIXTURE_HEIGHT
    az = DEFAULT_TRACKER_AZIMUTH
    eye = (DEFAULT_TRACKER_DISTANCE * math.cos(az), DEFAULT_TRACKER_DISTANCE * math.sin(az),
           DEFAULT_TRACKER_HEIGHT)
    return CellLayout(robot_base=_translation(-DEFAULT_ROBOT_DISTANCE, 0.0, 0.0),
                      positioner_base=np.eye(4), positioner_top_height=h - fixture,
                      positioner_pose=np.zeros(6),
                      workpiece_on_positioner=_translation(0.0, 0.0, fixture),
                      tracker=look_at(eye, DEFAULT_TRACKER_TARGET), yaw=0.0, clearance=0.02,
                      scan_azimuth=math.pi, inner_scan_azimuth=0.0, name=DEFAULT_CELL_NAME)


# ---------------------------------------------------------------------- cell files
TOP_KEYS = ('name', 'angles', 'robot', 'positioner', 'fixture', 'scanner', 'tracker',
            'clearance', 'obstacles', 'controller')
_SECTION_KEYS = {
    'robot': ('model', 'base_xyz', 'base_yaw'),
    'positioner': ('kind', 'base_xyz', 'base_yaw', 'top_height', 'pose', 'turntable',
                   'presentation', 'geometry'),
    'positioner.turntable': ('limits', 'speed', 'accel', 'home'),
    'positioner.presentation': ('outer', 'inner'),
    'fixture': ('height',),
    'scanner': ('mount', 'tcp', 'mass', 'cog'),
    'scanner.mount': ('xyz', 'rpy'),
    'scanner.tcp': ('xyz', 'rpy'),
    'tracker': ('xyz', 'rpy', 'look_at', 'near', 'far', 'half_angle_h', 'half_angle_v',
                'baseline', 'min_targets', 'body'),
    'controller': tuple(f.name for f in fields(ControllerNames)),
}
_BOX_KEYS = ('name', 'center', 'size', 'rpy')
_MESH_KEYS = ('name', 'mesh', 'xyz', 'rpy', 'units')


class _Reader:
    """Typed access to one cell definition with messages that name the field."""

    def __init__(self, where: str, angle_scale: float, folder: str) -> None:
        self.where = where
        self.k = angle_scale
        self.folder = folder

    def fail(self, key: str, text: str, value: Any) -> CellError:
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + '...'
        return CellError(f'{self.where}: {key} {text}, got {shown}')

    def section(self, data: Mapping[str, Any], key: str, allowed: Sequence[str]
                ) -> Dict[str, Any]:
        value = data.get(key.rsplit('.', 1)[-1], {})
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise self.fail(key, 'must be a mapping of keys', value)
        self.keys(value, key, allowed)
        return dict(value)

    def keys(self, value: Mapping[str, Any], key: str, allowed: Sequence[str]) -> None:
        for k in value:
            if k not in allowed:
                prefix = f'{key}.' if key else ''
                raise CellError(f'{self.where}: {prefix}{k} is not a cell key; allowed in '
                                f'{key or "the file"}: {list(allowed)}')

    @property
    def unit(self) -> str:
        return 'rad' if self.k == 1.0 else 'deg'

    def number(self, key: str, value: Any, lo: float, hi: float, unit: str = '',
               angle: bool = False) -> float:
        """Read a number in [lo, hi] (SI: rad for an angle; bounds print in the file's unit)."""
        unit = self.unit + unit if angle else unit
        scale = self.k if angle else 1.0
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise self.fail(key, f'must be a number ({unit})', value)
        v = float(value) * scale
        if not lo - 1e-12 <= v <= hi + 1e-12:
            raise self.fail(key, f'must be a number in [{lo / scale:.6g}, {hi / scale:.6g}] '
                            f'{unit}', value)
        return v

    def vector(self, key: str, value: Any, n: int, lo: float, hi: float, unit: str = '',
               angle: bool = False) -> Tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.fail(key, f'must be a list of {n} numbers '
                            f'({self.unit + unit if angle else unit})', value)
        return tuple(self.number(f'{key}[{i}]', v, lo, hi, unit, angle)
                     for i, v in enumerate(value))

    def integer(self, key: str, value: Any, lo: int, hi: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise self.fail(key, f'must be an integer in [{lo}, {hi}]', value)
        return int(value)

    def choice(self, key: str, value: Any, allowed: Sequence[str]) -> str:
        if value not in allowed:
            raise self.fail(key, f'must be one of {list(allowed)}', value)
        return str(value)

    def text(self, key: str, value: Any) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.fail(key, 'must be a non-empty string', value)
        return value


def _angle_unit(data: Mapping[str, Any], where: str) -> float:
    unit = data.get('angles', 'rad')
    if unit not in ANGLE_UNITS:
        raise CellError(f'{where}: angles must be one of {list(ANGLE_UNITS)}, got {unit!r}')
    return ANGLE_UNITS[unit]


def cell_from_definition(data: Mapping[str, Any], *, where: str = 'cell',
                         folder: str = '', source: str = '') -> CellLayout:
    """Validate a cell definition (the parsed YAML mapping) and build the description.

    Missing keys take the default cell's values (see the module docstring for the keys).

    :param data: the mapping.
    :param where: what the data came from, first in every message (e.g. the file name).
    :param folder: folder that mesh obstacle paths are relative to ('' = the working
        directory).
    :param source: recorded as :attr:`CellLayout.source`.
    :returns: the validated description.
    :raises CellError: naming the field, its value and what is allowed.
    """
    if not isinstance(data, Mapping):
        raise CellError(f'{where}: a cell file must hold a mapping of keys (name, robot, '
                        f'positioner, ...), got {type(data).__name__}')
    rd = _Reader(where, _angle_unit(data, where), folder)
    rd.keys(data, '', TOP_KEYS)
    if 'name' not in data:
        raise CellError(f'{where}: name is required (the cell\'s name in plans and messages)')
    name = rd.text('name', data['name'])
    base = default_cell()
    E = CELL_EXTENT
    turn = 2.0 * math.pi
    quarter = math.pi / 2.0

    def got(section: Mapping[str, Any], key: str, read: Any, default: Any) -> Any:
        return read(section[key]) if key in section else default

    robot = rd.section(data, 'robot', _SECTION_KEYS['robot'])
    model = rd.choice('robot.model', robot.get('model', base.robot_model), ROBOT_MODELS)
    rxyz = got(robot, 'base_xyz', lambda v: rd.vector('robot.base_xyz', v, 3, -E, E, 'm'),
               tuple(base.robot_base[:3, 3]))
    ryaw = got(robot, 'base_yaw', lambda v: rd.number('robot.base_yaw', v, -turn, turn,
                                                      angle=True),
               _upright_yaw('robot_base', base.robot_base))
    robot_base = _translation(*rxyz) @ _rotation(tf.rot_z(ryaw))

    pos = rd.section(data, 'positioner', _SECTION_KEYS['positioner'])
    kind = rd.choice('positioner.kind', pos.get('kind', base.positioner_kind),
                     POSITIONER_KINDS)
    pxyz = got(pos, 'base_xyz', lambda v: rd.vector('positioner.base_xyz', v, 3, -E, E, 'm'),
               tuple(base.positioner_base[:3, 3]))
    pyaw = got(pos, 'base_yaw', lambda v: rd.number('positioner.base_yaw', v, -turn, turn,
                                                    angle=True),
               _upright_yaw('positioner_base', base.positioner_base))
    positioner_base = _translation(*pxyz) @ _rotation(tf.rot_z(pyaw))
    top = got(pos, 'top_height', lambda v: rd.number('positioner.top_height', v, 0.01, 10.0,
                                                     'm'), base.positioner_top_height)
    if 'pose' in pos:
        p6 = pos['pose']
        if not isinstance(p6, (list, tuple)) or len(p6) != 6:
            raise rd.fail('positioner.pose', 'must be a list of 6 numbers (x, y, z m; roll, '
                          f'pitch, yaw {rd.unit})', p6)
        pose6 = rd.vector('positioner.pose', p6[:3], 3, -1.0, 1.0, 'm') + tuple(
            rd.number(f'positioner.pose[{3 + i}]', v, -quarter, quarter, angle=True)
            for i, v in enumerate(p6[3:]))
    else:
        pose6 = tuple(base.positioner_pose)
    tt = rd.section(pos, 'positioner.turntable', _SECTION_KEYS['positioner.turntable'])
    bt = base.turntable

    def read_limits(v: Any) -> Tuple[float, ...]:
        if v == 'unlimited':
            return (-math.inf, math.inf)
        if not isinstance(v, (list, tuple)):
            raise rd.fail('positioner.turntable.limits', f'must be [lower, upper] '
                          f'({rd.unit}) or unlimited', v)
        return rd.vector('positioner.turntable.limits', v, 2, -100 * turn, 100 * turn,
                         angle=True)

    limits = got(tt, 'limits', read_limits, bt.limits)
    speed = got(tt, 'speed', lambda v: rd.number('positioner.turntable.speed', v, 1e-6, turn,
                                                 '/s', angle=True), bt.speed)
    accel = got(tt, 'accel', lambda v: rd.number('positioner.turntable.accel', v, 1e-6,
                                                 100 * turn, '/s^2', angle=True), bt.accel)
    home = got(tt, 'home', lambda v: rd.number('positioner.turntable.home', v, -100 * turn,
                                               100 * turn, angle=True), base.yaw)
    try:
        turntable = TurntableAxis(limits=limits, speed=speed, accel=accel)
    except CellError as exc:
        raise CellError(f'{where}: {exc}') from None
    pres = rd.section(pos, 'positioner.presentation', _SECTION_KEYS['positioner.presentation'])
    geo_raw = rd.section(pos, 'positioner.geometry',
                         tuple(f.name for f in fields(PositionerGeometry)))
    geometry = PositionerGeometry(**{
        k: rd.number(f'positioner.geometry.{k}', v, 1e-4, quarter, angle=True)
        if k in PositionerGeometry.ANGLES else
        rd.number(f'positioner.geometry.{k}', v, 1e-4, 10.0, 'm') for k, v in geo_raw.items()})

    fix = rd.section(data, 'fixture', _SECTION_KEYS['fixture'])
    fh = got(fix, 'height', lambda v: rd.number('fixture.height', v, 0.0, 5.0, 'm'),
             base.fixture_height)
    wop = _translation(0.0, 0.0, fh)

    sc = rd.section(data, 'scanner', _SECTION_KEYS['scanner'])

    def frame(key: str, default: np.ndarray) -> np.ndarray:
        part = rd.section(sc, key, _SECTION_KEYS[key])
        xyz = got(part, 'xyz', lambda v: rd.vector(f'{key}.xyz', v, 3, -2.0, 2.0, 'm'),
                  tuple(default[:3, 3]))
        rpy = got(part, 'rpy', lambda v: rd.vector(f'{key}.rpy', v, 3, -turn, turn,
                                                   angle=True),
                  tuple(tf.rpy_from_matrix(default[:3, :3])))
        return xyz_rpy_matrix(xyz, rpy)

    mount = frame('scanner.mount', base.scanner_mount)
    tcp = frame('scanner.tcp', base.scanner_tcp)
    mass = got(sc, 'mass', lambda v: rd.number('scanner.mass', v, 0.01, 500.0, 'kg'),
               base.scanner_mass)
    cog = got(sc, 'cog', lambda v: rd.vector('scanner.cog', v, 3, -2.0, 2.0, 'm'),
              base.scanner_cog)

    tr = rd.section(data, 'tracker', _SECTION_KEYS['tracker'])
    txyz = got(tr, 'xyz', lambda v: rd.vector('tracker.xyz', v, 3, -E, E, 'm'),
               tuple(base.tracker[:3, 3]))
    if 'rpy' in tr and 'look_at' in tr:
        raise CellError(f'{where}: tracker.rpy and tracker.look_at are two ways to give the '
                        'same orientation: give one of them')
    if 'rpy' in tr:
        tracker = xyz_rpy_matrix(txyz, rd.vector('tracker.rpy', tr['rpy'], 3, -turn, turn,
                                                 angle=True))
    elif 'look_at' in tr:
        target = rd.vector('tracker.look_at', tr['look_at'], 3, -E, E, 'm')
        try:
            tracker = look_at(txyz, target)
        except CellError as exc:
            raise CellError(f'{where}: tracker.look_at {list(target)} from tracker.xyz '
                            f'{list(txyz)}: {exc}') from None
    elif 'xyz' in tr:
        raise CellError(f'{where}: tracker.xyz is given without an orientation: add '
                        'tracker.look_at (a point the tracker looks at) or tracker.rpy')
    else:
        tracker = base.tracker
    bv = base.tracker_view
    widest = math.radians(89.0)
    try:
        view = TrackerView(
            near=got(tr, 'near', lambda v: rd.number('tracker.near', v, 0.01, E, 'm'),
                     bv.near),
            far=got(tr, 'far', lambda v: rd.number('tracker.far', v, 0.01, E, 'm'), bv.far),
            half_angle_h=got(tr, 'half_angle_h', lambda v: rd.number(
                'tracker.half_angle_h', v, 1e-4, widest, angle=True), bv.half_angle_h),
            half_angle_v=got(tr, 'half_angle_v', lambda v: rd.number(
                'tracker.half_angle_v', v, 1e-4, widest, angle=True), bv.half_angle_v),
            baseline=got(tr, 'baseline', lambda v: rd.number('tracker.baseline', v, 0.0, 10.0,
                                                             'm'), bv.baseline),
            min_targets=got(tr, 'min_targets', lambda v: rd.integer('tracker.min_targets', v,
                                                                    1, 100), bv.min_targets))
    except CellError as exc:
        raise CellError(f'{where}: {exc}') from None
    body_raw = rd.section(tr, 'tracker.body', tuple(f.name for f in fields(TrackerGeometry)))
    body = TrackerGeometry(**{k: rd.number(f'tracker.body.{k}', v, 1e-4, 10.0, 'm')
                              for k, v in body_raw.items()})

    clearance = got(data, 'clearance', lambda v: rd.number('clearance', v, 0.0, 0.5, 'm'),
                    base.clearance)

    # presentation azimuths: toward the robot for the outer wall, away for the inner one
    wp = (positioner_base @ _translation(0.0, 0.0, top) @ pose6_matrix(pose6) @ wop)[:3, 3]
    toward = math.atan2(robot_base[1, 3] - wp[1], robot_base[0, 3] - wp[0])
    away = math.atan2(-math.sin(toward), -math.cos(toward))
    outer = got(pres, 'outer', lambda v: rd.number('positioner.presentation.outer', v, -turn,
                                                   turn, angle=True), toward)
    inner = got(pres, 'inner', lambda v: rd.number('positioner.presentation.inner', v, -turn,
                                                   turn, angle=True), away)

    obstacles = _obstacles(rd, data.get('obstacles', []))

    ctl = rd.section(data, 'controller', _SECTION_KEYS['controller'])
    try:
        controller = replace(base.controller, **ctl)
    except CellError as exc:
        raise CellError(f'{where}: {exc}') from None

    try:
        return CellLayout(
            robot_base=robot_base, positioner_base=positioner_base, positioner_top_height=top,
            positioner_pose=np.asarray(pose6, dtype=float), workpiece_on_positioner=wop,
            tracker=tracker, scanner_mount=mount, yaw=home, clearance=clearance,
            positioner=geometry, tracker_body=body, scan_azimuth=outer,
            inner_scan_azimuth=inner, name=name, robot_model=model, positioner_kind=kind,
            turntable=turntable, tracker_view=view, scanner_tcp=tcp, scanner_mass=mass,
            scanner_cog=cog, obstacles=obstacles, controller=controller, source=source)
    except CellError as exc:
        raise CellError(f'{where}: {exc}') from None


def _obstacles(rd: _Reader, raw: Any) -> Tuple[Obstacle, ...]:
    """Validate the ``obstacles`` list (boxes and meshes)."""
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise rd.fail('obstacles', 'must be a list of {name, center, size} boxes or {name, '
                      'mesh, xyz, rpy} meshes', raw)
    if len(raw) > MAX_OBSTACLES:
        raise rd.fail('obstacles', f'may hold at most {MAX_OBSTACLES} entries', len(raw))
    out: List[Obstacle] = []
    seen: Dict[str, int] = {}
    E = CELL_EXTENT
    turn = 2.0 * math.pi
    for i, item in enumerate(raw):
        key = f'obstacles[{i}]'
        if not isinstance(item, Mapping):
            raise rd.fail(key, 'must be a mapping {name, center, size} or {name, mesh, xyz}',
                          item)
        is_mesh = 'mesh' in item
        rd.keys(item, key, _MESH_KEYS if is_mesh else _BOX_KEYS)
        if 'name' not in item:
            raise CellError(f'{rd.where}: {key}.name is required')
        name = rd.text(f'{key}.name', item['name'])
        if name in RESERVED_BODY_NAMES:
            raise rd.fail(f'{key}.name', f'must not be one of the cell\'s own bodies '
                          f'{list(RESERVED_BODY_NAMES)}', name)
        if name in seen:
            raise rd.fail(f'{key}.name', f'is already the name of obstacles[{seen[name]}]: '
                          'names must be unique', name)
        seen[name] = i
        rpy = rd.vector(f'{key}.rpy', item['rpy'], 3, -turn, turn, angle=True) \
            if 'rpy' in item else (0.0, 0.0, 0.0)
        if is_mesh:
            path = rd.text(f'{key}.mesh', item['mesh'])
            full_path = os.path.abspath(path if os.path.isabs(path)
                                        else os.path.join(rd.folder, path))
            if not os.path.isfile(full_path):
                raise rd.fail(f'{key}.mesh', 'must name a mesh file (STL, OBJ, PLY; relative '
                              f'to the cell file\'s folder): no file at {full_path}', path)
            units = rd.choice(f'{key}.units', item.get('units', 'm'), tuple(MESH_UNITS))
            xyz = rd.vector(f'{key}.xyz', item['xyz'], 3, -E, E, 'm') if 'xyz' in item \
                else (0.0, 0.0, 0.0)
            out.append(Obstacle(name, xyz, (), rpy, full_path, units, hash_file(full_path)))
        else:
            for k in ('center', 'size'):
                if k not in item:
                    raise CellError(f'{rd.where}: {key}.{k} is required for a box obstacle '
                                    '({name, center, size}; or give mesh: FILE)')
            center = rd.vector(f'{key}.center', item['center'], 3, -E, E, 'm')
            size = rd.vector(f'{key}.size', item['size'], 3, 1e-3, E, 'm')
            out.append(Obstacle(name, center, size, rpy))
    return tuple(out)


def load_cell(path: str) -> CellLayout:
    """Read and validate a cell file (YAML, see the module docstring).

    :param path: the file.
    :returns: the description (``source`` = the absolute path).
    :raises CellError: when the file is missing, not YAML, or a value is bad (the message
        names the file and the field).
    """
    if not isinstance(path, str) or not path:
        raise CellError('cell file path is empty')
    full = os.path.abspath(path)
    try:
        with open(full, encoding='utf-8') as fh:
            text = fh.read()
    except OSError as exc:
        raise CellError(f'cannot read cell file {path}: {exc.strerror or exc}') from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise CellError(f'cell file {path} is not valid YAML: {exc}') from exc
    return cell_from_definition(data, where=f'cell file {path}', folder=os.path.dirname(full),
                                source=full)


def cell_or_default(path: str) -> CellLayout:
    """Return the cell of a file, or the default cell for ``''``.

    :param path: cell file, '' = :func:`default_cell`.
    :returns: the description.
    :raises CellError: on a bad file.
    """
    return load_cell(path) if path else default_cell()


# ---------------------------------------------------------------------- writing
def _fmt(value: float, scale: float = 1.0) -> str:
    """Shortest text of ``value / scale`` that reads back (times ``scale``) to ``value``."""
    v = float(value) / scale
    text = repr(v)
    for digits in range(6, 18):
        candidate = f'{v:.{digits}g}'
        if float(candidate) * scale == float(value):
            text = candidate
            break
    return '0' if float(text) == 0.0 else text


def _vec(values: Sequence[float], scale: float = 1.0) -> str:
    return '[' + ', '.join(_fmt(v, scale) for v in values) + ']'


def cell_yaml(layout: CellLayout, *, angles: str = 'deg',
              tracker_target: Optional[Sequence[float]] = None, header: str = '') -> str:
    """Write a cell description as a commented cell file (YAML text).

    :param layout: the cell.
    :param angles: ``'deg'`` or ``'rad'`` for every angle of the file.
    :param tracker_target: write the tracker orientation as this look-at point (m) instead
        of rpy; it must reproduce the layout's tracker orientation.
    :param header: comment lines put first (without ``#``).
    :returns: the text; :func:`load_cell` reads it back to the same identity.
    :raises CellError: on an unknown angle unit, a look-at point that does not give the
        layout's orientation, or a mesh obstacle (write those by hand).
    """
    if angles not in ANGLE_UNITS:
        raise CellError(f'angles must be one of {list(ANGLE_UNITS)}, got {angles!r}')
    k = ANGLE_UNITS[angles]
    d = layout.definition()
    r, p, t, s = d['robot'], d['positioner'], d['tracker'], d['scanner']
    tt, pr, c = p['turntable'], p['presentation'], d['controller']
    lines = [f'# {line}'.rstrip() for line in header.splitlines()] if header else []

    def add(text: str) -> None:
        code, sep, comment = text.partition('  # ')
        code = code.rstrip()
        lines.append(f'{code.ljust(COMMENT_COLUMN - 1)} # {comment.strip()}' if sep else code)
    add(f'name: {json.dumps(layout.name)}')
    add(f'angles: {angles}                    # unit of every angle in this file (rad or deg)')
    add('robot:')
    add(f'  model: {r["model"]}   # one of {list(ROBOT_MODELS)}')
    add(f'  base_xyz: {_vec(r["base_xyz"])}     # m: base_link origin in the world (floor, '
        'z up)')
    add(f'  base_yaw: {_fmt(r["base_yaw"], k)}                   # about the world z axis')
    add('positioner:')
    add(f'  kind: {p["kind"]}      # hexapod holding a turntable (the casing sits on it)')
    add(f'  base_xyz: {_vec(p["base_xyz"])}          # m: hexapod base frame on the floor')
    add(f'  base_yaw: {_fmt(p["base_yaw"], k)}')
    add(f'  top_height: {_fmt(p["top_height"])}                # m: turntable top face above '
        'the base (nominal pose)')
    add(f'  pose: {_vec(p["pose"][:3])[:-1]}, {_vec(p["pose"][3:], k)[1:]}   # hexapod offset '
        'of the top: x y z (m), roll pitch yaw')
    add('  turntable:                      # the yaw axis that turns the casing')
    add('    limits: unlimited  # [lower, upper], or unlimited' if tt['limits'] == 'unlimited'
        else f'    limits: {_vec(tt["limits"], k)}')
    add(f'    speed: {_fmt(tt["speed"], k)}                     # per s')
    add(f'    accel: {_fmt(tt["accel"], k)}                    # per s^2')
    add(f'    home: {_fmt(tt["home"], k)}                        # yaw when a plan gives none')
    add('  presentation:                   # world azimuths where the scanned wall is presented')
    add(f'    outer: {_fmt(pr["outer"], k)}                     # outer-wall patches (toward '
        'the robot)')
    add(f'    inner: {_fmt(pr["inner"], k)}                       # inner-wall patches (the '
        'far wall)')
    add('  geometry:                       # body sizes, m (collision model)')
    for name, v in p['geometry'].items():
        scale = k if name in PositionerGeometry.ANGLES else 1.0
        add(f'    {name}: {_fmt(v, scale)}')
    add('fixture:')
    add(f'  height: {_fmt(layout.fixture_height)}                    # m: turntable top -> '
        'casing bottom (workpiece origin)')
    add('scanner:')
    add(f'  mount: {{xyz: {_vec(s["mount"]["xyz"])}, rpy: {_vec(s["mount"]["rpy"], k)}}}'
        '   # tool0 -> scanner optical frame')
    add(f'  tcp: {{xyz: {_vec(s["tcp"]["xyz"])}, rpy: {_vec(s["tcp"]["rpy"], k)}}}'
        '               # scanner -> TCP of the robot program')
    add(f'  mass: {_fmt(s["mass"])}                       # kg, scanner + bracket (RAPID '
        'tooldata)')
    add(f'  cog: {_vec(s["cog"])}               # m, centre of gravity in tool0')
    add('tracker:')
    add(f'  xyz: {_vec(t["xyz"])}   # m: tracker origin (camera bar centre)')
    if tracker_target is not None:
        check = look_at(t['xyz'], tracker_target)
        if not np.allclose(check, layout.tracker, atol=1e-12):
            raise CellError('cell_yaml: tracker_target does not reproduce the tracker '
                            'orientation')
        add(f'  look_at: {_vec(tracker_target)}        # m: the viewing axis points here')
    else:
        add(f'  rpy: {_vec(t["rpy"], k)}')
    add(f'  near: {_fmt(t["near"])}                       # m: working volume along the '
        'viewing axis')
    add(f'  far: {_fmt(t["far"])}')
    add(f'  half_angle_h: {_fmt(t["half_angle_h"], k)}                # field of view '
        'half-angles')
    add(f'  half_angle_v: {_fmt(t["half_angle_v"], k)}')
    add(f'  baseline: {_fmt(t["baseline"])}                   # m between the two cameras')
    add(f'  min_targets: {t["min_targets"]}                  # targets in view needed to '
        'track the scanner')
    add('  body:                           # sizes of the camera bar and tripod, m')
    for name, v in t['body'].items():
        add(f'    {name}: {_fmt(v)}')
    add(f'clearance: {_fmt(d["clearance"])}                   # m: collision margin the '
        'planner keeps')
    if not layout.obstacles:
        add('obstacles: []  # boxes {name, center, size, rpy}, meshes {name, mesh, xyz, rpy}')
    else:
        add('obstacles:                       # static bodies: boxes {name, center, size, '
            'rpy}')
    for o in layout.obstacles:
        if o.is_mesh:
            raise CellError(f'cell_yaml: obstacle {o.name!r} is a mesh; write mesh obstacles '
                            'by hand')
        add(f'  - {{name: {o.name}, center: {_vec(o.center)}, size: {_vec(o.size)}, '
            f'rpy: {_vec(o.rpy, k)}}}')
    add('controller:                      # names in the robot program (RAPID)')
    for name, v in c.items():
        add(f'  {name}: {v}')
    return '\n'.join(lines) + '\n'


#: Header of the shipped default cell file.
DEFAULT_CELL_HEADER = (
    'The default casescan cell (casescan_planner.core.cell.default_cell), written by\n'
    '  python -m casescan_planner.core.cell --write-default FILE\n'
    'Do not edit: a test checks that this file is current. Copy it to describe your cell\n'
    '(keys: docs/cells.md); every key but name is optional (the default cell\'s value).')


def default_cell_yaml() -> str:
    """Return the text of the shipped ``casescan_bringup/config/cell.yaml``."""
    return cell_yaml(default_cell(), angles='deg', tracker_target=DEFAULT_TRACKER_TARGET,
                     header=DEFAULT_CELL_HEADER)


# ---------------------------------------------------------------- turntable yaw
def pose_view_azimuth(poses_workpiece: np.ndarray) -> np.ndarray:
    """Azimuth (rad, workpiece frame) of the wall patch each scanner pose faces.

    Taken from the viewing direction only (not the position), so every pose of one linear
    scan move (fixed orientation) gets the same value: for a pose looking inward (outer
    wall) it is the azimuth of ``-z``, for a pose looking outward (inner wall) that of
    ``+z``.

    :param poses_workpiece: ``(N, 4, 4)`` scanner poses in the workpiece frame.
    :returns: ``(N,)`` azimuth in ``(-pi, pi]``.
    """
    P = np.asarray(poses_workpiece, dtype=float)
    z = P[:, :2, 2]
    sign = np.where(pose_is_inner(P), 1.0, -1.0)
    return np.arctan2(sign * z[:, 1], sign * z[:, 0])


def pose_is_inner(poses_workpiece: np.ndarray) -> np.ndarray:
    """Whether each scanner pose looks outward (at the inner wall from inside).

    A pose looks outward when its viewing axis points away from the casing axis at the
    point it looks at (``z . (p + 0.3 z)`` horizontally positive).

    :param poses_workpiece: ``(N, 4, 4)`` scanner poses in the workpiece frame.
    :returns: ``(N,)`` bool.
    """
    P = np.asarray(poses_workpiece, dtype=float)
    z = P[:, :2, 2]
    target = P[:, :2, 3] + 0.3 * z
    return np.einsum('ni,ni->n', z, target) > 0.0


def positioner_yaw_facing(poses_workpiece: np.ndarray, layout: CellLayout,
                          segments: Optional[Sequence[int]] = None) -> np.ndarray:
    """Turntable yaw per pose that presents each pose's wall patch at the scan azimuth.

    The azimuth comes from the viewing direction (:func:`pose_view_azimuth`), so poses of one
    linear scan move share one yaw and the move stays linear in the world; a posture
    adjustment then turns the table by the adjustment angle. With ``segments`` (an id per
    pose) the yaw is additionally made constant within each segment (circular mean). The
    result is unwrapped so consecutive values differ by less than pi.

    :param poses_workpiece: ``(N, 4, 4)`` scanner poses in the workpiece frame.
    :param layout: cell layout (``scan_azimuth``, ``inner_scan_azimuth``; the workpiece's
        own world yaw from ``world_from_workpiece(0)`` is taken into account).
    :param segments: optional ``(N,)`` segment ids.
    :returns: ``(N,)`` yaw, rad.
    :raises CellError: on mismatched lengths.
    """
    P = np.asarray(poses_workpiece, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise CellError(f'poses must be (N, 4, 4), got {P.shape}')
    az = pose_view_azimuth(P)
    inner = pose_is_inner(P)
    W0 = layout.world_from_workpiece(0.0)
    base_yaw = math.atan2(W0[1, 0], W0[0, 0])
    want = np.where(inner, layout.inner_scan_azimuth, layout.scan_azimuth)
    yaw = want - base_yaw - az
    if segments is not None:
        seg = np.asarray(segments)
        if seg.shape != (P.shape[0],):
            raise CellError(f'segments must have one id per pose ({P.shape[0]}), got '
                            f'{seg.shape}')
        out = np.empty_like(yaw)
        for s in np.unique(seg):
            m = seg == s
            mean = math.atan2(np.sin(yaw[m]).mean(), np.cos(yaw[m]).mean())
            out[m] = mean
        yaw = out
    return np.unwrap(yaw)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m casescan_planner.core.cell``: check a cell file or write the default one.

    :param argv: ``--write-default FILE`` or ``--check FILE``.
    :returns: exit code (0 ok, 1 bad cell file, 2 usage).
    """
    import argparse
    import sys
    ap = argparse.ArgumentParser(prog='python -m casescan_planner.core.cell',
                                 description='Check a casescan cell file, or write the '
                                             'default cell file.')
    group = ap.add_mutually_exclusive_group(required=True)
    group.add_argument('--write-default', metavar='FILE',
                       help='write the default cell (default_cell()) as a cell file')
    group.add_argument('--check', metavar='FILE',
                       help='validate a cell file and print its identity')
    args = ap.parse_args(argv)
    if args.write_default:
        with open(args.write_default, 'w', encoding='utf-8') as fh:
            fh.write(default_cell_yaml())
        print(f'wrote {args.write_default}: {default_cell().identity}')
        return 0
    try:
        cell = load_cell(args.check)
    except CellError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    print(f'{args.check}: cell {cell.identity}, {len(cell.obstacles)} obstacles')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
