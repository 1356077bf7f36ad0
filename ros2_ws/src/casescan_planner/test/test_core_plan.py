"""Unit tests of the planner core: the paper's numbers (SPEC 2) and geometric properties."""
import math

import numpy as np
import pytest

from casescan_planner.core import transforms as tf
from casescan_planner.core.casing import ConeCasing, paper_casing
from casescan_planner.core.check import check_band, standoff_along_z
from casescan_planner.core.export import poses_csv, poses_json, rapid_module, write_plan
from casescan_planner.core.field import (gamma_eq10, max_deflection, min_boundary_distance,
                                         paper_field, standard_distance, fan_distances)
from casescan_planner.core.kinds import ADJUST, APPROACH, RETREAT, RISE, SCAN
from casescan_planner.core.plan import PlanOptions, paper_options, plan_scan
from casescan_planner.core.rings import overlap_coefficient, ring_count, ring_layout
from casescan_planner.core.scanner import ScannerModel, paper_scanner
from casescan_planner.errors import ExportError, PlanningError

BETA = math.atan(1.0 / 8.0)
CM = 0.01
SC = paper_scanner()


@pytest.fixture(scope='module')
def table3():
    return plan_scan(paper_casing(), SC, paper_options(3))


@pytest.fixture(scope='module')
def table4():
    return plan_scan(paper_casing(), SC, paper_options(4))


# ------------------------------------------------------------------ SPEC 2 numbers
def test_ring_count_and_v():
    m = ring_count(0.60, BETA, 0.275)
    assert m == pytest.approx(2.198, abs=1e-3)
    assert overlap_coefficient(m) == pytest.approx(0.267, abs=5e-4)


def test_table2():
    lay = ring_layout(0.425, 0.60, BETA, SC, compensate=True)
    tol = 0.01 * CM + 1e-9
    # R_i and R_iv agree with the print to 0.01 cm.
    assert np.allclose(lay.radii_uncompensated, np.array([44.21, 47.62, 51.03]) * CM, atol=tol)
    assert np.allclose(lay.radii, np.array([43.75, 46.25, 48.75]) * CM, atol=tol)
    # H_iv: exactly (2i - 1) H / (2 ceil(m)) = 10, 30, 50 cm; printed 9.99, 29.99, 49.99.
    assert np.allclose(lay.heights, np.array([10.0, 30.0, 50.0]) * CM, atol=1e-12)
    assert np.allclose(lay.heights, np.array([9.99, 29.99, 49.99]) * CM, atol=tol)
    # H_i: the paper computed with cos(beta) rounded to 0.992; with it, the print to 0.01 cm.
    h_paper = (2 * np.arange(1, 4) - 1) * 13.75 * 0.992 * CM
    assert np.allclose(h_paper, np.array([13.64, 40.92, 68.20]) * CM, atol=tol)
    # The exact cos(beta) puts H_3 0.019 cm above the print (reported in reproduction.md).
    assert np.allclose(lay.heights_uncompensated, np.array([13.64, 40.92, 68.20]) * CM,
                       atol=0.02 * CM)


@pytest.mark.parametrize('radius,expected', [(0.4375, 34.70), (0.4625, 34.56),
                                             (0.4875, 34.43)])
def test_tables_5_7_gamma_zero(radius, expected):
    f = paper_field(0.0, radius, 0.30, SC.fan_angle)
    assert float(f.ab) == pytest.approx(expected * CM, abs=0.01 * CM)
    assert float(f.ac) == pytest.approx(expected * CM, abs=0.01 * CM)
    assert float(f.aw) == pytest.approx(0.30)
    assert standard_distance(radius, 0.30, SC.fan_angle) == pytest.approx(float(f.ab))


