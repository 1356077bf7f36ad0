"""Wall profiles, section lists and the solid of revolution (casescan_planner.core.profile,
core.sections, core.identity).

Oracles: corner coordinates computed here in closed form from the section parameters, the
volume of a faceted solid of revolution (Pappus times the n-gon area factor), and the
hash of the file's bytes computed with hashlib.
"""
import hashlib
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from casescan_planner.core.casing import ConeCasing, paper_casing
from casescan_planner.core.profile import WallProfile, cone_profile
from casescan_planner.core.sections import ProfileCasing, validate_definition
from casescan_planner.core.testparts import DEFINITIONS
from casescan_planner.errors import CasingError

EXAMPLE = Path(__file__).resolve().parents[1] / 'config' / 'casing_sections.yaml'
T10 = math.tan(math.radians(10.0))
C10 = math.cos(math.radians(10.0))


def flanged_corners():
    """Corners of the flanged two-section casing, from its parameters (closed form)."""
    t, r0, r_top = 0.005, 0.40, 0.40 + 0.30 * T10
    # inner cone r = r0 - t / cos(b) + z tan(b) meets the inner cylinder r = r_top - t
    z_m = (r_top - t - (r0 - t / C10)) / T10
    return np.array([
        (r0 - t / C10, 0.0), (0.45, 0.0), (0.45, 0.012), (r0 + 0.012 * T10, 0.012),
        (r_top, 0.30), (r_top, 0.538), (0.50, 0.538), (0.50, 0.55), (r_top - t, 0.55),
        (r_top - t, z_m)])


@pytest.fixture(scope='module')
def flanged():
    return ProfileCasing.from_definition(DEFINITIONS['flanged_two_section'])


def test_flanged_profile_corners_kinds_and_walls(flanged):
    prof = flanged.profile
    assert np.allclose(prof.vertices, flanged_corners(), atol=1e-12)
    kinds = [(s.kind, s.wall) for s in prof.segments]
    assert kinds == [('face', 'face'), ('cylinder', 'outer'), ('face', 'face'),
                     ('cone', 'outer'), ('cylinder', 'outer'), ('face', 'face'),
                     ('cylinder', 'outer'), ('face', 'face'), ('cylinder', 'inner'),
                     ('cone', 'inner')]
    assert [s.face_normal for s in prof.segments if s.kind == 'face'] == [-1, 1, -1, 1]
    cone = prof.segments[3]
    assert cone.beta == pytest.approx(math.radians(10.0), abs=1e-12)
    assert cone.normal == pytest.approx((C10, -math.sin(math.radians(10.0))), abs=1e-12)
    assert cone.length == pytest.approx(0.288 / C10, abs=1e-12)
    assert cone.area == pytest.approx(math.pi * (cone.bottom[0] + cone.top[0]) * cone.length)
    inner = prof.segments[9]
    assert inner.normal[0] < 0 and inner.beta == pytest.approx(cone.beta, abs=1e-12)
    assert prof.height == pytest.approx(0.55)
    assert prof.outer_radius(0.006) == pytest.approx(0.45)
    assert prof.outer_radius(0.2) == pytest.approx(0.40 + 0.2 * T10)
    assert prof.inner_radius(0.2) == pytest.approx(0.40 - 0.005 / C10 + 0.2 * T10)


def test_flanged_sections_as_a_user_names_them(flanged):
    secs = flanged.sections
    assert [(s.name, s.kind) for s in secs] == [
        ('bottom flange', 'flange'), ('cone', 'cone'), ('cylinder', 'cylinder'),
        ('top flange', 'flange')]
    cone, cyl = flanged.profile.section('cone'), flanged.profile.section('cylinder')
    assert cone.thickness == pytest.approx(0.005, abs=1e-12)
    assert cyl.thickness == pytest.approx(0.005, abs=1e-12)
    bottom = flanged.profile.section('bottom flange')
    # the flange owns its rim and both faces (the bottom end face is its sealing face)
    assert sorted(flanged.profile.segments[i].kind for i in bottom.segments) == \
        ['cylinder', 'face', 'face']
    # every segment is in exactly one section
    owned = sorted(i for s in secs for i in s.segments)
    assert owned == list(range(len(flanged.profile.segments)))
    with pytest.raises(CasingError, match='no section .* sections: bottom flange'):
        flanged.profile.section('middle')


def test_solid_of_revolution_is_watertight_with_the_pappus_volume(flanged):
    mesh = flanged.mesh(0.01)
    assert mesh.is_watertight and mesh.is_winding_consistent
    v = flanged_corners()
    r, z = v[:, 0], v[:, 1]
    r1, z1 = np.roll(r, -1), np.roll(z, -1)
    pappus = 2 * math.pi * np.sum((r + r1) * (r * z1 - r1 * z)) / 6
    nt = int(math.ceil(2 * math.pi * 0.50 / 0.01))
    faceted = pappus * nt * math.sin(2 * math.pi / nt) / (2 * math.pi)
    assert mesh.volume == pytest.approx(faceted, rel=1e-9)      # > 0: normals out
    # every corner of the section is a ring of the mesh
    rz = np.column_stack([np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 1]),
                          mesh.vertices[:, 2]])
    for corner in v:
        assert np.min(np.hypot(*(rz - corner).T)) < 1e-12


