"""Report per surface and section on the design surface of a mesh / section list (issue 14.3).

Oracle: measured points are put on the design walls with the section list's own geometry
(radius of each wall segment at a height, analytically), independently of the report's
mesh sampling, triangle labelling and mesh ray casts. Coverage then follows from which
walls (and which half of the circumference) got points; the wall thickness from the
section list's wall thickness.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from casescan_bringup.core.report import build_report, planned_per_section, write_report
from casescan_planner.core.casing import ConeCasing, MeshCasing
from casescan_planner.core.testparts import generated_part

STEP = 0.002          # m between measured points along the wall and around it


def wall_points(profile, wall: str, theta_max: float = 2 * math.pi,
                offset: float = 0.0) -> np.ndarray:
    """Points on every cone/cylinder segment of ``wall``, ``offset`` out of the material."""
    out = []
    for seg in profile.segments_of(wall):
        (r0, z0), (r1, z1) = seg.bottom, seg.top
        n_s = max(2, int(math.ceil(seg.length / STEP)))
        u = (np.arange(n_s) + 0.5) / n_s
        r = r0 + (r1 - r0) * u + offset * seg.normal[0]
        z = z0 + (z1 - z0) * u + offset * seg.normal[1]
        for ri, zi in zip(r, z):
            n_t = max(8, int(math.ceil(ri * theta_max / STEP)))
            t = (np.arange(n_t) + 0.5) / n_t * theta_max
            out.append(np.column_stack([ri * np.cos(t), ri * np.sin(t), np.full(n_t, zi)]))
    return np.vstack(out)


@pytest.fixture(scope='module')
def flanged_mesh():
    part = generated_part('flanged_two_section')
    return part.casing, MeshCasing.from_mesh(part.casing.mesh(0.01))


def test_mesh_and_section_casings_are_reported_per_section(flanged_mesh):
    design, mesh = flanged_mesh
    assert planned_per_section(mesh) and planned_per_section(design)
    assert not planned_per_section(ConeCasing(0.3, 0.4, 0.3, 0.005))


@pytest.mark.parametrize('which', ['mesh', 'profile'])
def test_coverage_per_surface_and_thickness_per_section(flanged_mesh, which, tmp_path):
    design, mesh = flanged_mesh
    casing = mesh if which == 'mesh' else design
    prof = design.profile
    outer = wall_points(prof, 'outer')
    inner_half = wall_points(prof, 'inner', theta_max=math.pi)
    rep = build_report(np.vstack([outer, inner_half]), casing, spacing=0.005,
                       tolerance=0.003, cell=0.01)
    s = rep.summary
    cov = s['coverage']
    assert cov['outer']['reconstruction_rate'] > 0.995
    assert abs(cov['inner']['reconstruction_rate'] - 0.5) < 0.02
    assert cov['face']['reconstruction_rate'] < 0.2       # only the rims next to the walls
    th = s['thickness']['sections']
    # a mesh casing's sections are those fitted on the mesh (named by position; the fit of
    # this 10 mm mesh adds a 9.6 mm high sliver section above the bottom flange)
    walls = [sec for sec in casing.profile.sections if sec.kind in ('cone', 'cylinder')]
    walls = [sec for sec in walls if sec.z_range[1] - sec.z_range[0] > 0.05]
    assert len(walls) == 2 and {sec.name for sec in walls} <= set(th)
    for sec in walls:
        t = th[sec.name]
        assert t['nominal_m'] == pytest.approx(0.005, abs=1e-6)
        st = t['off_feature_edges']
        assert st['cells'] > 50
        assert st['p95_abs_m'] < 5e-6, (sec.name, st)
    files = write_report(rep, tmp_path, ply=False)
    assert {'section_coverage', 'markdown', 'summary'} <= set(files), files
    text = (tmp_path / 'report.md').read_text()
    assert '| outer |' in text and '| face |' in text


def test_thickness_error_is_measured(flanged_mesh):
    """Inner points 40 um into the bore: every wall section reads 40 um too thick."""
    design, mesh = flanged_mesh
    prof = design.profile
    pts = np.vstack([wall_points(prof, 'outer'), wall_points(prof, 'inner', offset=40e-6)])
    s = build_report(pts, mesh, spacing=0.005, tolerance=0.003, cell=0.01).summary
    long = [sec.name for sec in mesh.profile.sections
            if sec.kind in ('cone', 'cylinder') and sec.z_range[1] - sec.z_range[0] > 0.05]
    for name in long:
        t = s['thickness']['sections'][name]
        assert t['off_feature_edges']['mean_m'] == pytest.approx(40e-6, abs=3e-6), name
