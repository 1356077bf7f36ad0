"""Tests of the ring design per section (casescan_planner.core.ring_design, field, meridian).

Oracles: the scalar field model (max_deflection), an exhaustive search over standoffs and
ring counts, ray casts of the field on the part's mesh (trimesh), distances of the scanner
box to the part's mesh (trimesh), the poses the plan builds.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import ConeCasing, paper_casing
from casescan_planner.core.check import check_band
from casescan_planner.core.field import (face_deflection, face_footprint, field_size,
                                         max_deflection, max_deflection_many)
from casescan_planner.core.kinds import SCAN
from casescan_planner.core.plan import PlanOptions, RingSpec, build_ring, plan_scan
from casescan_planner.core.profile import WallProfile
from casescan_planner.core.ring_design import DesignSettings, RingDesigner, standoff_limits
from casescan_planner.core.scanner import SCANNER_BODY, ScannerModel, paper_scanner
from casescan_planner.core.testparts import generated_part
from casescan_planner.errors import PlanningError

SC = paper_scanner()


# ---------------------------------------------------------------- field model
@pytest.mark.parametrize('surface', ['outer', 'inner'])
@pytest.mark.parametrize('scanner', [SC, ScannerModel(fan_angle=math.radians(60.0)),
                                     ScannerModel(standoff=0.25, standoff_min=0.15,
                                                  standoff_max=0.35)])
def test_vectorised_gamma_max_is_the_scalar_one(surface, scanner):
    for radius in (0.15, 0.25, 0.44, 0.8, 1.4):
        aws = np.linspace(scanner.standoff_min, scanner.standoff_max, 31)[1:-1]
        many = max_deflection_many(radius, scanner, surface, aws)
        for aw, g in zip(aws, many):
            try:
                ref = max_deflection(radius, replace(scanner, standoff=float(aw)), surface)
            except PlanningError:
                ref = math.nan
            assert math.isfinite(ref) == math.isfinite(g), (radius, aw, ref, g)
            if math.isfinite(ref):
                assert abs(ref - g) < 1e-9, (radius, aw, ref, g)


def test_field_scales_with_the_standoff():
    assert field_size(SC, 0.30) == pytest.approx((0.25, 0.275))
    assert field_size(SC, 0.20) == pytest.approx((0.25 * 2 / 3, 0.275 * 2 / 3))
    lo, hi = standoff_limits(SC)
    half = 0.5 * SC.sector_angle
    assert lo == pytest.approx(0.2 / math.cos(half)) and hi == pytest.approx(0.4 * math.cos(half))
    with pytest.raises(PlanningError, match='standoff_range'):
        standoff_limits(SC, (0.35, 0.30))


# ---------------------------------------------------------------- the optimisation
def _brute_force(designer, seg, step):
    """Exhaustive search: every ring count, every standoff on a fine grid, same objective."""
    st = designer.settings
    L = seg.length
    h_unit = field_size(designer.scanner, 1.0)[1]
    keep = 1.0 - st.overlap
    best = math.inf
    k_min = max(1, math.ceil(L / (keep * h_unit * designer.aw_hi) - 1e-9))
    for k in range(k_min, k_min + 4):
        aw_min = max(designer.aw_lo, (L / k) / (keep * h_unit))
        grid = np.arange(aw_min, designer.aw_hi + 1e-12, step)
        total = (k - 1) * (L / k) / st.speed
        for i in range(1, k + 1):
            ev = designer.evaluate(seg, (2 * i - 1) * L / (2 * k), grid)
            total += float(np.min(ev['time']))
        best = min(best, total)
    return best


@pytest.mark.parametrize('case', ['paper outer', 'paper inner, density', '20 deg outer'])
def test_standoff_and_pitch_beat_a_brute_force_search(case):
    """The optimiser's Eq. 18 time is the exhaustive search's, never worse.

    The brute force tries every ring count from the fewest rings the band allows and every
    standoff on a 0.1 mm grid; within a grid step the time moves by at most its slope
    (2 n tan(pi / n) / v, about 2 pi / v), so the optimiser (exact interval ends) may be
    better than the grid by that much per ring and never worse.
    """
    if case.startswith('paper'):
        profile = paper_casing(False).profile
        wall = 'outer' if 'outer' in case else 'inner'
    else:
        profile, wall = generated_part('cone_20deg').casing.profile, 'outer'
    scanner = replace(SC, point_rate=60000.0) if 'density' in case else SC
    settings = DesignSettings(walls=(wall,), faces=False,
                              min_density=2.3e6 if 'density' in case else 0.0)
    designer = RingDesigner(profile, scanner, settings)
    seg = profile.segments_of(wall)[0]
    rings, t_opt = designer._layout(seg, 0.0, seg.length, 0.0)
    step = 1e-4
    t_bf = _brute_force(designer, seg, step)
    per_ring = step * 2.0 * math.pi / settings.speed * 1.05
    assert t_opt <= t_bf + 1e-6, (t_opt, t_bf)
    assert t_opt >= t_bf - per_ring * len(rings) - 1e-6, (t_opt, t_bf)
    if 'density' in case:
        # the density floor binds: the inner rings sit below the band's far end
        assert all(aw < designer.aw_hi - 0.01 for _, aw, _, _ in rings)
        cb = math.cos(seg.beta)
        for c, aw, _, _ in rings:
            R = seg.bottom[0] + c * math.sin(seg.beta)
            rho = R - aw * cb
            dens = scanner.point_rate / (settings.speed * R / rho * field_size(SC, aw)[1])
            assert dens >= 2.3e6 - 1.0


def test_design_time_is_the_time_of_the_built_ring():
    """Eq. 18 of a designed ring equals its built poses: scan moves / v + n t."""
    casing = generated_part('flanged_two_section').casing
    plan = plan_scan(casing, SC, PlanOptions(method='model', surfaces='all'))
    designer = RingDesigner(casing.profile, SC, DesignSettings())
    designs = {(d.segment, round(d.target[1], 9)): d for d in designer.design().rings}
    seg_len = plan.segment_lengths()
    for ring in plan.rings:
        d = designs[(ring.segment, round(ring.height, 9))]
        idx = np.arange(ring.first_pose, ring.first_pose + ring.pose_count)
        scan = float(seg_len[idx][plan.kinds[idx] == SCAN].sum())
        assert ring.postures == d.postures
        t = scan / plan.speed + ring.postures * plan.adjust_time
        assert t == pytest.approx(d.time, rel=1e-9)
        assert ring.standoff == pytest.approx(d.standoff) and ring.section == d.section


# ---------------------------------------------------------------- face rings
def _annulus_hits(mesh, P, R, scanner, aw, rays_x=1, rays_y=181):
    """Ray-cast the field (planning height) from poses onto a mesh: the hit points.

    With ``rays_x = 1`` only the central line of the sector (the scanner's y-z plane): the
    poses, sampled densely along the sides, sweep it across the face.
    """
    half_y = math.atan(0.5 * field_size(scanner, aw)[1] / aw)
    ax = np.linspace(-0.5 * scanner.fan_angle, 0.5 * scanner.fan_angle, rays_x) \
        if rays_x > 1 else np.zeros(1)
    ay = np.linspace(-half_y, half_y, rays_y)
    AX, AY = np.meshgrid(ax, ay, indexing='ij')
    local = np.column_stack([np.tan(AX).ravel(), np.tan(AY).ravel(), np.ones(AX.size)])
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    origins = np.repeat(P, len(local), axis=0)
    dirs = np.einsum('kij,mj->kmi', R, local).reshape(-1, 3)
    hits, ray_id, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    depth = np.einsum('ij,ij->i', hits - origins[ray_id], dirs[ray_id])
    keep = (depth >= scanner.standoff_min) & (depth <= scanner.standoff_max)
    return hits[keep]


def test_face_deflection_bound_against_a_ray_cast():
    """Sweeping the field along the polygon covers the annulus up to the bound, not beyond.

    The bound (face_deflection) comes from the field's footprint; the oracle casts the
    field's rays from poses along the sides of the built ring onto the part's mesh and
    checks which annulus points near the wedge boundaries (where the bound binds) got a
    hit within 1.5 mm. (Along the sides the points up to the wedge boundary lie within the
    sweep of the central sector line here; the transverse fan adds nothing the test needs.)
    """
    a, b, zf = 0.30, 0.45, 0.05
    profile = WallProfile.from_polygon([(a, 0.0), (b, 0.0), (b, zf), (a, zf)])
    mesh = profile.mesh(0.004)
    face = [s for s in profile.segments_of('face') if s.face_normal > 0][0]
    aw = 0.30
    fp = face_footprint(SC, aw, 0.0)
    foot = 0.5 * (a + b) + 0.02
    rho = foot + fp.offset
    bound = face_deflection(a, b, foot, fp, rho, math.pi)
    assert math.isfinite(bound) and 0.2 < bound < 2.0
    # the closed form: r_in cos(pi / n) = foot + y_lo at the bound
    assert a * math.cos(0.5 * bound) == pytest.approx(foot + fp.y_lo, abs=1e-9)

    def uncovered(n):
        gamma = 2.0 * math.pi / n
        spec = RingSpec('face', zf, foot, 0.0, standoff=aw, view=(0.0, -1.0),
                        segment=face.index)
        _, pos, rot, kinds = build_ring(spec, gamma, 0.0, SC, 0, 0)
        P, Rm = [], []
        for i in np.flatnonzero(kinds == SCAN)[1:3]:      # two full sides
            side = float(np.linalg.norm(pos[i] - pos[i - 1]))
            for u in np.linspace(0.0, 1.0, int(side / 0.0015) + 2):
                P.append(pos[i - 1] + u * (pos[i] - pos[i - 1]))
                Rm.append(rot[i])
        hits = _annulus_hits(mesh, np.array(P), np.array(Rm), SC, aw)
        # annulus samples around the wedge boundary between those sides (vertex 2)
        phi0 = 2.0 * math.pi / n * 1.5
        phi = phi0 + np.linspace(-0.3, 0.3, 31) * (2.0 * math.pi / n)
        r = np.linspace(a + 1e-3, b - 1e-3, 40)
        PH, RR = np.meshgrid(phi, r, indexing='ij')
        pts = np.column_stack([(RR * np.cos(PH)).ravel(), (RR * np.sin(PH)).ravel(),
                               np.full(PH.size, zf)])
        from scipy.spatial import cKDTree
        d, _ = cKDTree(hits).query(pts)
        return int(np.sum(d > 1.5e-3)), len(pts)

    n_ok = math.ceil(2.0 * math.pi / bound)
    missed, total = uncovered(n_ok)
    assert missed == 0, (missed, total)
    n_bad = max(3, math.floor(2.0 * math.pi / (1.3 * bound)))
    missed, total = uncovered(n_bad)
    assert missed > 0.01 * total, (missed, total)


def test_face_footprint_geometry():
    fp = face_footprint(SC, 0.30, 0.0)
    h = field_size(SC, 0.30)[1]
    assert fp.y_lo == pytest.approx(-h / 2) and fp.y_hi == pytest.approx(h / 2)
    assert fp.depth == pytest.approx(0.30) and fp.offset == pytest.approx(0.0)
    tilted = face_footprint(SC, 0.30, math.radians(20.0))
    assert tilted.offset == pytest.approx(-0.30 * math.sin(math.radians(20.0)))
    assert tilted.y_hi - tilted.y_lo > fp.y_hi - fp.y_lo       # a tilted view spreads
    assert face_footprint(SC, 0.39, math.radians(30.0)) is None  # rays beyond the band
    shrunk = face_footprint(SC, 0.30, 0.0, margin=0.1)
    assert shrunk.y_hi - shrunk.y_lo == pytest.approx(0.8 * h)


# ---------------------------------------------------------------- plans of real parts
def _box_points(body, step=0.02):
    sx, sy, sz = body.size
    g = [np.linspace(-sx / 2, sx / 2, int(sx / step) + 1),
         np.linspace(-sy / 2, sy / 2, int(sy / step) + 1), np.linspace(-sz, 0.0, 6)]
    X, Y, Z = np.meshgrid(*g, indexing='ij')
    pts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()])
    on_face = (np.isclose(np.abs(pts[:, 0]), sx / 2) | np.isclose(np.abs(pts[:, 1]), sy / 2)
               | np.isclose(pts[:, 2], -sz) | np.isclose(pts[:, 2], 0.0))
    return pts[on_face]


@pytest.fixture(scope='module')
def part_plans():
    out = {}
    for key in ('flanged_two_section', 'narrowing', 'cone_20deg', 'shallow_cone'):
        casing = generated_part(key).casing
        out[key] = (casing, plan_scan(casing, SC, PlanOptions(method='model',
                                                              surfaces='all')))
    return out


@pytest.mark.parametrize('key', ['flanged_two_section', 'narrowing', 'cone_20deg',
                                 'shallow_cone'])
def test_plans_of_generated_parts(part_plans, key):
    """Every planned surface is covered by its rings, in band, and the scanner clears it."""
    casing, plan = part_plans[key]
    profile = casing.profile
    assert check_band(plan).ok
    keep = 1.0 - plan.options.ring_overlap
    # rings of each wall segment cover it along the generatrix (left-out ends excepted)
    for seg in profile.segments_of('outer') + profile.segments_of('inner'):
        rings = [r for r in plan.rings if r.segment == seg.index]
        gone = [t for t in plan.left_out if f'({seg.wall} wall' in t
                and t.startswith(profile.section_of(seg.index).name)]
        if not rings:
            assert gone, (seg.describe(), plan.left_out)
            continue
        s = np.array([math.hypot(r.radius - seg.bottom[0], r.height - seg.bottom[1])
                      for r in rings])
        half = np.array([0.5 * field_size(SC, r.standoff)[1] for r in rings])
        lo, hi = s - half, s + half
        order = np.argsort(s)
        assert np.all(lo[order][1:] <= hi[order][:-1] - (1 - keep) * half[order][1:] + 1e-9)
        if not gone:
            assert lo.min() <= 1e-9 and hi.max() >= seg.length - 1e-9
    # every face is planned or left out by name
    for seg in profile.segments_of('face'):
        name = profile.section_of(seg.index).name
        if not any(r.segment == seg.index for r in plan.rings):
            assert any(t.startswith(name) and '(face' in t for t in plan.left_out)
    # the scanner box (sampled every 2 cm on its faces) never enters the part at the ring
    # starts, the polygon vertices and the transit poses (trimesh on the part's mesh)
    mesh = profile.mesh(0.003)
    body = _box_points(SCANNER_BODY)
    idx = np.flatnonzero(np.abs(plan.positions[:, 1]) < 1e-9)         # azimuth 0: transits
    idx = np.concatenate([idx, [r.first_pose + 1 for r in plan.rings]])
    R = tf.matrix_from_quat(plan.quaternions[idx])
    pts = plan.positions[idx][:, None, :] + np.einsum('kij,mj->kmi', R, body)
    inside = mesh.contains(pts.reshape(-1, 3))
    assert not inside.any(), plan.positions[idx][inside.reshape(len(idx), -1).any(axis=1)]


def test_what_is_left_out_is_named(part_plans):
    _, cone20 = part_plans['cone_20deg']
    inner = [t for t in cone20.left_out if 'inner wall' in t]
    assert inner and 'too narrow for the scanner' in inner[0] and inner[0].startswith('cone')
    assert any(r.surface == 'inner' for r in cone20.rings)          # the rest is planned
    _, flanged = part_plans['flanged_two_section']
    assert any(t.startswith('bottom flange (face, z 0.000 m') and 'stands on it' in t
               for t in flanged.left_out)
    assert {r.section for r in flanged.rings} == {'bottom flange', 'cone', 'cylinder',
                                                  'top flange'}
    assert {r.surface for r in flanged.rings} == {'outer', 'inner', 'face'}


def test_small_steep_section_gets_a_shorter_standoff():
    """Issue 14: the 20 deg cone had 524 postures on its first ring at the fixed 0.30 m."""
    casing = generated_part('cone_20deg').casing
    plan = plan_scan(casing, SC, PlanOptions(method='model', surfaces='outer'))
    assert plan.rings[0].standoff < 0.29
    assert max(r.postures for r in plan.rings) < 200
    fixed = plan_scan(casing, SC, PlanOptions(method='model', surfaces='outer',
                                              ring_standoff='fixed'))
    assert fixed.rings[0].postures > 400                  # the hundreds of postures
    assert plan.estimated_duration < 0.8 * fixed.estimated_duration


def test_refusals_name_the_section():
    flanged = generated_part('flanged_two_section').casing
    with pytest.raises(PlanningError, match="method 'paper'.*4 sections.*'model' or"):
        plan_scan(flanged, SC, PlanOptions(method='paper', surfaces='both'))
    with pytest.raises(PlanningError, match="not faces"):
        plan_scan(paper_casing(False), SC, PlanOptions(method='paper', surfaces='all'))
    with pytest.raises(PlanningError, match=r"plan.max_postures 100: .*section 'cone'"):
        plan_scan(generated_part('cone_20deg').casing, SC,
                  PlanOptions(method='model', surfaces='outer', max_postures=100))
    with pytest.raises(PlanningError, match='plan.ring_standoff must be one of'):
        plan_scan(flanged, SC, PlanOptions(method='model', ring_standoff='best'))
    with pytest.raises(PlanningError, match='nothing of the casing can be scanned'):
        plan_scan(ConeCasing(0.15, 0.3, 0.05, 0.004), SC,
                  PlanOptions(method='model', surfaces='inner', ring_standoff='optimal'))
    with pytest.raises(PlanningError, match='the scanner does not fit inside'):
        plan_scan(ConeCasing(0.15, 0.3, 0.05, 0.004), SC,     # 'auto': the paper's rings
                  PlanOptions(method='model', surfaces='inner'))


def test_paper_casing_optimal_rings_are_valid_and_faster():
    casing = paper_casing(False)
    fixed = plan_scan(casing, SC, PlanOptions(method='model', surfaces='both',
                                              ring_standoff='fixed'))
    auto = plan_scan(casing, SC, PlanOptions(method='model', surfaces='both'))
    assert np.array_equal(auto.positions, fixed.positions)   # 'auto': the paper's rings
    best = plan_scan(casing, SC, PlanOptions(method='model', surfaces='both',
                                             ring_standoff='optimal'))
    assert check_band(best).ok
    assert best.estimated_duration < fixed.estimated_duration
    assert all(r.segment >= 0 and r.section == 'section 1' for r in best.rings)
    faces = plan_scan(casing, SC, PlanOptions(method='model', surfaces='faces'))
    assert [r.section for r in faces.rings] == ['top end face']
    assert faces.left_out and faces.left_out[0].startswith('bottom end face')