def test_example_file_is_the_flanged_test_part():
    from_file = ProfileCasing.from_yaml(str(EXAMPLE))
    from_code = ProfileCasing.from_definition(DEFINITIONS['flanged_two_section'])
    assert from_file.identity.sha256 == from_code.identity.sha256
    assert from_file.name == 'flanged two-section casing'


def test_units_mm_and_flip_and_narrowing():
    d = yaml.safe_load(EXAMPLE.read_text())
    mm = dict(d, units='mm', wall_thickness=5.0,
              sections=[dict(d['sections'][0], height=300.0, outer_radius=400.0),
                        dict(d['sections'][1], height=250.0)],
              flanges=[dict(f, thickness=12.0, outer_radius=f['outer_radius'] * 1000)
                       for f in d['flanges']])
    assert np.allclose(ProfileCasing.from_definition(mm).profile.vertices, flanged_corners(),
                       atol=1e-12)
    flipped = ProfileCasing.from_definition(dict(d, flip=True)).profile
    mirrored = flanged_corners() * [1, -1] + [0, 0.55]
    assert sorted(map(tuple, np.round(flipped.vertices, 12))) == \
        sorted(map(tuple, np.round(mirrored, 12)))
    assert flipped.section('cone').kind == 'cone'
    cone_seg = flipped.segments[flipped.section('cone').main]
    assert cone_seg.beta == pytest.approx(-math.radians(10.0), abs=1e-12)
    narrow = ProfileCasing.from_definition(DEFINITIONS['narrowing']).profile
    main = narrow.segments[narrow.section('cone').main]
    assert main.beta == pytest.approx(math.atan(-0.10 / 0.45), abs=1e-12)
    assert [s.kind for s in narrow.sections] == ['flange', 'cone', 'flange']
    assert narrow.section('top inner flange').z_range == pytest.approx((0.44, 0.45))


BASE = {'name': 'x', 'wall_thickness': 0.004,
        'sections': [{'kind': 'cone', 'height': 0.3, 'outer_radius': [0.3, 0.35]}]}


@pytest.mark.parametrize('change, words', [
    ({'name': ''}, r'casing\.name must be a non-empty string'),
    ({'units': 'cm'}, r"casing\.units must be 'm' or 'mm'"),
    ({'colour': 'red'}, r'unknown key\(s\) colour; allowed: name'),
    ({'sections': []}, r'casing\.sections must be a non-empty list'),
    ({'sections': [{'kind': 'cone', 'height': -0.3, 'outer_radius': [0.3, 0.35]}]},
     r'sections\[0\]\.height must be > 0'),
    ({'sections': [{'kind': 'tube', 'height': 0.3, 'outer_radius': 0.3}]},
     r"sections\[0\]\.kind must be 'cone' or 'cylinder'"),
    ({'sections': [{'kind': 'cylinder', 'height': 0.3, 'outer_radius': 0.3,
                    'half_angle_deg': 5}]}, r'sections\[0\]\.half_angle_deg is for cones'),
    ({'sections': [{'kind': 'cone', 'height': 0.3}]},
     r'sections\[0\]\.outer_radius is required'),
    ({'sections': [{'kind': 'cone', 'height': 0.3, 'outer_radius': 0.3}]},
     r'sections\[0\]: a cone needs outer_radius'),
    ({'sections': [{'kind': 'cone', 'height': 0.3, 'outer_radius': [0.3, 'wide']}]},
     r'sections\[0\]\.outer_radius\[1\] must be a number'),
    ({'sections': [{'kind': 'cone', 'height': 300, 'outer_radius': [0.3, 0.35]}]},
     r'sections\[0\]\.height = 300 is beyond 20 m \(check units'),
    ({'wall_thickness': 0.4}, r'reaches the axis'),
    ({'flanges': [{'at': 'bottom', 'thickness': 0.01, 'outer_radius': 0.2}]},
     r'flanges\[0\]\.outer_radius 0\.2000 m must be larger than the wall'),
    ({'flanges': [{'at': 'side', 'thickness': 0.01, 'outer_radius': 0.4}]},
     r"flanges\[0\]\.at must be 'bottom', 'top'"),
    ({'flanges': [{'at': 'top', 'thickness': 0.01, 'outer_radius': 0.4,
                   'inner_radius': 0.2}]}, r'flanges\[0\]: give outer_radius .* exactly one'),
    ({'flanges': [{'at': 0.35, 'thickness': 0.01, 'outer_radius': 0.4}]},
     r'flanges\[0\]: z 0\.3500-0\.3600 m lies outside the part'),
])
def test_section_list_errors_name_the_field(change, words):
    with pytest.raises(CasingError, match=words):
        ProfileCasing.from_definition(dict(BASE, **change))


