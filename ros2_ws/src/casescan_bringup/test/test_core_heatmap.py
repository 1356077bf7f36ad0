"""The report's heat maps on the part (PLY, GLB) and report.html, against known inputs.

The oracles are the inputs: a rectangular hole cut out of exact wall points (its vertices
must be drawn uncovered, the rest covered, the covered area by colour equal to the
reconstruction rate), and outer points moved by a known +/- offset (the colour decoded on
matplotlib's colormap with the report's scale must give that offset back). Files are read
back with trimesh and the json module, not with the writer's code.
"""
from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))

from casescan_bringup.core.report import build_report, write_report  # noqa: E402
from helpers import PocketCone, SMALL, small_cone  # noqa: E402

HOLE_THETA = (0.6, 1.4)     # rad
HOLE_Z = (0.03, 0.065)      # m
CELL = 0.005


def exact_points(casing, spacing=0.0007):
    return [casing.sample_surface(s, spacing).points for s in ('outer', 'inner')]


def polar(points):
    return np.mod(np.arctan2(points[:, 1], points[:, 0]), 2 * math.pi), points[:, 2]


def in_box(theta, z, box_theta, box_z, inset_theta=0.0, inset_z=0.0):
    return ((theta > box_theta[0] + inset_theta) & (theta < box_theta[1] - inset_theta)
            & (z > box_z[0] + inset_z) & (z < box_z[1] - inset_z))


def vertex_areas(mesh):
    area = np.zeros(len(mesh.vertices))
    tri = mesh.vertices[mesh.faces]
    a = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    np.add.at(area, mesh.faces.reshape(-1), np.repeat(a / 3.0, 3))
    return area


def walls_of(casing, vertices):
    """Outer / inner wall by the vertex radius (the analytic cone has no features)."""
    theta, z = polar(vertices)
    r = np.hypot(vertices[:, 0], vertices[:, 1])
    outer = np.abs(r - casing.outer_radius(z)) < 1e-7
    inner = np.abs(r - casing.inner_radius(z)) < 1e-7
    return outer, inner, theta, z


@pytest.fixture(scope='module')
def holed(tmp_path_factory):
    """A report of exact points with a hole in the outer wall, written out."""
    casing = small_cone()
    outer, inner = exact_points(casing)
    theta, z = polar(outer)
    outer = outer[~in_box(theta, z, HOLE_THETA, HOLE_Z)]
    report = build_report(np.vstack([outer, inner]), casing, cell=CELL)
    out = tmp_path_factory.mktemp('holed')
    write_report(report, out, ply=False)
    return casing, out, json.loads((out / 'summary.json').read_text())


def test_coverage_colours_follow_the_report_numbers(holed):
    casing, out, summary = holed
    mesh = trimesh.load(out / 'coverage_heatmap.ply', process=False)
    rgb = np.asarray(mesh.visual.vertex_colors)[:, :3]
    scale = summary['heatmaps']['coverage']
    uncovered = np.all(rgb == scale['uncovered_rgb'], axis=1)
    no_data = np.all(rgb == scale['no_data_rgb'], axis=1)
    outer, inner, theta, z = walls_of(casing, np.asarray(mesh.vertices))
    assert outer.sum() > 500 and inner.sum() > 500 and (outer | inner).all()
    assert not no_data.any()
    # the report's largest uncovered region is the hole; inside it (a cell in from its
    # edges) every vertex is drawn uncovered
    region = summary['coverage']['outer']['largest_uncovered_regions'][0]
    box_theta = np.radians([region['theta_start_deg'], region['theta_end_deg']])
    box_z = (region['z_min_m'], region['z_max_m'])
    r_mid = float(casing.outer_radius(0.05))
    inside = outer & in_box(theta, z, box_theta, box_z, CELL / r_mid, CELL)
    assert inside.sum() >= 20
    assert uncovered[inside].all()
    # and the hole is where it was cut; away from it (two cells) every vertex is covered
    near = in_box(theta, z, HOLE_THETA, HOLE_Z, -2 * CELL / r_mid, -2 * CELL)
    assert not uncovered[outer & ~near].any()
    assert not uncovered[inner].any()
    # covered area by colour = reconstruction rate (cells of 5 mm against a hole edge)
    area = vertex_areas(mesh)
    for wall, on in (('outer', outer), ('inner', inner)):
        by_colour = area[on & ~uncovered].sum() / area[on].sum()
        rate = summary['coverage'][wall]['reconstruction_rate']
        assert by_colour == pytest.approx(rate, abs=0.01), wall
        by_report = summary['heatmaps']['covered_by_colour'][wall]
        assert by_report == pytest.approx(by_colour, abs=0.01)
    assert summary['coverage']['outer']['reconstruction_rate'] < 0.96


