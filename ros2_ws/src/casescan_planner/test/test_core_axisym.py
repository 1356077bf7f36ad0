"""Axisymmetric casings from meshes (casescan_planner.core.axisym, MeshCasing, wallthickness).

Oracles: the generated test parts' parameters (their section lists and placements in the
file), the parametric design-thickness map of ConeCasing for a milled mesh, and plain
trimesh geometry for the bad inputs.
"""
import math

import numpy as np
import pytest
import trimesh

from casescan_planner.core.axisym import FitOptions, detect_units, fit_axisymmetric
from casescan_planner.core.casing import ConeCasing, MeshCasing, casing_summary, \
    paper_casing
from casescan_planner.core.testparts import PART_NAMES, generated_part, main, \
    write_test_parts
from casescan_planner.core.transforms import matrix_from_rpy
from casescan_planner.core.wallthickness import MeshThickness, section_thickness
from casescan_planner.errors import CasingError, MeshError

#: Stated tolerances of the fit on generated STL parts (float32 vertices).
AXIS_ANGLE_TOL = 1e-6      # rad
AXIS_OFFSET_TOL = 2e-6     # m
PROFILE_TOL = 5e-6         # m, every corner of the section
SPACING = 0.01

KINDS = {
    'flanged_two_section': 'fcfcc' 'fcfcc',
    'tilted': 'fcfcc' 'fcfcc',
    'shallow_cone': 'fcfc',
    'cone_20deg': 'fcfc',
    'narrowing': 'fcfc' 'fcfc',
}


@pytest.fixture(scope='module')
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp('parts')
    paths = write_test_parts(str(out), spacing=SPACING)
    return {k: (generated_part(k), MeshCasing.from_file(p)) for k, p in paths.items()}


@pytest.mark.parametrize('key', PART_NAMES)
def test_generated_part_axis_profile_and_kinds(fitted, key):
    part, mc = fitted[key]
    axis = mc.model.axis
    scale = 0.001 if part.units == 'mm' else 1.0
    angle = math.acos(min(1.0, float(axis.direction @ part.axis)))
    assert angle <= AXIS_ANGLE_TOL
    assert np.linalg.norm(axis.origin * scale - part.bottom_centre) <= AXIS_OFFSET_TOL
    true = part.casing.profile
    assert mc.profile.vertices.shape == true.vertices.shape
    assert np.abs(mc.profile.vertices - true.vertices).max() <= PROFILE_TOL
    assert ''.join(s.kind[0] for s in mc.profile.segments) == KINDS[key]
    assert [s.wall for s in mc.profile.segments] == [s.wall for s in true.segments]
    for seg, ref in zip(mc.profile.segments, true.segments):
        if seg.kind != 'face':
            assert seg.beta == pytest.approx(ref.beta, abs=1e-5)
    # residuals are reported per segment and section; plain parts sit on their profile
    assert len(mc.model.segment_residuals) == len(mc.profile.segments)
    assert set(mc.model.section_residuals) == {s.name for s in mc.sections}
    # faceting: chords of SPACING at r <= 0.6 m sag by less than 0.05 mm
    assert mc.model.asymmetry.max_abs < 5e-5
    report = '\n'.join(mc.model.report())
    assert 'axis (file frame)' in report and 'RMS' in report


def test_tilted_part_reports_axis_and_transform(fitted):
    part, mc = fitted['tilted']
    axis = mc.model.axis
    assert mc.model.units.units == 'mm' and 'millimetres' in mc.model.units.reason
    assert not axis.kept_file_frame
    assert axis.tilt == pytest.approx(math.acos(part.axis[2]), abs=1e-6)
    # the matrix maps the file's bottom centre (mm) to the origin and the axis to +z
    M = axis.matrix
    origin_mm = part.bottom_centre * 1000.0
    assert np.allclose(M[:3, :3] @ origin_mm + M[:3, 3], 0.0, atol=1e-6)
    assert np.allclose(M[:3, :3] @ part.axis / 0.001, [0, 0, 1], atol=1e-6)
    assert any('workpiece frame' in n for n in mc.notes)
    assert any('millimetres' in n for n in mc.notes)
    # the casing's mesh is in the workpiece frame: bottom at z = 0, around the z axis
    v = mc.mesh().vertices
    assert v[:, 2].min() == pytest.approx(0.0, abs=1e-6)
    assert np.hypot(v[:, 0], v[:, 1]).max() == pytest.approx(0.50, abs=1e-5)


