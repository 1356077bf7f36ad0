"""The cone casing mesh is the designed part (issue 20): tests of core.cone_mesh.

Every oracle here is the design (``ConeCasing.design_thickness``, ``outer_surface_radius``,
``inner_radius``) evaluated independently of the mesh construction: the mesh surface is
sampled at random with trimesh and compared with the design radius at each sample's
(theta, z); radial rays cast from the axis must cross the mesh exactly at the design's inner
and outer radii; the side of every face is checked by asking the design whether points just
in front of and behind it are material.
"""
import math

import numpy as np
import pytest
import trimesh

from casescan_planner.core.casing import ConeCasing, Feature, paper_casing
from casescan_planner.errors import CasingError

#: The simulator's mesh spacing (scanner_sim.yaml casing.mesh_spacing), m.
SIM_SPACING = 0.01
#: Deviation allowed between mesh and design outside the edge band, m.
TOLERANCE = 5e-5
#: Half-width of the band around every feature outline (and the rims) left out, m.
EDGE_BAND = 1e-3


@pytest.fixture(scope='module')
def paper():
    return paper_casing(with_features=True)


@pytest.fixture(scope='module')
def sim_mesh(paper):
    return paper.mesh(SIM_SPACING)


def _wrap(a):
    return np.mod(np.asarray(a) + math.pi, 2 * math.pi) - math.pi


def _in_edge_band(casing, theta, z, band=EDGE_BAND):
    """True where the design thickness is not constant within ``band`` of (theta, z).

    The design is probed in 16 directions at ``band`` (arc at the nominal radius, z)
    around every point (so every point within 0.98 ``band`` of a straight outline is in),
    plus the rims.
    """
    t0 = casing.design_thickness(theta, z)
    near = (z < band) | (z > casing.height - band)
    r = casing.outer_radius(z)
    for a in np.linspace(0.0, 2 * math.pi, 16, endpoint=False):
        near |= casing.design_thickness(theta + band * math.cos(a) / r,
                                        z + band * math.sin(a)) != t0
    return near


def _deviation(casing, mesh, n, seed=7):
    """Mesh surface samples outside the edge band vs the design: deviations, radial normals.

    :returns: deviation to the nearer design wall (m), on-outer flag, radial component of
        the face normal, per sample outside the band; and the number of samples.
    """
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    order = np.argsort(pts[:, 2])       # sorted heights: design_thickness's fast path
    pts, face = pts[order], face[order]
    theta = np.arctan2(pts[:, 1], pts[:, 0])
    z = pts[:, 2]
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = ~_in_edge_band(casing, theta, z)
    theta, z, r, face = theta[keep], z[keep], r[keep], face[keep]
    d_out = np.abs(r - casing.outer_surface_radius(theta, z))
    d_in = np.abs(r - casing.inner_radius(z))
    normal = mesh.face_normals[face]
    radial = normal[:, 0] * np.cos(theta) + normal[:, 1] * np.sin(theta)
    return np.minimum(d_out, d_in), d_out < d_in, radial, len(pts)


def test_mesh_is_the_design_surface_outside_the_edge_band(paper, sim_mesh):
    """Every sampled point of the mesh lies on the design's outer or inner wall."""
    dev, outer, radial, n = _deviation(paper, sim_mesh, 250_000)
    assert len(dev) > 0.9 * n                   # the band is a small part of the surface
    assert dev.max() <= TOLERANCE
    # tighter: the chord error of a strip at most SIM_SPACING wide at the top radius
    sagitta = SIM_SPACING ** 2 / (8.0 * float(paper.outer_radius(paper.height)))
    assert dev.max() <= sagitta * 1.001
    # both walls are there, in the proportion of their areas, with outward normals
    frac_outer = outer.mean()
    area_o = math.pi * (0.425 + 0.5) * paper.slant_height
    d = 0.004 / math.cos(paper.cone_angle)
    area_i = math.pi * (0.425 + 0.5 - 2 * d) * paper.slant_height
    assert frac_outer == pytest.approx(area_o / (area_o + area_i), abs=0.01)
    assert np.all(radial[outer] > 0.95) and np.all(radial[~outer] < -0.95)


