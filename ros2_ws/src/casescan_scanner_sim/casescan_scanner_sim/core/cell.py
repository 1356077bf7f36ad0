"""Layout of the scanning cell: robot, positioner (hexapod + turntable), casing, tracker.

All transforms are homogeneous ``(4, 4)`` arrays in m; ``A_from_B`` style names are avoided
in the fields, each field says which frame it places in which. The world frame is on the
floor (z up) at the foot of the positioner.

Positioner model (paper section 2.1: the casing sits on a 6-DOF parallel platform; here the
platform carries a rotary table, the "turntable", whose yaw is the extra DOF a plan may use):

``world <- positioner_base`` (hexapod base on the floor) ``<- Tz(positioner_top_height)``
(nominal top face of the turntable) ``<- pose(positioner_pose)`` (the hexapod's 6-DOF
offset of that top, x, y, z, roll, pitch, yaw) ``<- workpiece_on_positioner`` (top face ->
workpiece frame: the fixture height) ``<- Rz(yaw)`` (turntable yaw about the workpiece z
axis). So :meth:`CellLayout.world_from_workpiece` = that product.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Optional, Sequence

import numpy as np

from casescan_planner.core import transforms as tf

from casescan_scanner_sim.core.robot_model import DEFAULT_SCANNER_MOUNT
from casescan_scanner_sim.errors import CellError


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

    def __post_init__(self) -> None:
        """Validate the sizes."""
        for name in ('base_radius', 'base_thickness', 'platform_radius', 'platform_thickness',
                     'leg_radius', 'table_radius', 'table_thickness', 'fixture_radius',
                     'fixture_post', 'fixture_bar', 'fixture_bar_thickness'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise CellError(f'positioner.{name} must be a positive number (m), got {v!r}')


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


@dataclass(frozen=True)
class CellLayout:
    """Geometry of the cell; every transform is (4, 4), m.

    :param robot_base: world <- ``base_link`` of the robot.
    :param positioner_base: world <- hexapod base frame (on the floor, z up, centre).
    :param positioner_top_height: height of the turntable's top face above the hexapod base
        frame in the nominal platform pose, m.
    :param positioner_pose: 6-DOF offset (x, y, z m, roll, pitch, yaw rad) of the hexapod
        top from its nominal pose.
    :param workpiece_on_positioner: positioner top face <- workpiece (bottom centre of the
        casing, z along its axis): the fixture.
    :param yaw: turntable yaw about the workpiece z axis, rad (the current / default value;
        plans give their own per pose).
    :param tracker: world <- tracker frame (z = viewing axis, x along the camera bar).
    :param scanner_mount: ``tool0`` <- ``scanner`` (optical origin).
    :param clearance: collision clearance margin, m.
    :param positioner: positioner sizes.
    :param tracker_body: tracker sizes.
    :param scan_azimuth: world azimuth (rad, about the workpiece axis at its origin) at
        which the turntable presents the surface being scanned to the robot
        (:func:`positioner_yaw_facing`).
    :param inner_scan_azimuth: the same for inner-wall poses (the wall seen from inside).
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

    def __post_init__(self) -> None:
        """Validate and freeze the arrays."""
        for name in ('robot_base', 'positioner_base', 'workpiece_on_positioner', 'tracker',
                     'scanner_mount'):
            arr = np.array(getattr(self, name), dtype=float)
            if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
                raise CellError(f'cell.{name} must be a finite (4, 4) transform, got shape '
                                f'{arr.shape}')
            R = arr[:3, :3]
            if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0.0 \
                    or not np.allclose(arr[3], (0.0, 0.0, 0.0, 1.0)):
                raise CellError(f'cell.{name} is not a rigid transform (rotation part must be '
                                'orthonormal with det +1, last row 0 0 0 1)')
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        pose = np.array(self.positioner_pose, dtype=float)
        if pose.shape != (6,) or not np.all(np.isfinite(pose)):
            raise CellError(f'cell.positioner_pose needs 6 finite values, got '
                            f'{self.positioner_pose!r}')
        pose.setflags(write=False)
        object.__setattr__(self, 'positioner_pose', pose)
        for name in ('positioner_top_height', 'yaw', 'clearance', 'scan_azimuth',
                     'inner_scan_azimuth'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise CellError(f'cell.{name} must be a finite number, got {v!r}')
        if self.positioner_top_height <= 0.0:
            raise CellError('cell.positioner_top_height must be > 0 m, got '
                            f'{self.positioner_top_height}')
        if not 0.0 <= self.clearance <= 0.5:
            raise CellError(f'cell.clearance must be in [0, 0.5] m, got {self.clearance}')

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

    def with_changes(self, **changes: object) -> 'CellLayout':
        """Copy with some fields replaced (validated again).

        :param changes: field name -> new value.
        :returns: new layout.
        """
        return replace(self, **changes)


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


def default_cell() -> CellLayout:
    """Return the default cell, laid out so the paper's outer and inner rings are reachable.

    World frame on the floor at the foot of the positioner, z up. Numbers (m, rad):

    * robot base at ``(-2.10, 0, 0)``, facing +x (toward the casing axis);
    * hexapod base at the origin; turntable top face at 0.49 m; fixture 0.16 m; casing
      bottom (workpiece origin) at 0.65 m, so the paper's rings lie 0.71-1.11 m above the
      floor;
    * scanner on a 90 deg bracket (:data:`~casescan_scanner_sim.core.robot_model.
      DEFAULT_SCANNER_MOUNT`): the flange axis is the scanner's y axis, the flange sits on
      the scanner's -y face, so with scanner y pointing down the wall the robot holds the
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
      twenty targets in view (:func:`~casescan_scanner_sim.core.tracker.default_targets`);
    * clearance margin 0.02 m.

    The layout study (docs, reach tests) explains the choice: with a straight mount the
    outer rings need the robot >= 2.0 m away but the inner rings need it <= 1.7 m.

    :returns: the layout.
    """
    d = DEFAULT_ROBOT_DISTANCE
    h = DEFAULT_WORKPIECE_HEIGHT
    fixture = DEFAULT_FIXTURE_HEIGHT
    robot_base = _translation(-d, 0.0, 0.0)
    positioner_base = np.eye(4)
    wop = _translation(0.0, 0.0, fixture)
    az = DEFAULT_TRACKER_AZIMUTH
    eye = (DEFAULT_TRACKER_DISTANCE * math.cos(az), DEFAULT_TRACKER_DISTANCE * math.sin(az),
           DEFAULT_TRACKER_HEIGHT)
    target = (-0.30, 0.0, h + 0.35)
    tracker = look_at(eye, target)
    return CellLayout(robot_base=robot_base, positioner_base=positioner_base,
                      positioner_top_height=h - fixture,
                      positioner_pose=np.zeros(6), workpiece_on_positioner=wop,
                      tracker=tracker, scanner_mount=DEFAULT_SCANNER_MOUNT.copy(),
                      yaw=0.0, clearance=0.02, scan_azimuth=math.pi,
                      inner_scan_azimuth=0.0)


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