def test_flanged_casing_is_no_longer_one_cone(fitted):
    """Issue 14: one cone with ~1 cm RMS and no warning, a 7.6 mm wall for a 5 mm one."""
    _, mc = fitted['flanged_two_section']
    assert [s.name for s in mc.sections] == ['bottom flange', 'section 1', 'section 2',
                                             'top flange']
    tool = MeshThickness(mc.mesh())
    for name in ('section 1', 'section 2'):
        sec = mc.profile.section(name)
        assert sec.thickness == pytest.approx(0.005, abs=1e-6)
        stats = section_thickness(tool, mc.profile, sec)
        assert stats.missed == 0
        assert abs(stats.median - 0.005) <= 1e-4 and abs(stats.p05 - 0.005) <= 1e-4 \
            and abs(stats.p95 - 0.005) <= 1e-4
    # the single-cone view is still there for the phase-1 planner, and says how bad it is
    assert mc.fit.outer_rms > 0.005
    assert any('one cone fits this casing' in n for n in mc.notes)
    assert 'sections (bottom flange, section 1' in casing_summary(mc)


def test_flange_thickness_on_the_mesh_matches_the_profile(fitted):
    _, mc = fitted['flanged_two_section']
    tool = MeshThickness(mc.mesh())
    top = mc.profile.section('top flange')
    stats = section_thickness(tool, mc.profile, top)
    # radially from the rim (R 0.50 m) to the bore of the cylinder behind it
    bore = 0.40 + 0.30 * math.tan(math.radians(10.0)) - 0.005
    assert stats.median == pytest.approx(0.50 - bore, abs=1e-4)
    assert top.thickness == pytest.approx(0.50 - bore, abs=1e-6)


def test_narrowing_part_has_a_profile_but_no_single_cone(fitted):
    part, mc = fitted['narrowing']
    main_seg = mc.profile.segments[mc.profile.section('section 1').main]
    assert main_seg.beta == pytest.approx(math.atan(-0.10 / 0.45), abs=1e-6)
    assert mc.cone_view is None
    with pytest.raises(CasingError, match="narrows upward.*up='widening'"):
        mc.cone
    assert 'no single cone' in casing_summary(mc)


def test_bottom_rules(tmp_path):
    part = generated_part('narrowing')
    mesh = part.mesh(0.02)
    flipped = MeshCasing.from_mesh(mesh, up='widening')
    assert flipped.cone_angle > 0.0                       # the narrow end is now the bottom
    assert flipped.bottom_radius < flipped.cone.top_radius
    assert 'narrow end' in flipped.model.axis.bottom_rule
    side = mesh.copy()
    side.apply_transform(np.block([[matrix_from_rpy(math.pi / 2, 0.0, 0.0), np.zeros((3, 1))],
                                   [np.zeros((1, 3)), np.ones((1, 1))]]))
    lying = MeshCasing.from_mesh(side)                    # axis in the file's xy plane
    assert 'narrow end' in lying.model.axis.bottom_rule
    assert lying.cone_view is not None and lying.cone_angle > 0.0
    along = MeshCasing.from_mesh(mesh, up=(0.0, 0.0, -1.0))
    assert along.cone_angle > 0.0
    with pytest.raises(MeshError, match='up must be'):
        MeshCasing.from_mesh(mesh, up='sideways')


def test_milled_mesh_keeps_its_nominal_profile_and_design_thickness():
    """Pockets on 87 % of the circumference, bosses: the nominal wall is the ribs' level."""
    paper = paper_casing(True)
    mc = MeshCasing.from_mesh(paper.mesh(0.005))
    assert np.allclose(mc.profile.vertices, paper.profile.vertices, atol=1e-9)
    assert mc.model.axis.kept_file_frame
    # design thickness on the mesh = the parametric thickness map, more than a mesh cell
    # (5 mm) from feature edges (the mesh rounds the bosses' outlines to its grid)
    th, z = np.meshgrid(np.linspace(-math.pi, math.pi, 97)[:-1], np.linspace(0.02, 0.58, 29))
    th, z = th.ravel(), z.ravel()
    want = paper.design_thickness(th, z)
    edge = np.zeros(th.shape, dtype=bool)
    for d in (-0.006, 0.0, 0.006):
        for dz in (-0.006, 0.0, 0.006):
            edge |= paper.design_thickness(th + d / 0.45, z + dz) != want
    got = mc.design_thickness(th, z)
    assert np.abs(got[~edge] - want[~edge]).max() < 1e-5
    assert len(np.unique(np.round(want[~edge], 6))) == 3        # 2, 4 and 8 mm all seen