def test_tables_5_7_small_gamma_rows_follow_eq9():
    # Rows gamma = 1 deg of Tables 5-7 follow Eq. 9 (larger gammas do not, see the report).
    for radius, ab, ac, move in ((0.4375, 34.23, 35.25, 1.29), (0.4625, 34.10, 35.08, 1.33),
                                 (0.4875, 33.99, 34.94, 1.37)):
        f = paper_field(math.radians(1.0), radius, 0.30, SC.fan_angle)
        assert float(f.ab) == pytest.approx(ab * CM, abs=0.015 * CM)
        assert float(f.ac) == pytest.approx(ac * CM, abs=0.015 * CM)
        assert float(f.move) == pytest.approx(move * CM, abs=0.01 * CM)


def test_eq8_and_ray_model_matches_eq9():
    assert min_boundary_distance(0.30, 0.25) == pytest.approx(0.325)
    for g in (0.0, 0.03, 0.08):
        d = fan_distances(g, 0.45, 0.30, SC.fan_angle, rays=3)
        f = paper_field(g, 0.45, 0.30, SC.fan_angle)
        assert d[0] == pytest.approx(float(f.ab)) and d[-1] == pytest.approx(float(f.ac))


def test_eq10_solution_is_the_band_limit():
    with pytest.raises(PlanningError, match='no deflection possible'):
        gamma_eq10(0.2, SC)   # a thin cone: the fan edge is > 0.40 m even at gamma = 0
    for radius in (0.4375, 0.4625, 0.4875, 0.3, 1.5):
        g = gamma_eq10(radius, SC)
        assert float(paper_field(g, radius, 0.3, SC.fan_angle).ac) == pytest.approx(0.40)
        assert max_deflection(radius, SC) <= g + 1e-12
    # The paper's printed choice for ring 3 (6.5 deg) exceeds its Table 7 bound but not Eq. 9.
    assert math.degrees(gamma_eq10(0.4875, SC)) == pytest.approx(7.085, abs=1e-3)


def test_posture_counts_tables_3_4(table3, table4):
    assert [r.postures for r in table3.rings] == [63, 59, 54]
    assert table3.posture_count == 176
    assert [r.postures for r in table4.rings] == [66, 60, 56]
    assert table4.posture_count == 182


def test_eq18_from_own_totals(table3, table4):
    for plan in (table3, table4):
        assert plan.path_length == pytest.approx(plan.scan_length + plan.rise_length)
        assert plan.estimated_duration == pytest.approx(
            plan.path_length / 0.04 + plan.posture_count * 0.5)
    # N t exactly as printed: 88 s and 91 s.
    assert table3.posture_count * 0.5 == 88.0 and table4.posture_count * 0.5 == 91.0


def test_path_totals_within_tolerance(table3, table4):
    # The printed ring lengths do not follow the paper's own Eq. 2 (up to 2 % off), so the
    # stated tolerance on Q is 2 %; Eq. 2 evaluated exactly is within 1.1 % of the print,
    # the exact circumscribed polygon within 1.3 %.
    for plan, q_paper, t_paper, rise in ((table3, 15.2567, 469.417, 0.5498),
                                         (table4, 14.935, 464.375, 0.403)):
        assert plan.path_length == pytest.approx(q_paper, rel=0.02)
        assert plan.scan_length_eq2 + plan.rise_length == pytest.approx(q_paper, rel=0.011)
        assert plan.estimated_duration == pytest.approx(t_paper, rel=0.02)
        assert plan.rise_length == pytest.approx(rise, abs=0.0002)
    # Eq. 12 rises: 27.49/27.50 cm before, 20.15 cm after.
    assert table4.rings[1].rise_length == pytest.approx(0.2015, abs=1e-4)
    assert table3.rings[1].rise_length == pytest.approx(0.2749, abs=2e-4)


