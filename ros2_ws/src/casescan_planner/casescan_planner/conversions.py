"""Conversions between the planner's core types and the ROS messages (the only such module).

Every conversion fills every field of the message. SI units throughout.
"""
from __future__ import annotations

import json
import math
from dataclasses import replace
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from builtin_interfaces.msg import Duration, Time
from casescan_msgs.msg import CasingGeometry, ScannerModel as ScannerModelMsg
from casescan_msgs.msg import ScanPlan as ScanPlanMsg
from casescan_msgs.msg import ScanRing
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Vector3
from rcl_interfaces.msg import ParameterType
from rclpy.parameter import parameter_value_to_python
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from casescan_planner.core.casing import ConeCasing, MeshCasing, casing_from_parameters
from casescan_planner.core.cell import CellIdentity
from casescan_planner.core.identity import CasingIdentity, hash_definition
from casescan_planner.core.kinds import (ADJUST, APPROACH, RETREAT, RISE, SCAN, SURFACES,
                                         SegmentKind, surface_code, surface_name)
from casescan_planner.core.plan import PlanOptions, Ring, ScanPlan
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.core.sections import ProfileCasing, profile_from_definition
from casescan_planner.errors import CasingError, PlannerError

SCANNER_FIELDS = ('standoff', 'standoff_min', 'standoff_max', 'field_width', 'field_height',
                  'fan_angle', 'sector_angle', 'accuracy', 'point_rate')


# ---------------------------------------------------------------- casing / scanner
#: Largest difference accepted between a mesh casing's fitted transform in a message and a
#: fit of the same file here (the fit is deterministic; this absorbs printing only).
MESH_TRANSFORM_TOLERANCE = 1e-9


def casing_to_msg(casing: Any, frame_id: str = '') -> CasingGeometry:
    """Casing -> ``casescan_msgs/CasingGeometry`` (geometry and identity).

    A parametric cone gives its parameters; a mesh casing its file, fitted single cone and
    file -> workpiece transform; a section-list casing its definition (JSON) and single cone
    (zeros when none exists). Every casing gives its identity (name, hash, source).

    :param casing: ``ConeCasing``, ``MeshCasing`` or ``ProfileCasing``.
    :param frame_id: frame id ('' = the casing's own).
    :returns: the message.
    """
    msg = CasingGeometry()
    msg.frame_id = frame_id or str(getattr(casing, 'frame_id', '') or 'workpiece')
    try:
        cone = casing.cone
    except CasingError:
        cone = None                                 # no single cone: the profile speaks
    if cone is not None:
        msg.bottom_radius = float(cone.bottom_radius)
        msg.height = float(cone.height)
        msg.cone_angle = float(cone.cone_angle)
        msg.wall_thickness = float(cone.wall_thickness)
    msg.mesh_file = str(getattr(casing, 'path', '') or '') if isinstance(casing, MeshCasing) \
        else ''
    msg.with_features = bool(len(getattr(casing, 'features', ()) or ()) > 0) \
        if isinstance(casing, ConeCasing) else False
    ident = getattr(casing, 'identity', None)
    if ident is not None:
        msg.name, msg.sha256, msg.identity_source = ident.name, ident.sha256, ident.source
    if isinstance(casing, MeshCasing):
        msg.mesh_transform = [float(v) for v in np.asarray(casing.model.axis.matrix).ravel()]
    if isinstance(casing, ProfileCasing):
        msg.sections = json.dumps(casing.definition, sort_keys=True, separators=(',', ':'))
    return msg