def test_radial_lines_cross_the_mesh_at_the_design_radii(paper, sim_mesh):
    """From the design to the mesh: a radial line meets the wall only at the design radii."""
    rng = np.random.default_rng(11)
    theta = rng.uniform(-math.pi, math.pi, 4000)
    z = rng.uniform(0.0, paper.height, 4000)
    keep = ~_in_edge_band(paper, theta, z)
    theta, z = theta[keep], z[keep]
    origins = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    dirs = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(z)])
    loc, ray, _ = sim_mesh.ray.intersects_location(origins, dirs, multiple_hits=True)
    r_hit = np.hypot(loc[:, 0], loc[:, 1])
    count = np.bincount(ray, minlength=len(z))
    assert np.all(count == 2)
    order = np.lexsort((r_hit, ray))
    r_pair = r_hit[order].reshape(-1, 2)
    assert np.abs(r_pair[:, 0] - paper.inner_radius(z)).max() <= TOLERANCE
    assert np.abs(r_pair[:, 1] - paper.outer_surface_radius(theta, z)).max() <= TOLERANCE


def _material(casing, pts):
    """Design solid membership of points (workpiece frame)."""
    theta = np.arctan2(pts[:, 1], pts[:, 0])
    z = pts[:, 2]
    r = np.hypot(pts[:, 0], pts[:, 1])
    zc = np.clip(z, 0.0, casing.height)
    return (z > 0) & (z < casing.height) & (r > casing.inner_radius(zc)) \
        & (r < casing.outer_surface_radius(theta, zc))


def _levels_near(casing, theta, z, radius):
    """Number of distinct design thicknesses within ``radius`` of (theta, z) (and at it)."""
    r = casing.outer_radius(z)
    seen = [casing.design_thickness(theta, z)]
    for a in np.linspace(0.0, 2 * math.pi, 16, endpoint=False):
        seen.append(casing.design_thickness(theta + radius * math.cos(a) / r,
                                            z + radius * math.sin(a)))
    seen = np.sort(np.vstack(seen), axis=0)
    return 1 + np.sum(np.diff(seen, axis=0) > 0, axis=0)


def _check_closed_and_outward(casing, mesh, spacing):
    """Watertight, consistently wound, and every face has material behind it only.

    The probes stand ``eps`` in front of and behind each face centre, beyond the chord
    error of the flat faces and of the outline polygons (and within the thinnest wall of
    the layouts). Left out, and required to be few: walls within ``3 eps`` of a junction of
    outlines (three design levels there: a probe would cross the other outline), and outer
    or inner faces within ``eps`` of an outline (the probe, moving along the tilted normal,
    would cross it, or the face lies in the sliver between an outline and its polygon).
    """
    eps = max(1e-4, 2.0 * spacing ** 2 / (8.0 * float(casing.outer_radius(casing.height))))
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    c = mesh.triangles_center
    n = mesh.face_normals
    theta = np.arctan2(c[:, 1], c[:, 0])
    zc = np.clip(c[:, 2], 0.0, casing.height)
    radial = (n[:, 0] * c[:, 0] + n[:, 1] * c[:, 1]) / np.hypot(c[:, 0], c[:, 1])
    wall = np.abs(radial) < 0.5
    skip = np.where(wall, _levels_near(casing, theta, zc, 3 * eps) >= 3,
                    _levels_near(casing, theta, zc, eps) >= 2)
    assert skip.mean() < 0.03
    front = _material(casing, c + eps * n) & ~skip
    back = _material(casing, c - eps * n) | skip
    assert not front.any(), f'{front.sum()} faces have material in front of them'
    assert back.all(), f'{(~back).sum()} faces have no material behind them'


