"""Unit tests of casescan_planner.core.casing and core.scanner."""
import math

import numpy as np
import pytest
import trimesh

from casescan_planner.core.casing import (ConeCasing, Feature, MeshCasing,
                                          casing_from_parameters, paper_casing)
from casescan_planner.core.scanner import ScannerModel, paper_scanner
from casescan_planner.errors import CasingError, MeshError, ScannerError

BETA = math.atan(1.0 / 8.0)


@pytest.fixture(scope='module')
def paper():
    return paper_casing()


@pytest.fixture(scope='module')
def paper_mesh(paper):
    return paper.mesh()


def test_paper_casing_numbers(paper):
    assert paper.bottom_radius == 0.425 and paper.height == 0.60
    assert math.isclose(math.tan(paper.cone_angle), 0.125)
    assert math.isclose(math.degrees(paper.cone_angle), 7.125, abs_tol=1e-3)
    assert np.isclose(paper.outer_radius(0.6), 0.425 + 0.6 / 8)
    assert np.isclose(paper.outer_radius(0.0) - paper.inner_radius(0.0),
                      0.004 / math.cos(BETA))
    assert len(paper.features) == 40
    assert paper_casing(False).features == ()


def test_design_thickness_features(paper):
    # Rib (theta = 0 is a longitudinal rib centre), pocket (15 deg), boss (0, H/3), lands.
    assert np.isclose(paper.design_thickness(0.0, 0.5), 0.004)
    assert np.isclose(paper.design_thickness(math.radians(15), 0.1), 0.002)
    assert np.isclose(paper.design_thickness(0.0, 0.2), 0.008)
    assert np.isclose(paper.design_thickness(math.radians(15), 0.01), 0.004)
    assert np.isclose(paper.design_thickness(math.radians(15), 0.2), 0.004)
    th = np.linspace(-math.pi, math.pi, 1000)
    t = paper.design_thickness(th, np.full_like(th, 0.1))
    assert t.shape == th.shape
    assert set(np.round(np.unique(t), 6)) == {0.002, 0.004}
    # Vectorised broadcasting (2-D).
    grid = paper.design_thickness(th[:, None], np.linspace(0, 0.6, 7)[None, :])
    assert grid.shape == (1000, 7)
    assert np.all(paper_casing(False).design_thickness(th, 0.3) == 0.004)


def test_bosses_win_over_pockets_inside_their_circle(paper):
    """Every point of a boss's round outline is boss thickness, also where a pocket lies
    under it (the paper layout: 50 mm bosses on 30 mm ribs reach into the pockets)."""
    rng = np.random.default_rng(3)
    tan_b = math.tan(paper.cone_angle)
    bosses = [f for f in paper.features if f.kind == 'boss']
    pockets = [f for f in paper.features if f.kind == 'pocket']
    assert len(bosses) == 4
    in_pocket = 0
    for boss in bosses:
        rho = 0.5 * boss.width * np.sqrt(rng.uniform(0, 0.98, 2000))  # inside the circle
        phi = rng.uniform(0, 2 * math.pi, 2000)
        z = boss.z_center + rho * np.sin(phi)
        theta = boss.theta_center + rho * np.cos(phi) / (paper.bottom_radius + z * tan_b)
        np.testing.assert_allclose(paper.design_thickness(theta, z), boss.thickness)
        for pk in pockets:   # written out here: arc at the pocket's centre radius
            r_c = paper.bottom_radius + pk.z_center * tan_b
            arc = np.angle(np.exp(1j * (theta - pk.theta_center))) * r_c
            in_pocket += int(np.sum((np.abs(arc) <= 0.5 * pk.width)
                                    & (np.abs(z - pk.z_center) <= 0.5 * pk.height)))
    assert in_pocket > 100   # the overlap exists: the rule is exercised