def casing_from_msg(msg: Any, default_frame: str = 'workpiece') -> Any:
    """``CasingGeometry`` -> casing, checked against the identity the message carries.

    A section list (``sections``) builds that casing; a ``mesh_file`` loads the mesh (kept
    for the same file content, :func:`~casescan_planner.core.casing.load_mesh_casing`);
    otherwise the parameters build the cone (with the paper's features scaled to it if
    asked). When the message gives a hash, the casing built here must have the same one:
    a mesh file changed since the plan was made, or parameters that no longer build the
    same casing, are refused; a mesh whose fit here differs from the message's transform
    too. Messages without identity (older bags) are not checked.

    :param msg: the message (rclpy or rosbags).
    :param default_frame: frame id when ``msg.frame_id`` is empty.
    :returns: ``ConeCasing``, ``MeshCasing`` or ``ProfileCasing``.
    :raises PlannerError: on invalid geometry, a bad mesh file, or an identity mismatch.
    """
    frame = str(msg.frame_id) or default_frame
    sections = str(getattr(msg, 'sections', '') or '')
    if sections:
        casing: Any = _profile_casing(sections, frame)
    else:
        casing = casing_from_parameters(float(msg.bottom_radius), float(msg.height),
                                        float(msg.cone_angle), float(msg.wall_thickness),
                                        mesh_file=str(msg.mesh_file),
                                        with_features=bool(msg.with_features),
                                        frame_id=frame)
    sha = str(getattr(msg, 'sha256', '') or '')
    if sha and casing.identity.sha256 != sha:
        what = {'mesh file': f'the mesh file {msg.mesh_file} changed since the plan was made',
                'parameters': 'these parameters build another casing here (another casescan '
                              'version?)',
                'section list': 'the section list builds another casing here'}.get(
            casing.identity.source, 'the casing built here is another one')
        raise CasingError(f'casing {getattr(msg, "name", "") or casing.identity.name!r}: '
                          f'{what}: its hash is sha256:{casing.identity.short}, the plan was '
                          f'made for sha256:{sha[:12]}; plan again for this casing')
    transform = np.asarray(getattr(msg, 'mesh_transform', ()), dtype=float).reshape(-1)
    if isinstance(casing, MeshCasing) and transform.size:
        here = np.asarray(casing.model.axis.matrix, dtype=float)
        if transform.size != 16 or not np.allclose(transform.reshape(4, 4), here, rtol=0.0,
                                                   atol=MESH_TRANSFORM_TOLERANCE):
            raise CasingError(f'casing mesh {msg.mesh_file}: the fitted file -> workpiece '
                              'transform here differs from the one in the plan; plan again '
                              'with this casescan version')
    return casing


def _profile_casing(text: str, frame: str) -> Any:
    """Build a section-list casing from its canonical definition (JSON) in a message."""
    try:
        definition = json.loads(text)
        profile = profile_from_definition(definition, where='CasingGeometry.sections')
        ident = CasingIdentity(str(definition['name']), hash_definition(definition),
                               'section list')
    except CasingError:
        raise
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise CasingError(f'CasingGeometry.sections is not a section-list definition: '
                          f'{type(exc).__name__}: {exc}') from exc
    return ProfileCasing(profile=profile, identity=ident, definition=definition,
                         frame_id=frame)


def scanner_to_msg(scanner: ScannerModel) -> ScannerModelMsg:
    """Scanner model -> ``casescan_msgs/ScannerModel``.

    :param scanner: the model.
    :returns: the message.
    """
    msg = ScannerModelMsg()
    for name in SCANNER_FIELDS:
        setattr(msg, name, float(getattr(scanner, name)))
    return msg


def scanner_from_msg(msg: ScannerModelMsg) -> ScannerModel:
    """``casescan_msgs/ScannerModel`` -> validated scanner model.

    :param msg: the message.
    :returns: the model.
    :raises PlannerError: on invalid values.
    """
    return ScannerModel(**{name: float(getattr(msg, name)) for name in SCANNER_FIELDS})


def scanner_msg_is_empty(msg: ScannerModelMsg) -> bool:
    """Whether every field of a scanner message is zero (= "use the default").

    :param msg: the message.
    :returns: True if all fields are 0.
    """
    return all(float(getattr(msg, name)) == 0.0 for name in SCANNER_FIELDS)


