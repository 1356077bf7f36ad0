"""Unit tests of the report library on synthetic data (no ROS processes)."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from casescan_bringup.core import figures  # noqa: E402
from casescan_bringup.core.cloud import cloud_fields, cloud_problem  # noqa: E402
from casescan_bringup.core.coverage import (INNER, OUTER, STRAY, classify_points,  # noqa: E402
                                            wall_area)
from casescan_bringup.core.report import build_report, write_ply, write_report  # noqa: E402
from casescan_bringup.errors import ReportError  # noqa: E402
from helpers import PocketCone, SMALL, small_cone  # noqa: E402


def exact_points(casing, spacing=0.0007):
    """Points exactly on both walls, denser than the 1 mm design sampling."""
    return np.vstack([casing.sample_surface(s, spacing).points for s in ('outer', 'inner')])


def polar(points):
    return np.mod(np.arctan2(points[:, 1], points[:, 0]), 2 * math.pi), points[:, 2]


def test_perfect_sampling_gives_full_coverage_and_zero_thickness_error():
    casing = small_cone()
    report = build_report(exact_points(casing), casing)
    for surface in ('outer', 'inner'):
        cov = report.summary['coverage'][surface]
        assert cov['reconstruction_rate'] == pytest.approx(1.0, abs=1e-4)
        assert cov['uncovered_regions'] == 0
        assert cov['density_points_per_cm2'] > 100  # (1/0.07 cm)^2 ~ 204 points/cm^2
    stats = report.summary['thickness']['all_cells']
    assert stats['cells'] > 1000
    assert stats['max_abs_m'] < 1e-6
    assert report.summary['thickness']['measured_min_m'] == pytest.approx(0.004, abs=1e-6)


def test_known_hole_gives_its_area_fraction_and_extent():
    casing = small_cone()
    pts = exact_points(casing)
    theta, z = polar(pts)
    hole = (theta > 2.0) & (theta < 2.5) & (z > 0.04) & (z < 0.07)
    report = build_report(pts[~hole], casing)
    outer = report.walls['outer']
    r_mid = float(casing.outer_radius(0.055))
    full = 0.5 * r_mid * 0.03 / math.cos(casing.cone_angle)  # hole area, m^2
    shrunk = (0.5 * r_mid - 0.002) * (0.03 / math.cos(casing.cone_angle) - 0.002)
    area = wall_area(casing, 'outer')
    assert 1 - full / area - 1e-3 <= outer.rate <= 1 - shrunk / area + 1e-3
    assert len(outer.regions) == 1
    region = outer.regions[0]
    assert region.theta_start == pytest.approx(math.degrees(2.0), abs=3)
    assert region.theta_end == pytest.approx(math.degrees(2.5), abs=3)
    assert region.z_min == pytest.approx(0.04, abs=0.006)
    assert region.z_max == pytest.approx(0.07, abs=0.006)
    assert shrunk * 0.9 < region.area < full * 1.1


def test_hole_across_the_seam_is_one_region_that_wraps():
    casing = small_cone()
    pts = exact_points(casing)
    theta, z = polar(pts)
    hole = ((theta < 0.3) | (theta > 2 * math.pi - 0.3)) & (z > 0.02) & (z < 0.05)
    wall = build_report(pts[~hole], casing).walls['inner']
    assert len(wall.regions) == 1
    assert wall.regions[0].theta_start > 300 and wall.regions[0].theta_end < 30


def test_classification_by_mid_wall_radius_and_stray_points():
    casing = small_cone()
    z = np.array([0.05, 0.05, 0.05, 0.5])
    r_o, r_i = float(casing.outer_radius(0.05)), float(casing.inner_radius(0.05))
    r = np.array([r_o - 0.0005, r_i + 0.0005, r_o + 0.05, r_o])
    labels = classify_points(np.column_stack([r, np.zeros(4), z]), casing)
    assert labels.tolist() == [OUTER, INNER, STRAY, STRAY]


def test_thickness_with_a_pocket_matches_the_design():
    casing = PocketCone(**SMALL)
    report = build_report(exact_points(casing), casing)
    th = report.summary['thickness']
    assert th['measured_min_m'] == pytest.approx(0.004 - 0.0015, abs=2e-5)
    assert th['off_feature_edges']['max_abs_m'] < 1e-6
    assert th['all_cells']['cells'] > th['off_feature_edges']['cells']  # edge cells exist
    assert report.summary['coverage']['outer']['reconstruction_rate'] > 0.999
    # Against the plain cone the pocket floor is 1.5 mm away from the design: uncovered there.
    plain = build_report(exact_points(casing), small_cone())
    pocket_fraction = 1.0 / (2 * math.pi) * 0.04 / 0.1  # (1 rad x 40 mm) of (2 pi x 100 mm)
    rate = plain.summary['coverage']['outer']['reconstruction_rate']
    assert rate == pytest.approx(1 - pocket_fraction, abs=0.01)
    assert plain.summary['thickness']['all_cells']['max_abs_m'] > 0.001


def test_noisy_points_give_small_thickness_error():
    casing = small_cone()
    rng = np.random.default_rng(1)
    pts = exact_points(casing)
    pts = pts + rng.normal(0, 3e-5, pts.shape)
    stats = build_report(pts, casing).summary['thickness']['all_cells']
    assert abs(stats['mean_m']) < 5e-6
    assert stats['p95_abs_m'] < 3e-5


def test_bad_parameters_are_refused():
    casing = small_cone()
    with pytest.raises(ReportError, match='spacing'):
        build_report(np.zeros((1, 3)), casing, spacing=0)
    with pytest.raises(ReportError, match='tolerance'):
        build_report(np.zeros((1, 3)), casing, tolerance=float('nan'))
    with pytest.raises(ReportError, match='surfaces'):
        build_report(np.zeros((1, 3)), casing, surfaces=('side',))


def test_no_points_gives_zero_coverage_and_no_thickness():
    report = build_report(np.zeros((0, 3)), small_cone())
    assert report.summary['coverage']['outer']['reconstruction_rate'] == 0.0
    assert report.summary['coverage']['outer']['uncovered_regions'] == 1
    assert report.thickness is None


def test_figures_are_not_blank_and_sized(tmp_path):
    from helpers import plan_msg  # rclpy message, decoded as a subscriber would

    from casescan_planner.conversions import plan_from_msg

    casing = PocketCone(**SMALL)
    pts = exact_points(casing)
    theta, z = polar(pts)
    plan = plan_from_msg(plan_msg(SMALL))
    report = build_report(pts[~((theta > 4) & (theta < 5))], casing, plan=plan)
    files = write_report(report, tmp_path)
    for name in ('path_3d', 'coverage', 'thickness', 'thickness_deviation'):
        st = figures.image_stats(files[name])
        assert st['width'] >= 700 and st['height'] >= 400, (name, st)
        assert st['width'] <= 3000 and st['height'] <= 3000, (name, st)
        assert st['std'] > 0.05 and st['colours'] > 20 and st['non_white'] > 0.1, (name, st)
    summary = json.loads(files['summary'].read_text())
    assert summary['plan']['rings'] == 2
    text = files['markdown'].read_text()
    assert 'reconstruction rate outer' in text and 'coverage.png' in text


def test_ply_round_trip(tmp_path):
    import trimesh

    pts = np.random.default_rng(0).random((1000, 3))
    path = write_ply(tmp_path / 'c.ply', pts, np.arange(1000, dtype=np.float32))
    assert path.read_bytes().startswith(b'ply\nformat binary_little_endian 1.0\n')
    cloud = trimesh.load(path)
    np.testing.assert_allclose(np.asarray(cloud.vertices), pts.astype(np.float32), atol=1e-7)


class _Field:
    def __init__(self, name, offset, datatype, count=1):
        self.name, self.offset, self.datatype, self.count = name, offset, datatype, count


class _Cloud:
    def __init__(self, n, step=16, width=None, row_step=None, data_len=None):
        rec = np.zeros(n, dtype=[('x', '<f4'), ('y', '<f4'), ('z', '<f4'), ('i', '<f4')])
        rec['x'] = np.arange(n)
        rec['z'] = -np.arange(n)
        self.height, self.width = 1, n if width is None else width
        self.point_step = step
        self.row_step = step * n if row_step is None else row_step
        self.fields = [_Field('x', 0, 7), _Field('y', 4, 7), _Field('z', 8, 7)]
        self.is_bigendian = False
        raw = rec.tobytes()
        self.data = raw if data_len is None else raw[:data_len]


def test_cloud_layout_checks_and_field_extraction():
    good = _Cloud(10)
    assert cloud_problem(good) is None
    f = cloud_fields(good)
    np.testing.assert_array_equal(f['x'], np.arange(10))
    np.testing.assert_array_equal(f['z'], -np.arange(10))
    assert 'width' in cloud_problem(_Cloud(10, width=11))
    assert 'data has' in cloud_problem(_Cloud(10, data_len=100))
    assert 'point_step' in cloud_problem(_Cloud(10, step=8, row_step=160))
    with pytest.raises(ValueError, match='malformed'):
        cloud_fields(_Cloud(10, width=11))