# ------------------------------------------------------------------ structure
def _check_structure(plan):
    n = len(plan)
    assert plan.positions.shape == (n, 3) and plan.quaternions.shape == (n, 4)
    assert plan.kinds.dtype == np.uint8 and plan.trigger.dtype == bool
    assert plan.kinds[0] == APPROACH and plan.kinds[-1] == RETREAT
    assert np.array_equal(plan.trigger, plan.kinds == SCAN)
    R = tf.matrix_from_quat(plan.quaternions)
    # Right-handed frames with y = z x x.
    assert np.allclose(np.cross(R[:, :, 2], R[:, :, 0]), R[:, :, 1], atol=1e-9)
    # ADJUST: same position, new orientation; SCAN and RISE: pure translation along x (scan).
    for i in np.flatnonzero(plan.kinds == ADJUST):
        assert np.allclose(plan.positions[i], plan.positions[i - 1])
        assert tf.quat_angle_between(plan.quaternions[i], plan.quaternions[i - 1]) > 1e-3
    for i in np.flatnonzero((plan.kinds == SCAN) | (plan.kinds == RISE)):
        assert tf.quat_angle_between(plan.quaternions[i], plan.quaternions[i - 1]) < 1e-9
    for i in np.flatnonzero(plan.kinds == SCAN):
        d = plan.positions[i] - plan.positions[i - 1]
        assert np.allclose(d / np.linalg.norm(d), R[i][:, 0], atol=1e-9)
    total = 0.0
    for ring in plan.rings:
        sl = slice(ring.first_pose, ring.first_pose + ring.pose_count)
        assert np.all(plan.ring_index[sl] == ring.index)
        k = plan.kinds[sl]
        assert np.sum(k == ADJUST) == ring.postures
        seg = np.linalg.norm(np.diff(plan.positions[sl], axis=0), axis=1)
        assert seg.sum() == pytest.approx(ring.scan_length)
        assert ring.scan_length == pytest.approx(
            2 * ring.postures * ring.path_radius * math.tan(math.pi / ring.postures))
        total += ring.postures
    assert total == plan.posture_count


def test_structure_paper(table3, table4):
    _check_structure(table3)
    _check_structure(table4)


OTHER_CASINGS = [
    ConeCasing(0.40, 0.40, math.radians(3.0), 0.003),
    ConeCasing(0.60, 1.10, math.radians(15.0), 0.005),
    ConeCasing(0.45, 0.80, 0.0, 0.004),
    ConeCasing(0.80, 0.50, math.radians(30.0), 0.006),
]


@pytest.mark.parametrize('casing', OTHER_CASINGS)
@pytest.mark.parametrize('method', ['model', 'paper'])
def test_geometry_other_casings(casing, method):
    opts = PlanOptions(method=method, surfaces='both', ring_standoff='fixed',
                       deflection_angles=(math.radians(5.0),), check_band=False)
    plan = plan_scan(casing, SC, opts)
    _check_structure(plan)
    outer = [r for r in plan.rings if r.surface == 'outer']
    inner = [r for r in plan.rings if r.surface == 'inner']
    assert len(outer) == len(inner) >= 1
    # Laser band within [0.20, 0.40] over every linear move (real 3D geometry).
    report = check_band(plan)
    assert report.ok, report.message
    assert report.min_distance >= 0.20 and report.max_distance <= 0.40
    # Every ring start and every side midpoint (tangent point) is at the standoff along z,
    # and the pose's z axis is the wall normal there (foot point normal = -z).
    starts = np.array([r.first_pose for r in plan.rings])
    assert np.allclose(standoff_along_z(plan, starts), 0.30, atol=1e-9)
    scan_idx = np.flatnonzero(plan.kinds == SCAN)
    mids = 0.5 * (plan.positions[scan_idx] + plan.positions[scan_idx - 1])
    R = tf.matrix_from_quat(plan.quaternions[scan_idx])
    for surface in ('outer', 'inner'):
        sel = np.array([plan.rings[plan.ring_index[i]].surface == surface for i in scan_idx])
        full = sel & (np.linalg.norm(plan.positions[scan_idx] - plan.positions[scan_idx - 1],
                                     axis=1) > 0)
        foot = mids[full] + 0.30 * R[full][:, :, 2]
        r_foot = np.hypot(foot[:, 0], foot[:, 1])
        on_wall = casing.surface_radius(surface, foot[:, 2])
        # Half sides end at the tangent point; their midpoints are off it, so test full sides.
        lengths = np.linalg.norm(plan.positions[scan_idx] - plan.positions[scan_idx - 1],
                                 axis=1)[full]
        full_side = lengths > 0.75 * lengths.max()
        assert np.allclose(r_foot[full_side], on_wall[full_side], atol=1e-9)
        normal = casing.surface_normal(surface, np.arctan2(foot[:, 1], foot[:, 0]))
        assert np.allclose(-R[full][:, :, 2][full_side], normal[full_side], atol=1e-9)
    # Every scan pose is within the polygon's sagitta of the standoff along its z axis.
    d = standoff_along_z(plan, scan_idx)
    assert np.all(np.abs(d - 0.30) < 0.02)
    # Rings cover the whole generatrix with overlap (vertical field 0.275 m at the standoff).
    for rings in (outer, inner):
        s = np.array([r.height for r in rings]) / math.cos(casing.cone_angle)
        h = SC.field_height
        assert s[0] - h / 2 <= 0.0 and s[-1] + h / 2 >= casing.slant_height
        if len(s) > 1:
            assert np.all(np.diff(s) < h)
    # Consecutive rings of a wall connect by a rise along the generatrix of length Eq. 12.
    for rings in (outer, inner):
        for a, b in zip(rings[:-1], rings[1:]):
            assert plan.kinds[b.first_pose] == RISE
            d = plan.positions[b.first_pose] - plan.positions[a.first_pose + a.pose_count - 1]
            gen = np.array([math.sin(casing.cone_angle), 0.0, math.cos(casing.cone_angle)])
            assert np.linalg.norm(d) == pytest.approx(b.rise_length)
            assert np.allclose(d / np.linalg.norm(d), gen, atol=1e-9)
            assert b.rise_length == pytest.approx((b.height - a.height) /
                                                  math.cos(casing.cone_angle))
    # Inner rings: the scanner stays inside the bore.
    for i in range(len(plan)):
        ring = plan.rings[plan.ring_index[i]]
        if ring.surface == 'inner' and plan.kinds[i] in (SCAN, ADJUST, RISE):
            p = plan.positions[i]
            assert math.hypot(p[0], p[1]) < float(casing.inner_radius(p[2])) - 0.25