def test_pocket_side_edges_are_the_mesh_grid_lines(paper, paper_mesh):
    """Pocket side edges lie at the azimuths of feature_edges() at every height (issue 8).

    The mesh puts its grid lines there; a design edge elsewhere left sloped mesh faces
    1-2 mm off the design next to every longitudinal rib.
    """
    th_e, _ = paper.feature_edges()
    for feat in paper.features:
        if feat.kind != 'pocket':
            continue
        half = 0.5 * feat.width / float(paper.outer_radius(feat.z_center))
        assert np.min(np.abs(th_e - (feat.theta_center + half))) < 1e-9
        z = feat.z_center + np.linspace(-0.45, 0.45, 7) * feat.height
        for sign in (-1.0, 1.0):
            edge = feat.theta_center + sign * half
            inside = paper.design_thickness(edge - sign * 1e-5, z)
            outside = paper.design_thickness(edge + sign * 1e-5, z)
            assert np.allclose(inside, feat.thickness) and np.allclose(outside, 0.004)
    # the mesh has vertices on the edge azimuth itself at both the pocket and the rib
    # radius (the design's levels just either side) at every height of the pocket: the
    # step is a radial wall, no sloped faces
    v = np.asarray(paper_mesh.vertices)
    th_v = np.arctan2(v[:, 1], v[:, 0])
    r_v = np.hypot(v[:, 0], v[:, 1])
    cb = math.cos(paper.cone_angle)
    for feat in paper.features:
        if feat.kind != 'pocket':
            continue
        half = 0.5 * feat.width / float(paper.outer_radius(feat.z_center))
        for sign in (-1.0, 1.0):
            edge = feat.theta_center + sign * half
            col = np.abs(np.mod(th_v - edge + math.pi, 2 * math.pi) - math.pi) < 1e-9
            zs = np.unique(v[col, 2])
            zs = zs[np.abs(zs - feat.z_center) < 0.5 * feat.height]
            t_in = paper.design_thickness(edge - sign * 1e-6, zs)
            t_out = paper.design_thickness(edge + sign * 1e-6, zs)
            step = t_in != t_out
            assert step.sum() >= 2
            for z, a, b in zip(zs[step], t_in[step], t_out[step]):
                r_here = r_v[col & (v[:, 2] == z)]
                r_in = float(paper.inner_radius(z))
                for t in (a, b):
                    assert np.min(np.abs(r_here - (r_in + t / cb))) < 1e-9


def test_mesh_watertight_light_and_featured(paper, paper_mesh):
    m = paper_mesh
    assert m.is_watertight and m.is_winding_consistent
    assert len(m.faces) < 400_000
    assert m.volume > 0
    plain = paper_casing(False).mesh()
    assert plain.is_watertight
    # Analytic volume of the plain wall: frustum(outer) - frustum(inner).
    h = 0.6
    ro0, ro1 = 0.425, 0.425 + h / 8
    d = 0.004 / math.cos(BETA)
    ri0, ri1 = ro0 - d, ro1 - d

    def frustum(a, b):
        return math.pi * h / 3 * (a * a + a * b + b * b)
    expected = frustum(ro0, ro1) - frustum(ri0, ri1)
    assert plain.volume == pytest.approx(expected, rel=2e-3)
    # Pockets remove material, the featured mesh is lighter but not by more than half.
    assert 0.5 * plain.volume < m.volume < plain.volume
    # A point in a pocket region 3 mm outside the inner wall is outside the solid; on a rib
    # it is inside.
    z = 0.1
    for theta, zz, expected in ((math.radians(15.3), z, False), (0.013, 0.5, True)):
        rr = float(paper.inner_radius(zz)) + 0.003
        pt = np.array([[rr * math.cos(theta), rr * math.sin(theta), zz]])
        assert bool(m.contains(pt)[0]) is expected


