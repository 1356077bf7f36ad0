"""Tests of casescan_planner.conversions: message constants and the plan decoder."""
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from casescan_msgs.msg import ScanPlan as ScanPlanMsg
from casescan_msgs.msg import ScanRing
from geometry_msgs.msg import Pose

from casescan_planner.conversions import plan_from_msg, plan_to_msg
from casescan_planner.core.casing import (ConeCasing, MeshCasing, casing_from_parameters,
                                          paper_casing)
from casescan_planner.core.kinds import (RING_SURFACES, SURFACES, SegmentKind, surface_code,
                                         surface_name)
from casescan_planner.core.plan import (PlanOptions, assemble_plan, paper_options, plan_scan,
                                        ring_specs)
from casescan_planner.core.scanner import paper_scanner
from casescan_planner.errors import PlannerError


def _constants(msg_class: type, prefix: str) -> dict:
    """Constants ``PREFIX_*`` of a generated rclpy message class, by name without prefix."""
    meta = type(msg_class)
    return {name[len(prefix):]: getattr(msg_class, name) for name in dir(meta)
            if name.startswith(prefix)}


def test_message_kind_constants_are_the_core_segment_kinds():
    assert _constants(ScanPlanMsg, 'KIND_') == {k.name: int(k) for k in SegmentKind}


def test_message_surface_constants_are_the_core_surfaces():
    assert _constants(ScanRing, 'SURFACE_') == {s.upper(): k
                                                for k, s in enumerate(RING_SURFACES)}
    assert RING_SURFACES[:len(SURFACES)] == SURFACES
    for name in RING_SURFACES:
        assert surface_name(surface_code(name)) == name


def test_unknown_surfaces_are_refused():
    with pytest.raises(PlannerError, match='surface code'):
        surface_name(3)
    with pytest.raises(PlannerError, match='surface must be one of'):
        surface_code('top')


# ---------------------------------------------------------------- the plan decoder
@pytest.fixture(scope='module')
def planned():
    """A planned plan with what a message can carry: both walls, per-ring standoffs, yaw.

    Rings are viewed from three different standoffs (as the optimized method does) and the
    positioner turns between rings, so every field of the message differs from its default.
    """
    casing = paper_casing(with_features=True)
    scanner = paper_scanner()
    options = paper_options(4, surfaces='both')
    specs, _ = ring_specs(casing, scanner, options)
    aws = [(0.27, 0.30, 0.33)[k % 3] for k in range(len(specs))]
    plan = assemble_plan(casing, scanner, options, specs, [math.radians(6.0)] * len(specs),
                         method='paper', standoffs=aws)
    yaw = 0.25 * plan.ring_index.astype(float)
    return replace(plan, positioner_yaw=yaw, frame_id='workpiece')