def casing_msg_is_empty(msg: CasingGeometry) -> bool:
    """Whether a casing message is all zero with no mesh and no sections (= "use the default").

    :param msg: the message.
    :returns: True if it carries no geometry.
    """
    return (not msg.mesh_file and not str(getattr(msg, 'sections', '') or '')
            and msg.bottom_radius == 0.0 and msg.height == 0.0
            and msg.cone_angle == 0.0 and msg.wall_thickness == 0.0)


# ---------------------------------------------------------------- poses / plans
def pose_msg(position: Sequence[float], quat: Sequence[float]) -> Pose:
    """Position (m) and quaternion (x, y, z, w) -> ``geometry_msgs/Pose``.

    :param position: ``(3,)`` m.
    :param quat: ``(4,)`` (x, y, z, w).
    :returns: the pose.
    """
    p = Pose()
    p.position = Point(x=float(position[0]), y=float(position[1]), z=float(position[2]))
    p.orientation = Quaternion(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]),
                               w=float(quat[3]))
    return p


def ring_to_msg(ring: Ring) -> ScanRing:
    """Core ring -> ``casescan_msgs/ScanRing``.

    :param ring: the ring.
    :returns: the message.
    """
    msg = ScanRing()
    msg.index = int(ring.index)
    msg.surface = surface_code(ring.surface)
    msg.height = float(ring.height)
    msg.radius = float(ring.radius)
    msg.path_radius = float(ring.path_radius)
    msg.deflection_angle = float(ring.deflection_angle)
    msg.postures = int(ring.postures)
    msg.scan_length = float(ring.scan_length)
    msg.rise_length = float(ring.rise_length)
    msg.first_pose = int(ring.first_pose)
    msg.pose_count = int(ring.pose_count)
    msg.standoff = float(ring.standoff)
    msg.segment = int(ring.segment)
    msg.section = str(ring.section)
    return msg


def plan_frame(plan: ScanPlan, frame_id: str = '') -> str:
    """Frame of a plan's poses: ``frame_id``, else the plan's, else its casing's.

    :param plan: the plan.
    :param frame_id: explicit frame ('' = none).
    :returns: the frame id (``'workpiece'`` when nothing names one).
    """
    if frame_id or plan.frame_id:
        return frame_id or plan.frame_id
    return str(getattr(plan.casing, 'frame_id', '') or 'workpiece')


def plan_to_msg(plan: ScanPlan, stamp: Optional[Time] = None, frame_id: str = ''
                ) -> ScanPlanMsg:
    """Core plan -> ``casescan_msgs/ScanPlan`` (every field filled).

    A plan without casing or scanner (decoded from a message that gave none) gets the empty
    ``CasingGeometry`` / all-zero ``ScannerModel`` back.

    :param plan: the plan.
    :param stamp: header stamp (default zero time).
    :param frame_id: header frame ('' = :func:`plan_frame`).
    :returns: the message.
    """
    frame = plan_frame(plan, frame_id)
    msg = ScanPlanMsg()
    msg.header = Header(stamp=stamp or Time(), frame_id=frame)
    msg.method = plan.method
    if plan.casing is not None:
        msg.casing = casing_to_msg(plan.casing, frame)
    if plan.scanner is not None:
        msg.scanner = scanner_to_msg(plan.scanner)
    msg.speed = float(plan.speed)
    msg.adjust_time = float(plan.adjust_time)
    msg.rings = [ring_to_msg(r) for r in plan.rings]
    msg.poses = [pose_msg(p, q) for p, q in zip(plan.positions, plan.quaternions)]
    msg.segment_kinds = [int(k) for k in plan.kinds]
    msg.trigger = [bool(t) for t in plan.trigger]
    msg.ring_index = [int(i) for i in plan.ring_index]
    msg.positioner_yaw = ([] if plan.positioner_yaw is None
                          else [float(v) for v in plan.positioner_yaw])
    msg.scan_length = float(plan.scan_length)
    msg.rise_length = float(plan.rise_length)
    msg.path_length = float(plan.path_length)
    msg.posture_count = int(plan.posture_count)
    msg.estimated_duration = float(plan.estimated_duration)
    if plan.cell is not None:
        msg.cell_name, msg.cell_sha256 = plan.cell.name, plan.cell.sha256
    msg.left_out = [str(line) for line in plan.left_out]
    return msg