def test_sample_surface(paper):
    s = paper.sample_surface('outer', 0.002)
    n = len(s)
    area = math.pi * (0.425 + 0.5) * paper.slant_height
    assert n == pytest.approx(area / 0.002 ** 2, rel=0.02)
    assert s.points.shape == (n, 3) and s.normals.shape == (n, 3)
    assert np.allclose(np.linalg.norm(s.normals, axis=1), 1.0)
    r = np.hypot(s.points[:, 0], s.points[:, 1])
    # Outer normals point away from the axis and down (out of the material).
    radial = (s.normals[:, 0] * s.points[:, 0] + s.normals[:, 1] * s.points[:, 1]) / r
    assert np.all(radial > 0.99) and np.all(s.normals[:, 2] < 0)
    # Points lie on the real outer surface: inner radius + thickness / cos(beta).
    t = paper.design_thickness(s.theta, s.z)
    assert np.allclose(r, paper.inner_radius(s.z) + t / math.cos(BETA))
    assert np.allclose(np.arctan2(s.points[:, 1], s.points[:, 0]), s.theta)
    si = paper.sample_surface('inner', 0.002)
    ri = np.hypot(si.points[:, 0], si.points[:, 1])
    assert np.allclose(ri, paper.inner_radius(si.z))
    radial_i = (si.normals[:, 0] * si.points[:, 0] + si.normals[:, 1] * si.points[:, 1]) / ri
    assert np.all(radial_i < -0.99) and np.all(si.normals[:, 2] > 0)
    assert si.z.min() > 0 and si.z.max() < 0.6


def test_sample_surface_full_resolution_count(paper):
    s = paper.sample_surface('outer', 0.001)
    assert 1.6e6 < len(s) < 1.9e6


@pytest.mark.parametrize('kwargs,text', [
    (dict(bottom_radius=0.0), 'bottom_radius must be > 0'),
    (dict(bottom_radius=-1.0), 'bottom_radius must be > 0'),
    (dict(height=float('nan')), 'height must be a finite number'),
    (dict(cone_angle=math.pi / 2), 'cone_angle must be in'),
    (dict(cone_angle=-0.1), 'cone_angle must be in'),
    (dict(wall_thickness=0.0), 'wall_thickness must be > 0'),
    (dict(wall_thickness=0.5), 'leaves no bore'),
    (dict(bottom_radius=425.0), 'metres, not millimetres'),
])
def test_cone_validation(kwargs, text):
    args = dict(bottom_radius=0.425, height=0.6, cone_angle=BETA, wall_thickness=0.004)
    args.update(kwargs)
    with pytest.raises(CasingError, match=text):
        ConeCasing(**args)


def test_feature_validation():
    with pytest.raises(CasingError, match='feature kind'):
        Feature('slot', 0.0, 0.1, 0.01, 0.01, 0.002)
    with pytest.raises(CasingError, match='outside the casing height'):
        ConeCasing(0.4, 0.5, 0.1, 0.004, features=(Feature('boss', 0, 0.9, 0.05, 0.05, 0.008),))


def test_mesh_casing_fit_recovers_parameters(tmp_path, paper_mesh):
    path = tmp_path / 'casing.stl'
    paper_mesh.export(str(path))
    mc = MeshCasing.from_file(str(path))
    assert mc.bottom_radius == pytest.approx(0.425, abs=2e-4)
    assert mc.height == pytest.approx(0.6, abs=1e-6)
    assert mc.cone_angle == pytest.approx(BETA, abs=1e-3)
    assert mc.wall_thickness == pytest.approx(0.004, abs=2e-4)
    assert mc.notes == ()
    other = ConeCasing(0.3, 0.4, math.radians(15), 0.006)
    fit = MeshCasing.from_mesh(other.mesh(0.01)).fit
    assert fit.bottom_radius == pytest.approx(0.3, abs=1e-4)
    assert fit.cone_angle == pytest.approx(math.radians(15), abs=1e-4)
    assert fit.wall_thickness == pytest.approx(0.006, abs=1e-4)