def test_glb_holds_the_same_coloured_mesh_standing_up(holed):
    casing, out, _ = holed
    ply = trimesh.load(out / 'coverage_heatmap.ply', process=False)
    scene = trimesh.load(out / 'coverage_heatmap.glb', force='scene', process=False)
    (name,) = scene.graph.nodes_geometry
    transform, geom = scene.graph[name]
    glb = scene.geometry[geom]
    assert len(glb.vertices) == len(ply.vertices)
    np.testing.assert_array_equal(np.asarray(glb.visual.vertex_colors)[:, :3],
                                  np.asarray(ply.visual.vertex_colors)[:, :3])
    # glTF is y-up: the node puts the casing axis (workpiece z) on y
    world = trimesh.transform_points(glb.vertices, transform)
    np.testing.assert_allclose(world[:, 1], ply.vertices[:, 2], atol=1e-6)
    assert ply.is_watertight and ply.volume > 0        # closed, faces out of the material


def test_thickness_colours_give_the_deviation_back(tmp_path):
    """Outer points moved out by +30 um on one half, in by 30 um on the other."""
    from matplotlib import colormaps

    casing = small_cone()
    outer, inner = exact_points(casing)
    theta, _ = polar(outer)
    shift = np.where(theta < math.pi, 30e-6, -30e-6)
    radial = np.column_stack([np.cos(theta), np.sin(theta), np.zeros_like(theta)])
    # along the wall normal by `shift`: radially by shift / cos(beta)
    outer = outer + radial * (shift / math.cos(casing.cone_angle))[:, None]
    report = build_report(np.vstack([outer, inner]), casing, cell=CELL)
    write_report(report, tmp_path, ply=False)
    summary = json.loads((tmp_path / 'summary.json').read_text())
    scale = summary['heatmaps']['thickness_deviation']
    limit = scale['limit_m']
    assert limit >= 30e-6
    mesh = trimesh.load(tmp_path / 'thickness_heatmap.ply', process=False)
    rgb = np.asarray(mesh.visual.vertex_colors)[:, :3].astype(float)
    u = np.linspace(0.0, 1.0, 1001)
    lut = colormaps[scale['colormap']](u)[:, :3] * 255.0
    decoded = (u[np.argmin(((rgb[:, None, :] - lut[None]) ** 2).sum(axis=2), axis=1)]
               * 2.0 - 1.0) * limit
    vt, vz = polar(np.asarray(mesh.vertices))
    margin = 2 * CELL / float(casing.inner_radius(0.0))
    plus = (vt > margin) & (vt < math.pi - margin)
    minus = (vt > math.pi + margin) & (vt < 2 * math.pi - margin)
    step = 2 * limit / 255
    assert np.abs(decoded[plus] - 30e-6).max() < 2e-6 + step
    assert np.abs(decoded[minus] + 30e-6).max() < 2e-6 + step


def test_report_html_is_self_contained_with_the_heat_map_data(holed):
    _, out, summary = holed
    text = (out / 'report.html').read_text(encoding='utf-8')
    # no network at view time: nothing is loaded from elsewhere
    assert not re.search(r'''(src|href)\s*=\s*["']?(https?:)?//''', text)
    assert '@import' not in text and 'fetch(' not in text
    assert text.count('data:image/png;base64,') == len(
        [n for n in summary['files'].values() if n.endswith('.png')]) >= 2
    data = json.loads(re.search(r'<script type="application/json" id="heat-data">(.*?)'
                                r'</script>', text, re.S).group(1).replace('<\\/', '</'))
    import base64
    positions = np.frombuffer(base64.b64decode(data['positions']), '<f4').reshape(-1, 3)
    faces = np.frombuffer(base64.b64decode(data['indices']), '<u4').reshape(-1, 3)
    ply = trimesh.load(out / 'coverage_heatmap.ply', process=False)
    assert len(positions) == len(ply.vertices) and faces.max() < len(positions)
    colours = np.frombuffer(base64.b64decode(data['colours']['coverage']), np.uint8)
    np.testing.assert_array_equal(colours.reshape(-1, 3),
                                  np.asarray(ply.visual.vertex_colors)[:, :3])
    for wall in ('outer', 'inner'):
        rate = summary['coverage'][wall]['reconstruction_rate']
        assert f'reconstruction rate {100 * rate:.2f} %' in text
    assert '<canvas id="view">' in text and 'getContext(\'webgl\'' in text


def test_pocket_is_recessed_in_the_mesh(tmp_path):
    """Vertices of the outer wall inside a milled pocket lie on the pocket floor."""
    casing = PocketCone(**SMALL)
    report = build_report(np.vstack(exact_points(casing)), casing, cell=CELL)
    from casescan_bringup.core.heatmap import heat_maps
    heat = heat_maps(report)
    v = heat.mesh.vertices
    theta, z = polar(v)
    r = np.hypot(v[:, 0], v[:, 1])
    outer = heat.wall == 0
    pocket = outer & in_box(theta, z, casing.theta_range, casing.z_range)
    assert pocket.sum() > 10
    depth = (casing.outer_radius(z) - r) * math.cos(casing.cone_angle)
    np.testing.assert_allclose(depth[pocket], casing.pocket_depth, atol=1e-9)
    np.testing.assert_allclose(depth[outer & ~in_box(theta, z, casing.theta_range,
                                                     casing.z_range, -0.1, -0.01)], 0.0,
                               atol=1e-9)