def _pose_arrays(poses: Sequence[Any]) -> Tuple[np.ndarray, np.ndarray]:
    """Positions ``(N, 3)`` m and quaternions ``(N, 4)`` (x, y, z, w) of pose messages."""
    pos = np.array([[p.position.x, p.position.y, p.position.z] for p in poses],
                   dtype=float).reshape(-1, 3)
    quat = np.array([[p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
                     for p in poses], dtype=float).reshape(-1, 4)
    return pos, quat


def _per_pose(msg: Any, name: str, dtype: Any, n: int, optional: bool = False) -> np.ndarray:
    """Return a per-pose array field of a ScanPlan message, checked: one value per pose.

    :param optional: the field may also be empty.
    :raises PlannerError: on another length.
    """
    values = np.asarray(getattr(msg, name), dtype=dtype).reshape(-1)
    if len(values) != n and not (optional and len(values) == 0):
        allowed = f'{n}' + (' or 0' if optional else '')
        raise PlannerError(f'ScanPlan.{name} has {len(values)} entries for {n} poses; it needs '
                           f'{allowed} (one per pose)')
    return values


def _ring_from_msg(r: Any, k: int, positions: np.ndarray) -> Ring:
    """``ScanRing`` message number ``k`` -> core ring.

    Not in the message: the scanner height is the z of the ring's first pose (the ring's
    path lies in that plane), the adjust angle is ``2 pi / postures``, the Eq. 2 length
    follows from the standoff (0 when that is not given), ``gamma_max`` is 0.

    :raises PlannerError: on a bad surface code or a pose range outside the plan.
    """
    first, count = int(r.first_pose), int(r.pose_count)
    if first + count > len(positions):
        raise PlannerError(f'ScanPlan.rings[{k}] holds poses {first}..{first + count - 1}, '
                           f'the plan has {len(positions)} poses')
    surface = surface_name(int(r.surface))
    postures = int(r.postures)
    # bags recorded before ScanRing had a standoff field decode without it
    aw = float(getattr(r, 'standoff', 0.0))
    sign = 1.0 if surface == 'outer' else -1.0
    gamma = float(r.deflection_angle)
    return Ring(index=int(r.index), surface=surface, height=float(r.height),
                radius=float(r.radius), path_radius=float(r.path_radius),
                deflection_angle=gamma, postures=postures, scan_length=float(r.scan_length),
                rise_length=float(r.rise_length), first_pose=first, pose_count=count,
                scanner_height=float(positions[first, 2]) if count else 0.0,
                adjust_angle=2.0 * math.pi / postures if postures else 0.0,
                scan_length_eq2=(postures * (float(r.radius) + sign * aw) * math.tan(gamma)
                                 if aw > 0.0 else 0.0),
                standoff=aw, segment=int(getattr(r, 'segment', -1)),
                section=str(getattr(r, 'section', '')))


def plan_from_msg(msg: Any) -> ScanPlan:
    """``casescan_msgs/ScanPlan`` -> core plan: the one decoder of plan messages.

    Works on every object with the message's field names: rclpy messages (``scan_plan``
    subscribers, action goals) and messages deserialized by rosbags from a bag (the report).
    Everything the message holds is kept: casing (built from ``msg.casing`` and checked
    against its identity, :func:`casing_from_msg`; a mesh casing needs its file readable
    here), scanner, rings with their standoffs, per-pose kinds, trigger flags, ring indices
    and positioner yaw, totals, method, frame and the cell identity. An empty
    ``CasingGeometry`` gives ``casing=None``, an all-zero ``ScannerModel`` ``scanner=None``
    (hand-made plans). A plan without poses decodes to a plan of length 0.

    :param msg: the message.
    :returns: the plan (not band-checked: it is the sender's plan as it is).
    :raises PlannerError: naming the field when the per-pose arrays disagree with the poses,
        a segment kind or surface code is unknown, a ring's poses lie outside the plan, or
        the casing or scanner is invalid.
    """
    pos, quat = _pose_arrays(msg.poses)
    n = len(pos)
    kinds = _per_pose(msg, 'segment_kinds', np.int64, n)
    bad = ~np.isin(kinds, [int(k) for k in SegmentKind])
    if np.any(bad):
        i = int(np.argmax(bad))
        raise PlannerError(f'ScanPlan.segment_kinds[{i}] = {int(kinds[i])} is not a segment '
                           f'kind; allowed {int(min(SegmentKind))}..{int(max(SegmentKind))} '
                           '(ScanPlan.KIND_*)')
    kinds = kinds.astype(np.uint8)
    trigger = _per_pose(msg, 'trigger', bool, n)
    ring_index = _per_pose(msg, 'ring_index', np.int64, n)
    yaw = _per_pose(msg, 'positioner_yaw', float, n, optional=True)
    frame = str(msg.header.frame_id)
    casing = None if casing_msg_is_empty(msg.casing) else \
        casing_from_msg(msg.casing, frame or 'workpiece')
    scanner = None if scanner_msg_is_empty(msg.scanner) else scanner_from_msg(msg.scanner)
    # bags recorded before ScanPlan had the cell fields decode without a cell
    cell_sha = str(getattr(msg, 'cell_sha256', '') or '')
    cell = CellIdentity(str(getattr(msg, 'cell_name', '') or ''), cell_sha) if cell_sha else None
    rings = [_ring_from_msg(r, k, pos) for k, r in enumerate(msg.rings)]
    seg = np.concatenate([[0.0], np.linalg.norm(np.diff(pos, axis=0), axis=1)]) if n else \
        np.zeros(0)
    transfer = float(seg[(kinds == APPROACH) | (kinds == RETREAT)].sum())
    return ScanPlan(positions=pos, quaternions=quat, kinds=kinds, trigger=trigger,
                    ring_index=ring_index, positioner_yaw=yaw if len(yaw) else None,
                    rings=rings, scan_length=float(msg.scan_length),
                    rise_length=float(msg.rise_length), path_length=float(msg.path_length),
                    posture_count=int(msg.posture_count),
                    estimated_duration=float(msg.estimated_duration), speed=float(msg.speed),
                    adjust_time=float(msg.adjust_time), method=str(msg.method),
                    casing=casing, scanner=scanner, transfer_length=transfer,
                    scan_length_eq2=float(sum(r.scan_length_eq2 for r in rings)),
                    notes=tuple(getattr(casing, 'notes', ())), frame_id=frame, cell=cell,
                    left_out=tuple(str(x) for x in getattr(msg, 'left_out', ())))


def plan_to_pose_array(plan: ScanPlan, stamp: Optional[Time] = None, frame_id: str = ''
                       ) -> PoseArray:
    """Core plan -> ``geometry_msgs/PoseArray`` of the scanner poses in order.

    :param plan: the plan.
    :param stamp: header stamp.
    :param frame_id: header frame ('' = :func:`plan_frame`).
    :returns: the pose array.
    """
    msg = PoseArray()
    msg.header = Header(stamp=stamp or Time(), frame_id=plan_frame(plan, frame_id))
    msg.poses = [pose_msg(p, q) for p, q in zip(plan.positions, plan.quaternions)]
    return msg


def options_from_request(request: object, current: PlanOptions) -> PlanOptions:
    """``PlanScan`` request -> plan options; empty fields take ``current`` values.

    Empty means: ``method`` or ``surfaces`` '' , ``speed`` 0 (then ``adjust_time`` 0 is
    also taken from ``current``), ``deflection_angles`` empty.

    :param request: ``casescan_msgs/srv/PlanScan.Request``.
    :param current: the node's current options (every field the request does not carry,
        e.g. ``ring_standoff`` and ``max_postures``, is taken from them).
    :returns: options (not yet validated).
    """
    speed = float(request.speed)
    adjust = float(request.adjust_time)
    if speed == 0.0:
        speed = current.speed
        if adjust == 0.0:
            adjust = current.adjust_time
    angles = tuple(float(g) for g in request.deflection_angles) or current.deflection_angles
    return replace(current, method=request.method or current.method,
                   deflection_angles=angles,
                   deflection_margin=float(request.deflection_margin),
                   compensate_overlap=bool(request.compensate_overlap),
                   surfaces=request.surfaces or current.surfaces,
                   speed=speed, adjust_time=adjust)


def method_options_from_request(params: Sequence[Any]) -> Dict[str, Any]:
    """``PlanScan.Request.method_options`` -> ``{name: Python value}``.

    :param params: ``rcl_interfaces/Parameter`` messages.
    :returns: the values by name (checked against the method by the core).
    :raises PlannerError: on an empty name, a value without a type or a name given twice.
    """
    out: Dict[str, Any] = {}
    for p in params:
        if not p.name:
            raise PlannerError('method_options: every option needs a name')
        if p.value.type == ParameterType.PARAMETER_NOT_SET:
            raise PlannerError(f'method_options: option {p.name!r} has no value (set its '
                               'ParameterValue type and value)')
        if p.name in out:
            raise PlannerError(f'method_options: option {p.name!r} is given twice')
        value = parameter_value_to_python(p.value)
        out[p.name] = list(value) if isinstance(value, (list, tuple)) else value
    return out


# ---------------------------------------------------------------- markers
def _color(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    """Build a colour.

    :returns: ``std_msgs/ColorRGBA``.
    """
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


def plan_markers(plan: ScanPlan, stamp: Optional[Time] = None, frame_id: str = '',
                 namespace: str = 'casescan_plan') -> MarkerArray:
    """Markers of a plan for RViz / Foxglove: path line strip, ring labels, casing outline.

    Marker 0 is DELETEALL (clears markers of an older plan). The path is a LINE_STRIP with
    per-vertex colours (scan green, adjust/rise blue, approach/retreat grey); each ring has a
    TEXT_VIEW_FACING label; the casing outline is a LINE_LIST of the outer and inner rim
    circles and 24 generatrices, and the casing's solid a TRIANGLE_LIST
    (:func:`casing_mesh_marker`).

    :param plan: the plan.
    :param stamp: header stamp.
    :param frame_id: frame ('' = :func:`plan_frame`).
    :param namespace: marker namespace.
    :returns: the marker array.
    """
    frame = plan_frame(plan, frame_id)
    header = Header(stamp=stamp or Time(), frame_id=frame)
    out = MarkerArray()
    clear = Marker(header=header, ns=namespace, id=0, action=Marker.DELETEALL)
    out.markers.append(clear)
    path = Marker(header=header, ns=namespace + '/path', id=1, type=Marker.LINE_STRIP,
                  action=Marker.ADD, lifetime=Duration(), frame_locked=False)
    path.pose.orientation.w = 1.0
    path.scale = Vector3(x=0.004, y=0.0, z=0.0)
    path.color = _color(0.1, 0.8, 0.2)
    path.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in plan.positions]
    colors = {SCAN: _color(0.1, 0.8, 0.2)}
    path.colors = [colors.get(int(k), _color(0.2, 0.4, 1.0) if int(k) in (ADJUST, RISE)
                              else _color(0.6, 0.6, 0.6)) for k in plan.kinds]
    out.markers.append(path)
    for ring in plan.rings:
        label = Marker(header=header, ns=namespace + '/rings', id=100 + ring.index,
                       type=Marker.TEXT_VIEW_FACING, action=Marker.ADD)
        p = plan.positions[ring.first_pose]
        label.pose.position = Point(x=float(p[0]), y=float(p[1]), z=float(p[2]) + 0.03)
        label.pose.orientation.w = 1.0
        label.scale = Vector3(x=0.0, y=0.0, z=0.03)
        label.color = _color(1.0, 1.0, 1.0)
        label.text = (f'ring {ring.index} {ring.surface}: n={ring.postures}, '
                      f'gamma={math.degrees(ring.deflection_angle):.2f} deg')
        out.markers.append(label)
    cone = plan.casing.cone
    outline = Marker(header=header, ns=namespace + '/casing', id=2, type=Marker.LINE_LIST,
                     action=Marker.ADD)
    outline.pose.orientation.w = 1.0
    outline.scale = Vector3(x=0.002, y=0.0, z=0.0)
    outline.color = _color(0.8, 0.7, 0.3, 0.8)
    theta = np.linspace(0.0, 2.0 * math.pi, 73)
    pts: List[Point] = []
    for surface in SURFACES:
        for z in (0.0, cone.height):
            r = float(cone.surface_radius(surface, z))
            for a, b in zip(theta[:-1], theta[1:]):
                pts.append(Point(x=r * math.cos(a), y=r * math.sin(a), z=z))
                pts.append(Point(x=r * math.cos(b), y=r * math.sin(b), z=z))
    r0, r1 = float(cone.outer_radius(0.0)), float(cone.outer_radius(cone.height))
    for a in theta[:-1:3]:
        pts.append(Point(x=r0 * math.cos(a), y=r0 * math.sin(a), z=0.0))
        pts.append(Point(x=r1 * math.cos(a), y=r1 * math.sin(a), z=float(cone.height)))
    outline.points = pts
    out.markers.append(outline)
    solid = casing_mesh_marker(plan.casing, header, namespace + '/casing_mesh')
    if solid is not None:
        out.markers.append(solid)
    return out


#: Mesh spacing of the casing's mesh marker, m (the paper's casing: about 8000 triangles).
MARKER_MESH_SPACING = 0.04
#: Largest triangle count of a casing mesh marker (a finer mesh casing gets the outline only).
MARKER_MAX_FACES = 20000


def casing_mesh_marker(casing: Any, header: Header, namespace: str) -> Optional[Marker]:
    """Return the casing's solid as a TRIANGLE_LIST marker (id 3), or None when too large.

    The mesh is ``casing.mesh(MARKER_MESH_SPACING)`` (a mesh casing: its own mesh), in the
    plan's frame (the workpiece), one translucent colour.

    :param casing: the plan's casing.
    :param header: header of the markers.
    :param namespace: marker namespace.
    :returns: the marker; None for a mesh over :data:`MARKER_MAX_FACES` triangles or a casing
        without a mesh.
    """
    try:
        mesh = casing.mesh(MARKER_MESH_SPACING)
    except (AttributeError, PlannerError):
        return None
    if len(mesh.faces) > MARKER_MAX_FACES:
        return None
    marker = Marker(header=header, ns=namespace, id=3, type=Marker.TRIANGLE_LIST,
                    action=Marker.ADD)
    marker.pose.orientation.w = 1.0
    marker.scale = Vector3(x=1.0, y=1.0, z=1.0)
    marker.color = _color(0.75, 0.75, 0.78, 0.6)
    corners = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces).reshape(-1)]
    marker.points = [Point(x=x, y=y, z=z) for x, y, z in corners.tolist()]
    return marker