def test_uncompensated_rings_touch_and_overhang(table3):
    s = np.array([r.height for r in table3.rings]) / math.cos(BETA)
    assert np.allclose(np.diff(s), 0.275)
    assert s[-1] + 0.1375 > paper_casing().slant_height


def test_model_method_and_margin():
    """The paper's model: Eq. 10 bounds at the paper's standoff (ring_standoff 'fixed')."""
    plan = plan_scan(paper_casing(), SC, PlanOptions(method='model', ring_standoff='fixed'))
    g = [r.deflection_angle for r in plan.rings]
    assert np.allclose(np.degrees(g), [6.468, 6.795, 7.085], atol=2e-3)
    assert [r.postures for r in plan.rings] == [56, 53, 51]
    tighter = plan_scan(paper_casing(), SC,
                        PlanOptions(method='model', ring_standoff='fixed',
                                    deflection_margin=math.radians(1)))
    assert tighter.posture_count > plan.posture_count


def test_errors():
    cas = paper_casing(False)
    with pytest.raises(PlanningError, match='plan.method must be one of'):
        plan_scan(cas, SC, PlanOptions(method='nope'))
    with pytest.raises(PlanningError, match='one deflection angle per ring'):
        plan_scan(cas, SC, PlanOptions(deflection_angles=(0.1, 0.1)))
    with pytest.raises(PlanningError, match='laser field leaves'):
        plan_scan(cas, SC, PlanOptions(deflection_angles=(1.0, 1.0, 1.0)))
    with pytest.raises(PlanningError, match='does not fit inside'):
        plan_scan(ConeCasing(0.25, 0.5, 0.1, 0.004), SC,
                  PlanOptions(method='model', surfaces='inner', ring_standoff='fixed'))
    with pytest.raises(PlanningError, match='speed must be in'):
        plan_scan(cas, SC, PlanOptions(speed=0.0))
    with pytest.raises(PlanningError, match='paper table must be 3 or 4'):
        paper_options(5)
    with pytest.raises(PlanningError, match='ScannerModel'):
        plan_scan(cas, 'scanner', PlanOptions())