def test_mesh_is_closed_with_normals_out_of_the_material(paper, sim_mesh):
    _check_closed_and_outward(paper, sim_mesh, SIM_SPACING)
    # side walls exist: faces with a horizontal normal along the circumference or z
    c = sim_mesh.triangles_center
    n = sim_mesh.face_normals
    radial = (n[:, 0] * c[:, 0] + n[:, 1] * c[:, 1]) / np.hypot(c[:, 0], c[:, 1])
    assert np.sum(np.abs(radial) < 0.1) > 1000


def test_mesh_volume_is_the_design_volume():
    """Volume of plain wall, minus a pocket, plus a boss: integrals of the design.

    Each feature's volume is ``integral of (r_feature^2 - r_nominal^2) / 2 dtheta dz`` over
    its outline (a pocket's azimuth span is constant, a boss's is ``2 u(z)`` from its
    circle of arc at the nominal radius), by quadrature; the flat strips of the mesh
    shrink it by ``1 - sin(d) / d``, d = the strip angle, far below the tolerance.
    """
    from scipy.integrate import quad
    beta, t0 = math.radians(12), 0.004
    pocket = Feature('pocket', 1.0, 0.1, 0.08, 0.06, 0.0015)
    boss = Feature('boss', -1.5, 0.2, 0.05, 0.05, 0.009)
    casing = ConeCasing(0.3, 0.3, beta, t0, features=(pocket, boss))
    mesh = casing.mesh(0.003)
    tb, cb = math.tan(beta), math.cos(beta)

    def r_level(z, t):
        return 0.3 + z * tb - (t0 - t) / cb

    def ring(z, t):      # (r_t^2 - r_nominal^2) / 2
        return 0.5 * (r_level(z, t) ** 2 - r_level(z, t0) ** 2)
    h, r0, r1 = 0.3, 0.3, 0.3 + 0.3 * tb
    d = t0 / cb
    plain = math.pi * h / 3 * ((r0 ** 2 + r0 * r1 + r1 ** 2)
                               - ((r0 - d) ** 2 + (r0 - d) * (r1 - d) + (r1 - d) ** 2))
    span = pocket.width / (0.3 + pocket.z_center * tb)
    v_pocket = span * quad(lambda z: ring(z, pocket.thickness), pocket.z_center - 0.03,
                           pocket.z_center + 0.03)[0]
    R = 0.5 * boss.width

    def boss_arc(z):
        return 2.0 * math.sqrt(max(R * R - (z - boss.z_center) ** 2, 0.0)) / (0.3 + z * tb)
    v_boss = quad(lambda z: boss_arc(z) * ring(z, boss.thickness), boss.z_center - R,
                  boss.z_center + R, limit=200)[0]
    design = plain + v_pocket + v_boss
    assert v_pocket < -1e-5 and v_boss > 1e-5
    assert mesh.volume == pytest.approx(design, rel=2e-5)