def _typestore():
    """rosbags typestore of ROS 2 Jazzy plus casescan_msgs from its .msg files (as bags)."""
    from ament_index_python.packages import get_package_share_directory
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted((Path(get_package_share_directory('casescan_msgs')) / 'msg')
                       .glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'casescan_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def _via_rosbags(msg):
    """The rclpy message serialized to CDR and deserialized by rosbags."""
    from rclpy.serialization import serialize_message

    out = _typestore().deserialize_cdr(serialize_message(msg), 'casescan_msgs/msg/ScanPlan')
    assert type(out).__module__.startswith('rosbags')  # really not the rclpy class
    return out


def _assert_same_plan(got, want, exact_rings=True):
    for name in ('positions', 'quaternions', 'kinds', 'trigger', 'ring_index',
                 'positioner_yaw'):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert got.kinds.dtype == np.uint8 and got.trigger.dtype == bool
    for name in ('scan_length', 'rise_length', 'path_length', 'posture_count',
                 'estimated_duration', 'speed', 'adjust_time', 'method', 'frame_id'):
        assert getattr(got, name) == getattr(want, name), name
    assert got.transfer_length == pytest.approx(want.transfer_length, rel=1e-12)
    assert got.casing == want.casing and got.scanner == want.scanner
    assert len(got.rings) == len(want.rings)
    for a, b in zip(got.rings, want.rings):
        if exact_rings:
            # everything but the field model's bound, which no message carries
            assert replace(a, gamma_max=b.gamma_max) == b
        else:
            assert a == b


def test_plan_round_trip_rclpy_and_rosbags(planned):
    msg = plan_to_msg(planned)
    assert sorted({r.standoff for r in msg.rings}) == [0.27, 0.30, 0.33]
    from_rclpy = plan_from_msg(msg)
    from_bag = plan_from_msg(_via_rosbags(msg))
    _assert_same_plan(from_rclpy, planned)
    _assert_same_plan(from_bag, from_rclpy, exact_rings=False)
    # the decoded rings know their standoffs: path radius and height follow them exactly
    beta = planned.casing.cone_angle
    for ring in from_bag.rings:
        sign = 1.0 if ring.surface == 'outer' else -1.0
        assert ring.path_radius == pytest.approx(ring.radius + sign * ring.standoff
                                                 * math.cos(beta), abs=1e-12)
        assert ring.scanner_height == pytest.approx(ring.height - sign * ring.standoff
                                                    * math.sin(beta), abs=1e-12)


def test_mesh_casing_plan_round_trip(tmp_path):
    path = tmp_path / 'cone.stl'
    ConeCasing(0.3, 0.4, math.radians(10), 0.005).mesh(0.02).export(str(path))
    casing = casing_from_parameters(0, 0, 0, 0, mesh_file=str(path))
    plan = plan_scan(casing, paper_scanner(), PlanOptions(method='model', surfaces='outer'))
    msg = plan_to_msg(plan)
    for decoded in (plan_from_msg(msg), plan_from_msg(_via_rosbags(msg))):
        assert isinstance(decoded.casing, MeshCasing) and decoded.casing.path == str(path)
        assert decoded.casing.cone == plan.casing.cone
        np.testing.assert_array_equal(decoded.positions, plan.positions)


def test_hand_made_plan_without_casing_or_scanner():
    """Plans made by hand (tests, other tools) name no casing or scanner: None, not a guess."""
    msg = ScanPlanMsg()
    msg.header.frame_id = 'workpiece'
    msg.poses = [Pose(), Pose()]
    for p in msg.poses:
        p.orientation.w = 1.0
    msg.poses[1].position.x = 0.1
    msg.segment_kinds = [SegmentKind.APPROACH, SegmentKind.SCAN]
    msg.trigger = [False, True]
    msg.ring_index = [0, 0]
    msg.speed, msg.adjust_time = 0.04, 0.5
    for decoded in (plan_from_msg(msg), plan_from_msg(_via_rosbags(msg))):
        assert decoded.casing is None and decoded.scanner is None
        assert len(decoded) == 2 and decoded.positioner_yaw is None
        assert decoded.transfer_length == 0.0  # the approach is into pose 0
        again = plan_to_msg(decoded)
        assert again.casing.bottom_radius == 0.0 and again.scanner.standoff == 0.0
    assert len(plan_from_msg(ScanPlanMsg())) == 0


@pytest.mark.parametrize('change, words', [
    (lambda m: setattr(m, 'segment_kinds', [0]), 'segment_kinds has 1 entries for 2 poses'),
    (lambda m: setattr(m, 'trigger', [True]), 'trigger has 1 entries'),
    (lambda m: setattr(m, 'ring_index', [0, 0, 0]), 'ring_index has 3 entries'),
    (lambda m: setattr(m, 'positioner_yaw', [0.1]), 'positioner_yaw has 1 entries for 2 '
     'poses; it needs 2 or 0'),
    (lambda m: setattr(m, 'segment_kinds', [0, 7]), 'segment_kinds[1] = 7 is not a segment'),
    (lambda m: m.rings.append(ScanRing(surface=3, pose_count=1)), 'surface code'),
    (lambda m: m.rings.append(ScanRing(first_pose=1, pose_count=2)), 'rings[0] holds poses'),
    (lambda m: setattr(m.scanner, 'standoff', 0.5), 'scanner'),
])
def test_bad_plan_messages_are_refused_with_the_field(change, words):
    msg = ScanPlanMsg()
    msg.poses = [Pose(), Pose()]
    msg.segment_kinds = [0, 0]
    msg.trigger = [True, True]
    msg.ring_index = [0, 0]
    change(msg)
    with pytest.raises(PlannerError, match=re.escape(words)):
        plan_from_msg(msg)


# ---------------------------------------------------------------- identities
def test_plan_carries_the_cell_and_casing_identity(planned):
    from casescan_planner.core.cell import default_cell
    cell = default_cell().identity
    plan = replace(planned, cell=cell)
    msg = plan_to_msg(plan)
    assert (msg.cell_name, msg.cell_sha256) == (cell.name, cell.sha256)
    ident = plan.casing.identity
    assert (msg.casing.name, msg.casing.sha256, msg.casing.identity_source) == \
        (ident.name, ident.sha256, 'parameters')
    for decoded in (plan_from_msg(msg), plan_from_msg(_via_rosbags(msg))):
        assert decoded.cell == cell
        assert decoded.casing.identity == ident
    assert plan_from_msg(plan_to_msg(planned)).cell is None


def test_a_casing_that_is_not_the_plans_is_refused(planned):
    """Parameters that build another casing than the hash says: refused, naming both."""
    msg = plan_to_msg(planned)
    msg.casing.with_features = False            # the features are part of the identity
    with pytest.raises(PlannerError, match='these parameters build another casing') as info:
        plan_from_msg(msg)
    assert planned.casing.identity.short in str(info.value)
    msg.casing.sha256 = ''                      # no identity given (older bags): no check
    assert plan_from_msg(msg).casing.features == ()


def test_mesh_casing_travels_as_file_hash_and_transform(tmp_path):
    from casescan_planner.core import casing as casing_mod
    path = tmp_path / 'tilted.stl'
    mesh = ConeCasing(0.3, 0.4, math.radians(10), 0.005).mesh(0.02)
    T = np.eye(4)
    T[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)   # axis along -y
    T[:3, 3] = (0.1, 0.2, 0.3)
    mesh.apply_transform(T)
    mesh.apply_scale(1000.0)                                            # a file in mm
    mesh.export(str(path))
    casing = casing_from_parameters(0, 0, 0, 0, mesh_file=str(path))
    msg = plan_to_msg(plan_scan(casing, paper_scanner(),
                                PlanOptions(method='model', surfaces='outer')))
    M = np.array(msg.casing.mesh_transform).reshape(4, 4)
    np.testing.assert_allclose(M, casing.model.axis.matrix, atol=0.0)
    # the transform takes the file's points onto the workpiece mesh (mm -> m, axis -> z)
    file_pts = np.asarray(mesh.vertices[:50])
    back = file_pts @ M[:3, :3].T + M[:3, 3]
    ref = casing.wall_mesh
    d, _ = __import__('scipy.spatial', fromlist=['cKDTree']).cKDTree(ref.vertices).query(back)
    assert d.max() < 1e-6
    assert msg.casing.identity_source == 'mesh file' and len(msg.casing.sha256) == 64
    # decoded twice: the second time from the cache (same object)
    first = plan_from_msg(msg).casing
    assert plan_from_msg(msg).casing is first
    # a transform that is not this fit's: refused
    bad = plan_to_msg(plan_from_msg(msg))
    bad.casing.mesh_transform = list(np.eye(4).ravel())
    with pytest.raises(PlannerError, match='transform here differs'):
        plan_from_msg(bad)
    # the file changed since the plan was made: refused, naming the file
    ConeCasing(0.3, 0.45, math.radians(10), 0.005).mesh(0.02).export(str(path))
    with pytest.raises(PlannerError, match='changed since the plan was made') as info:
        plan_from_msg(msg)
    assert str(path) in str(info.value)
    assert casing_mod.MESH_CACHE_SIZE >= 1


def test_section_list_casing_travels_as_its_definition():
    from casescan_planner.core.sections import ProfileCasing
    src = Path(__file__).resolve().parents[1] / 'config' / 'casing_sections.yaml'
    casing = ProfileCasing.from_yaml(str(src))
    from casescan_planner.conversions import casing_from_msg, casing_to_msg
    msg = casing_to_msg(casing)
    assert msg.identity_source == 'section list' and msg.sections
    back = casing_from_msg(msg)
    assert isinstance(back, ProfileCasing) and back.identity == casing.identity
    np.testing.assert_array_equal(back.profile.vertices, casing.profile.vertices)
    msg.sections = msg.sections.replace('"flip":false', '"flip":true')
    with pytest.raises(PlannerError):
        casing_from_msg(msg)
    msg.sections = '{"name": "x"}'
    with pytest.raises(PlannerError, match='CasingGeometry.sections'):
        casing_from_msg(msg)


def test_plan_markers_hold_the_casing_solid():
    """The TRIANGLE_LIST marker is the casing's closed solid: its triangles' area and
    enclosed volume (divergence theorem, computed here) are the wall's, in the plan frame."""
    from visualization_msgs.msg import Marker

    from casescan_planner.conversions import plan_markers
    casing = ConeCasing(bottom_radius=0.3, height=0.2, cone_angle=math.radians(7.0),
                        wall_thickness=0.004)
    plan = plan_scan(casing, paper_scanner(), PlanOptions(method='model'))
    markers = plan_markers(plan).markers
    (solid,) = [m for m in markers if m.type == Marker.TRIANGLE_LIST]
    tri = np.array([(p.x, p.y, p.z) for p in solid.points]).reshape(-1, 3, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                axis=1).sum()
    volume = np.einsum('ij,ij->i', tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0
    r0, r1 = casing.outer_radius(0.0), casing.outer_radius(casing.height)
    t = casing.wall_thickness / math.cos(casing.cone_angle)        # radial wall
    slant = casing.height / math.cos(casing.cone_angle)
    # two conical walls + two annular ends; the walls are polygons of 4 cm sides (-0.3 %)
    expected_area = (math.pi * (r0 + r1) * slant + math.pi * (r0 + r1 - 2 * t) * slant
                     + math.pi * (r0 ** 2 - (r0 - t) ** 2) + math.pi * (r1 ** 2 - (r1 - t) ** 2))
    frustum = lambda a, b: math.pi * casing.height * (a * a + a * b + b * b) / 3.0  # noqa: E731
    expected_volume = frustum(r0, r1) - frustum(r0 - t, r1 - t)
    assert area == pytest.approx(expected_area, rel=1e-2)
    assert volume == pytest.approx(expected_volume, rel=1e-2)
    assert solid.header.frame_id == markers[1].header.frame_id