def test_flange_across_a_bend_and_too_sharp_a_bend_are_refused():
    two = dict(BASE, sections=BASE['sections'] + [{'kind': 'cylinder', 'height': 0.1}])
    with pytest.raises(CasingError, match=r'flanges\[0\]: .* spans a bend'):
        ProfileCasing.from_definition(dict(two, flanges=[
            {'at': 0.29, 'thickness': 0.02, 'outer_radius': 0.5}]))
    # a 5 mm cone flaring at 63 deg above a cylinder, 50 mm wall: the inner walls would
    # meet 31 mm above the bend, beyond the top of the part
    sharp = dict(BASE, wall_thickness=0.05, sections=[
        {'kind': 'cylinder', 'height': 0.2, 'outer_radius': 0.3},
        {'kind': 'cone', 'height': 0.005, 'outer_radius': [0.30, 0.31]}])
    with pytest.raises(CasingError, match=r'sections\[0\]/\[1\].*too sharp'):
        ProfileCasing.from_definition(sharp)


def test_single_cone_view_of_a_section_list():
    cone20 = ProfileCasing.from_definition(DEFINITIONS['cone_20deg'])
    assert cone20.cone.bottom_radius == pytest.approx(0.18, abs=1e-12)
    assert cone20.cone.cone_angle == pytest.approx(math.radians(20.0), abs=1e-12)
    assert cone20.cone.wall_thickness == pytest.approx(0.004, abs=1e-12)
    assert cone20.fit.outer_rms < 1e-12
    flanged = ProfileCasing.from_definition(DEFINITIONS['flanged_two_section'])
    assert flanged.fit.outer_rms > 0.005                 # one cone is a poor model of it
    with pytest.raises(CasingError, match="'cone narrowing upward': the casing narrows"):
        ProfileCasing.from_definition(DEFINITIONS['narrowing']).cone


def test_definition_is_canonical_si():
    d = validate_definition(DEFINITIONS['flanged_two_section'])
    assert d['sections'][1] == {'name': 'cylinder', 'kind': 'cylinder', 'z': [0.30, 0.55],
                                'outer_radius': [0.40 + 0.30 * T10] * 2,
                                'wall_thickness': 0.005}
    assert d['flanges'][1]['z'] == pytest.approx([0.538, 0.55])


def test_identity_hashes_content():
    a = ProfileCasing.from_definition(DEFINITIONS['flanged_two_section']).identity
    b = ProfileCasing.from_definition(DEFINITIONS['cone_20deg']).identity
    assert a.sha256 != b.sha256 and len(a.sha256) == 64 and a.short == a.sha256[:12]
    assert str(a).startswith('flanged two-section casing (section list sha256:')
    p1, p2 = paper_casing(), paper_casing()
    assert p1.identity.sha256 == p2.identity.sha256
    assert paper_casing(False).identity.sha256 != p1.identity.sha256
    assert '40 features' in p1.identity.name


def test_identity_of_a_mesh_file_is_the_hash_of_its_bytes(tmp_path):
    from casescan_planner.core.casing import MeshCasing

    path = tmp_path / 'cone.stl'
    ConeCasing(0.3, 0.3, math.radians(8.0), 0.005).mesh(0.02).export(str(path))
    mc = MeshCasing.from_file(str(path))
    assert mc.identity.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert mc.identity.name == 'cone' and mc.identity.source == 'mesh file'


def test_cone_casing_has_the_profile_interface():
    paper = paper_casing()
    prof = paper.profile
    assert [(s.kind, s.wall) for s in prof.segments] == [
        ('face', 'face'), ('cone', 'outer'), ('face', 'face'), ('cone', 'inner')]
    z = np.linspace(0.0, 0.6, 7)
    assert np.allclose(prof.outer_radius(z), paper.outer_radius(z), atol=1e-15)
    assert np.allclose(prof.inner_radius(z), paper.inner_radius(z), atol=1e-15)
    assert prof.section('section 1').thickness == pytest.approx(0.004, abs=1e-15)
    assert [s.name for s in paper.sections] == ['bottom end face', 'section 1',
                                                'top end face']
    assert prof.segments[1].beta == pytest.approx(math.atan(1 / 8), abs=1e-15)


def test_degenerate_polygons_are_refused():
    with pytest.raises(CasingError, match='at least 3'):
        WallProfile.from_polygon([(0.1, 0.0), (0.2, 0.0)])
    with pytest.raises(CasingError, match='at least 3'):
        WallProfile.from_polygon([(0.1, 0.0), (0.2, 0.0), (0.3, 0.0)])
    with pytest.raises(CasingError, match='no area'):       # a symmetric bow tie
        WallProfile.from_polygon([(0.1, 0.0), (0.2, 0.1), (0.2, 0.0), (0.1, 0.1)])
    with pytest.raises(CasingError, match='cross'):
        WallProfile.from_polygon([(0.1, 0.0), (0.3, 0.1), (0.3, 0.0), (0.1, 0.2)])
    with pytest.raises(CasingError, match='reaches the axis'):
        WallProfile.from_polygon([(0.0, 0.0), (0.2, 0.0), (0.2, 0.1), (0.0, 0.1)])
    with pytest.raises(CasingError, match='reaches the axis'):
        cone_profile(0.01, 0.1, 0.0, 0.02)