def test_scanner_changes_ring_layout():
    narrow = ScannerModel(field_height=0.15)
    plan = plan_scan(paper_casing(False), narrow,
                     PlanOptions(method='model', ring_standoff='fixed'))
    assert len(plan.rings) == math.ceil(0.6 / math.cos(BETA) / 0.15)


def test_exports(table4, tmp_path):
    text = rapid_module(table4)
    assert text.startswith('MODULE CasescanScan') and text.rstrip().endswith('ENDMODULE')
    assert 'PERS tooldata tScanner' in text and 'PERS wobjdata wCasing' in text
    assert 'CONST speeddata vScan := [40.00,' in text
    assert text.count('CONST robtarget p') == len(table4)
    n_scan = int(np.sum(table4.kinds == SCAN))
    assert text.count('SetDO doScanTrigger, 1;') == n_scan
    assert text.count('MoveL p') == len(table4) - 1
    # First robtarget: mm and (w, x, y, z).
    q = tf.quat_to_wxyz(table4.quaternions[0])
    p = table4.positions[0] * 1000
    assert f'[[{p[0]:.3f},{p[1]:.3f},{p[2]:.3f}],[{q[0]:.7f},' in text
    csv_text = poses_csv(table4)
    assert csv_text.count('\n') == len(table4) + 1
    js = poses_json(table4)
    assert '"posture_count": 182' in js
    for ext in ('mod', 'csv', 'json'):
        out = write_plan(table4, str(tmp_path / f'plan.{ext}'))
        assert (tmp_path / f'plan.{ext}').stat().st_size > 1000 and out.endswith(ext)
    with pytest.raises(ExportError, match='unknown export format'):
        write_plan(table4, str(tmp_path / 'plan.txt'))
    with pytest.raises(ExportError, match='does not exist'):
        write_plan(table4, str(tmp_path / 'nope' / 'plan.mod'))


def test_assemble_plan_standoff_per_ring():
    """assemble_plan(standoffs=...): ring geometry and rises follow each ring's standoff."""
    from casescan_planner.core.plan import assemble_plan, ring_specs
    casing = paper_casing(with_features=False)
    scanner = paper_scanner()
    options = PlanOptions(surfaces='both')
    specs, _ = ring_specs(casing, scanner, options)
    gammas = [math.radians(6.0)] * 3 + [math.radians(20.0)] * 3
    base = assemble_plan(casing, scanner, options, specs, gammas)
    aw = [0.30, 0.30, 0.28, 0.25, 0.25, 0.25]
    plan = assemble_plan(casing, scanner, options, specs, gammas, standoffs=aw)
    assert plan.scanner is scanner and len(plan) == len(base)
    cb, sb = math.cos(casing.cone_angle), math.sin(casing.cone_angle)
    for r, a in zip(plan.rings, aw):
        sign = 1.0 if r.surface == 'outer' else -1.0
        assert math.isclose(r.path_radius, r.radius + sign * a * cb)
        assert math.isclose(r.scanner_height, r.height - sign * a * sb)
        p0 = plan.positions[r.first_pose]
        assert math.isclose(math.hypot(p0[0], p0[1]), r.path_radius)
    # rises: along the generatrix where the standoff repeats, start pose to start pose else
    for k in (1, 2, 4, 5):
        r, prev = plan.rings[k], plan.rings[k - 1]
        d = plan.positions[r.first_pose] - plan.positions[prev.first_pose]
        assert math.isclose(r.rise_length, float(np.linalg.norm(d)), rel_tol=1e-9)
    assert plan.rings[1].rise_length == base.rings[1].rise_length
    assert check_band(plan).ok
    with pytest.raises(PlanningError, match='standoff'):
        assemble_plan(casing, scanner, options, specs, gammas, standoffs=[0.3] * 5)
    with pytest.raises(PlanningError, match='outside the scanner band'):
        assemble_plan(casing, scanner, options, specs, gammas, standoffs=[0.3] * 5 + [0.41])