def test_boss_outlines_are_circles_of_the_design_radius(paper, sim_mesh):
    """The boundary of each boss top is a closed polygon on the design circle."""
    v = sim_mesh.vertices
    f = sim_mesh.faces
    cb = math.cos(paper.cone_angle)
    r_v = np.hypot(v[:, 0], v[:, 1])
    sagitta = SIM_SPACING ** 2 / (8.0 * float(paper.outer_radius(paper.height)))
    bosses = [ft for ft in paper.features if ft.kind == 'boss']
    assert len(bosses) == 4
    top = np.abs(r_v - (paper.inner_radius(v[:, 2]) + 0.008 / cb)) < 1e-9
    top_faces = f[np.all(top[f], axis=1)]
    edges = np.sort(np.vstack([top_faces[:, [0, 1]], top_faces[:, [1, 2]],
                               top_faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    boundary = uniq[count == 1]
    th_v = np.arctan2(v[:, 1], v[:, 0])
    for b in bosses:
        R = 0.5 * b.width

        def dist(th, z):
            arc = _wrap(th - b.theta_center) * paper.outer_radius(z)
            return np.hypot(arc, z - b.z_center)
        mine = boundary[dist(th_v[boundary[:, 0]], v[boundary[:, 0], 2]) < 2 * R]
        assert len(mine) >= 16
        # one closed loop: every boundary vertex has two boundary edges
        _, deg = np.unique(mine, return_counts=True)
        assert np.all(deg == 2)
        ends = np.unique(mine)
        assert np.abs(dist(th_v[ends], v[ends, 2]) - R).max() < 1e-6
        # edge midpoints (in theta, z) inside the circle by no more than the chord bound
        th_m = th_v[mine[:, 0]] + 0.5 * _wrap(th_v[mine[:, 1]] - th_v[mine[:, 0]])
        z_m = 0.5 * (v[mine[:, 0], 2] + v[mine[:, 1], 2])
        gap = R - dist(th_m, z_m)
        assert gap.min() > -1e-6 and gap.max() <= max(sagitta, 1e-6)
        # a boss wall stands on every boundary edge: the top ends there
        assert np.all(r_v[ends] > paper.inner_radius(v[ends, 2]) + 0.0079 / cb)


def test_face_count_bounded(paper, sim_mesh):
    """At the simulator's 1 cm spacing the mesh stays far below PyBullet's ~150k faces."""
    assert len(sim_mesh.faces) < 75_000
    plain = paper_casing(with_features=False).mesh(SIM_SPACING)
    assert len(plain.faces) < 45_000


LAYOUTS = {
    # a pocket across the theta = +-pi seam and one reaching the bottom rim
    'seam_and_rim_pockets': (
        Feature('pocket', math.pi, 0.15, 0.08, 0.10, 0.002),
        Feature('pocket', 1.0, 0.03, 0.06, 0.08, 0.001),
    ),
    # a boss across a pocket corner (boss, pocket and nominal meet at points), a boss
    # through the top rim, two overlapping bosses of different heights
    'bosses': (
        Feature('pocket', 0.0, 0.12, 0.10, 0.08, 0.002),
        Feature('boss', 0.13, 0.16, 0.05, 0.05, 0.008),
        Feature('boss', -2.0, 0.29, 0.04, 0.04, 0.006),
        Feature('boss', 2.0, 0.15, 0.05, 0.05, 0.007),
        Feature('boss', 2.06, 0.17, 0.04, 0.04, 0.009),
    ),
}


@pytest.mark.parametrize('name', sorted(LAYOUTS))
@pytest.mark.parametrize('spacing', [0.02, 0.007])
def test_other_layouts_are_meshed_true_to_the_design(name, spacing):
    casing = ConeCasing(0.3, 0.3, math.radians(12), 0.004, features=LAYOUTS[name])
    mesh = casing.mesh(spacing)
    _check_closed_and_outward(casing, mesh, spacing)
    dev, outer, radial, n = _deviation(casing, mesh, 100_000)
    sagitta = spacing ** 2 / (8.0 * float(casing.outer_radius(casing.height)))
    assert dev.max() <= sagitta * 1.001
    assert np.all(radial[outer] > 0.9) and np.all(radial[~outer] < -0.9)


def test_features_touching_at_a_corner_are_refused():
    """Two pockets meeting at one corner make a non-manifold wall: a clear error."""
    beta, w = 0.1, 0.04
    half_a = 0.5 * w / (0.3 + 0.15 * math.tan(beta))
    half_b = 0.5 * w / (0.3 + 0.19 * math.tan(beta))
    feats = (Feature('pocket', 0.0, 0.15, w, 0.04, 0.002),
             Feature('pocket', half_a + half_b, 0.19, w, 0.04, 0.002))
    casing = ConeCasing(0.3, 0.3, beta, 0.004, features=feats)
    assert casing.design_thickness(half_a - 1e-6, 0.17 - 1e-6) == 0.002
    assert casing.design_thickness(half_a + 1e-6, 0.17 + 1e-6) == 0.002
    assert casing.design_thickness(half_a + 1e-6, 0.17 - 1e-6) == 0.004
    with pytest.raises(CasingError, match='closed solid'):
        casing.mesh(0.01)