def test_every_casing_has_one_mesh_method():
    """``mesh(spacing=None)`` on every casing; a mesh casing returns its own mesh unchanged."""
    cone = ConeCasing(0.3, 0.4, math.radians(15), 0.006)
    coarse, default = cone.mesh(0.05), cone.mesh()
    assert isinstance(coarse, trimesh.Trimesh) and coarse.is_watertight
    # None is the documented default spacing: finer than 0.05 m, so more faces
    assert len(default.faces) > len(coarse.faces)
    mc = MeshCasing.from_mesh(coarse)
    assert mc.mesh() is coarse and mc.mesh(0.001) is coarse and mc.mesh(None) is coarse
    for casing in (cone, mc):
        for bad in (0.0, -0.01, 0.2, float('nan')):
            with pytest.raises(CasingError, match='mesh spacing'):
                casing.mesh(bad)


def test_mesh_casing_millimetres_reported(tmp_path):
    m = paper_casing(False).mesh(0.02)
    m.apply_scale(1000.0)
    path = tmp_path / 'mm.ply'
    m.export(str(path))
    mc = MeshCasing.from_file(str(path))
    assert mc.bottom_radius == pytest.approx(0.425, abs=1e-3)
    assert any('millimetres' in n for n in mc.notes)


def test_mesh_casing_errors(tmp_path):
    with pytest.raises(MeshError, match='not found'):
        MeshCasing.from_file(str(tmp_path / 'nope.stl'))
    empty = tmp_path / 'empty.stl'
    empty.write_bytes(b'')
    with pytest.raises(MeshError, match='empty'):
        MeshCasing.from_file(str(empty))
    junk = tmp_path / 'junk.stl'
    junk.write_text('this is not a mesh at all\n')
    with pytest.raises(MeshError):
        MeshCasing.from_file(str(junk))
    with pytest.raises(MeshError, match='not a regular file'):
        MeshCasing.from_file(str(tmp_path))
    # Open surface: the outer wall only.
    full = paper_casing(False).mesh(0.02)
    open_mesh = full.copy()
    open_mesh.update_faces(np.arange(len(full.faces) // 2))
    open_mesh.remove_unreferenced_vertices()
    with pytest.raises(MeshError, match='not watertight'):
        MeshCasing.from_mesh(open_mesh)
    # A closed box is watertight but not axisymmetric: refused with the residual.
    with pytest.raises(MeshError, match=r'not axisymmetric.* \d+\.\d+ mm RMS'):
        MeshCasing.from_mesh(trimesh.creation.box((0.5, 0.5, 0.5)))
    # Off the axis: the axis is fitted and the mesh moved to the workpiece frame.
    shifted = full.copy()
    shifted.apply_translation([0.2, 0.0, 0.0])
    moved = MeshCasing.from_mesh(shifted)
    assert moved.model.axis.origin == pytest.approx([0.2, 0.0, 0.0], abs=1e-9)
    assert moved.bottom_radius == pytest.approx(0.425, abs=1e-6)
    assert any('workpiece frame' in n for n in moved.notes)
    with pytest.raises(MeshError, match='not a triangle mesh'):
        MeshCasing.from_mesh('casing.stl')


def test_casing_from_parameters():
    c = casing_from_parameters(0.425, 0.6, BETA, 0.004, with_features=True)
    assert len(c.features) == 40
    assert casing_from_parameters(0.425, 0.6, BETA, 0.004).features == ()


def test_scanner_defaults_and_validation():
    s = paper_scanner()
    assert (s.standoff, s.standoff_min, s.standoff_max) == (0.30, 0.20, 0.40)
    assert (s.field_width, s.field_height) == (0.25, 0.275)
    assert math.isclose(math.degrees(s.fan_angle), 45.0)
    assert math.isclose(math.degrees(s.sector_angle), 50.0)
    assert s.point_rate == 480000 and s.accuracy == 3e-5
    with pytest.raises(ScannerError, match='strictly inside its band'):
        ScannerModel(standoff=0.45)
    with pytest.raises(ScannerError, match='must be > 0'):
        ScannerModel(field_width=0.0)
    with pytest.raises(ScannerError, match='finite'):
        ScannerModel(fan_angle=float('inf'))
    with pytest.raises(ScannerError, match='< 170 deg'):
        ScannerModel(fan_angle=3.0)