def test_box_sphere_solid_and_open_meshes_are_refused():
    with pytest.raises(MeshError, match=r'not axisymmetric.*\d+\.\d+ mm RMS = \d+\.\d+ % of'):
        fit_axisymmetric(trimesh.creation.box((0.5, 0.4, 0.3)))
    with pytest.raises(MeshError, match='no axis found'):
        fit_axisymmetric(trimesh.creation.icosphere(4, 0.3))
    with pytest.raises(MeshError, match='reaches the axis.*give an inner profile'):
        fit_axisymmetric(trimesh.creation.cylinder(0.3, 0.5, sections=128))
    cone = ConeCasing(0.3, 0.3, 0.1, 0.004).mesh(0.02)
    open_mesh = trimesh.Trimesh(cone.vertices, cone.faces[: len(cone.faces) // 2])
    with pytest.raises(MeshError, match='not watertight.*close its holes'):
        fit_axisymmetric(open_mesh)
    # a square tube is hollow and watertight, but not a surface of revolution
    outer = trimesh.creation.box((0.6, 0.6, 0.4))
    tube = trimesh.Trimesh(np.vstack([outer.vertices, outer.vertices * [0.9, 0.9, 1.2]]),
                           np.vstack([outer.faces, outer.faces[:, ::-1] + 8]))
    with pytest.raises(MeshError, match='not axisymmetric'):
        fit_axisymmetric(tube)


@pytest.mark.parametrize('extent, units, result', [
    (0.55, 'auto', 'm'), (1080.0, 'auto', 'mm'), (20.0, 'auto', 'm'), (50.0, 'auto', 'mm'),
    (35.0, 'auto', 'unknown units'), (0.005, 'auto', 'unknown units'),
    (9e4, 'auto', 'unknown units'), (1080.0, 'm', 'check the units'),
    (10.0, 'mm', 'check the units'), (35.0, 'in', "units must be 'auto', 'm' or 'mm'")])
def test_units(extent, units, result):
    if result in ('m', 'mm'):
        choice = detect_units(extent, units)
        assert choice.units == result and f'{extent:g}' in choice.reason
    else:
        with pytest.raises(MeshError, match=result):
            detect_units(extent, units)


def test_unknown_units_mesh_is_refused():
    mesh = ConeCasing(0.3, 0.3, 0.1, 0.004).mesh(0.02)
    mesh.apply_scale(60.0)                                   # 36 file units: m or mm?
    with pytest.raises(MeshError, match="unknown units.*pass the units \\('m' or 'mm'\\)"):
        MeshCasing.from_mesh(mesh)
    assert MeshCasing.from_mesh(mesh, units='mm').notes         # said explicitly: works


def test_fit_options_are_used():
    mesh = ConeCasing(0.3, 0.3, 0.1, 0.004).mesh(0.02)
    with pytest.raises(MeshError, match='more than 0.0 %'):
        fit_axisymmetric(mesh, options=FitOptions(max_asymmetry=0.0))
    fit = fit_axisymmetric(mesh, options=FitOptions(grid=0.0004))
    assert fit.grid == 0.0004


def test_cli_writes_parts(tmp_path, capsys):
    assert main([str(tmp_path), 'cone_20deg', '--spacing', '0.02', '--format', 'ply']) == 0
    assert (tmp_path / 'cone_20deg.ply').exists() and (tmp_path / 'cone_20deg.yaml').exists()
    assert 'cone_20deg' in capsys.readouterr().out
    assert main([str(tmp_path), 'nope']) == 2
    assert 'unknown test part' in capsys.readouterr().err
