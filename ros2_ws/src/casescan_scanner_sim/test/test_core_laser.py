"""Tests of the Embree laser scanner model (casescan_scanner_sim.core.laser)."""
import math
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from casescan_scanner_sim.core.laser import GOLDEN_STEP, LaserPattern, LaserScanner
from casescan_scanner_sim.errors import LaserError

R0 = 0.425
HEIGHT = 0.60
TAN_BETA = 1.0 / 8.0
BETA = math.atan(TAN_BETA)
WALL = 0.004
SIGMA = 3e-5


def scanner_model(**over):
    """Scanner numbers of SPEC section 1 (SI units)."""
    values = dict(standoff=0.30, standoff_min=0.20, standoff_max=0.40, field_width=0.25,
                  field_height=0.275, fan_angle=math.radians(45.0),
                  sector_angle=math.radians(50.0), accuracy=SIGMA, point_rate=480000.0)
    values.update(over)
    return SimpleNamespace(**values)


def cone_shell(sections=4096, n_z=8):
    """Closed 4 mm cone shell of the paper's size; facets within 0.2 um of the cone."""
    z = np.linspace(0.0, HEIGHT, n_z + 1)
    r_out = R0 + z * TAN_BETA
    r_in = r_out - WALL / math.cos(BETA)
    profile = np.concatenate([np.c_[r_out, z], np.c_[r_in[::-1], z[::-1]]])
    profile = np.vstack([profile, profile[:1]])
    return trimesh.creation.revolve(profile, sections=sections)


@pytest.fixture(scope='module')
def cone():
    return cone_shell()


def outer_signed_distance(p):
    """Signed distance (m) of points from the analytic outer cone, positive outside."""
    p = np.asarray(p, dtype=np.float64)
    r = np.hypot(p[:, 0], p[:, 1])
    return (r - (R0 + p[:, 2] * TAN_BETA)) * math.cos(BETA)


def pose_facing_cone(z_mid=0.3, azimuth=0.0, standoff=0.30):
    """Scanner pose looking at the outer wall along its inward normal (workpiece frame).

    x_s along the circumferential tangent (travel), y_s up the generatrix.
    """
    c, s = math.cos(azimuth), math.sin(azimuth)
    radial = np.array([c, s, 0.0])
    n_out = math.cos(BETA) * radial + np.array([0.0, 0.0, -math.sin(BETA)])
    y_s = math.sin(BETA) * radial + np.array([0.0, 0.0, math.cos(BETA)])
    z_s = -n_out
    x_s = np.cross(y_s, z_s)
    T = np.eye(4)
    T[:3, :3] = np.c_[x_s, y_s, z_s]
    T[:3, 3] = (R0 + z_mid * TAN_BETA) * radial + np.array([0.0, 0.0, z_mid]) + standoff * n_out
    return T


def to_scanner(T, p):
    R, o = T[:3, :3], T[:3, 3]
    return (np.asarray(p, dtype=np.float64) - o) @ R


def box(extents, center):
    m = trimesh.creation.box(extents=extents)
    m.apply_translation(center)
    return m


# ---------------------------------------------------------------- pattern

def test_rays_inside_field_unit_and_lines():
    ls = LaserScanner(box((1, 1, 0.01), (0, 0, 0.3)), scanner_model())
    rays = ls.rays_for_frame(8000, np.random.default_rng(0), 0.37)
    d = rays.directions
    assert d.shape == (8000, 3) and d.dtype == np.float32
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-6)
    assert np.all(d[:, 2] > 0)
    assert np.all(np.abs(d[:, 0] / d[:, 2]) <= math.tan(math.radians(22.5)) + 1e-6)
    assert np.all(np.abs(d[:, 1] / d[:, 2]) <= math.tan(math.radians(25.0)) + 1e-6)
    assert rays.line.dtype == np.uint16
    assert set(np.unique(rays.line)) <= set(range(ls.pattern.n_lines))
    assert ls.pattern.n_lines == 14
    # each ray lies on its laser plane: the normalised (u, v) of a line share m . (u, v)
    u = d[:, 0] / d[:, 2] / math.tan(math.radians(22.5))
    v = d[:, 1] / d[:, 2] / math.tan(math.radians(25.0))
    for k in np.unique(rays.line):
        ang = ls.pattern.family_angles[k // ls.pattern.lines_per_family]
        c = -math.sin(ang) * u[rays.line == k] + math.cos(ang) * v[rays.line == k]
        assert np.ptp(c) < 1e-5


def test_consecutive_frames_fill_the_field():
    ls = LaserScanner(box((1, 1, 0.01), (0, 0, 0.3)), scanner_model())
    rng = np.random.default_rng(1)
    cells = np.zeros((60, 60), dtype=bool)
    single = None
    for k in range(120):
        d = ls.rays_for_frame(8000, rng, (k * GOLDEN_STEP) % 1.0).directions
        u = d[:, 0] / d[:, 2] / math.tan(math.radians(22.5))
        v = d[:, 1] / d[:, 2] / math.tan(math.radians(25.0))
        iu = np.clip(((u + 1) / 2 * 60).astype(int), 0, 59)
        iv = np.clip(((v + 1) / 2 * 60).astype(int), 0, 59)
        cells[iu, iv] = True
        if k == 0:
            single = cells.mean()
    assert single < 0.5           # one frame is a sparse set of lines ...
    assert cells.all()            # ... consecutive frames cover the whole field


def test_rates_and_frame_points():
    ls = LaserScanner(box((1, 1, 0.01), (0, 0, 0.3)), scanner_model())
    assert ls.frame_points == 8000
    assert ls.points_per_frame(120000.0) == 2000
    with pytest.raises(LaserError):
        ls.points_per_frame(1e6)


# ---------------------------------------------------------------- accuracy

def test_points_on_cone_with_noise_statistics(cone):
    ls = LaserScanner(cone, scanner_model())
    T = pose_facing_cone()
    rng = np.random.default_rng(2)
    frames = ls.scan_frames(np.repeat(T[None], 12, axis=0), rng=rng, with_normals=True)
    pts = np.concatenate([f.points for f in frames])
    assert pts.shape[0] > 80000
    sd = outer_signed_distance(pts)
    # normal distance: the along-ray noise projected on the normal (|cos i| >= 0.85 here)
    assert abs(sd.mean()) < 6e-7
    assert 0.9 * SIGMA < sd.std() < 1.1 * SIGMA
    # along-ray residual has exactly sigma
    nrm = np.concatenate([f.normals for f in frames]).astype(np.float64)
    ray = pts - T[:3, 3]
    ray /= np.linalg.norm(ray, axis=1)[:, None]
    cos_i = np.abs(np.einsum('ij,ij->i', ray, nrm))
    along = sd / cos_i
    assert abs(along.std() / SIGMA - 1.0) < 0.03
    # inside the field and the depth band (scanner frame)
    ps = to_scanner(T, pts)
    assert np.all(ps[:, 2] >= 0.20) and np.all(ps[:, 2] <= 0.40)
    assert np.all(np.abs(ps[:, 0] / ps[:, 2]) <= math.tan(math.radians(22.5)) + 1e-6)
    assert np.all(np.abs(ps[:, 1] / ps[:, 2]) <= math.tan(math.radians(25.0)) + 1e-6)
    # stats bookkeeping
    for f in frames:
        assert f.ray_count == 8000
        assert f.ray_count == len(f) + f.rejects.total()
        assert f.points.dtype == np.float32 and f.intensity.dtype == np.float32
        assert np.all(f.intensity > 0)


def test_noise_off_is_exact(cone):
    ls = LaserScanner(cone, scanner_model())
    f = ls.scan_frame(pose_facing_cone(z_mid=0.25, azimuth=1.0), rng=np.random.default_rng(3),
                      noise=False)
    assert len(f) > 7000
    assert np.max(np.abs(outer_signed_distance(f.points))) < 1e-6


def test_intensity_falls_with_incidence_and_range():
    plate = box((2.0, 2.0, 0.01), (0.0, 0.0, 0.305))
    ls = LaserScanner(plate, scanner_model())
    f = ls.scan_frame(np.eye(4), rng=np.random.default_rng(4), noise=False)
    p = f.points.astype(np.float64)
    rng_ = np.linalg.norm(p, axis=1)
    cos_i = p[:, 2] / rng_
    assert np.allclose(f.intensity, cos_i * (0.30 / rng_) ** 2, rtol=1e-4)


# ---------------------------------------------------------------- rejections

def test_no_points_outside_the_depth_band(cone):
    ls = LaserScanner(cone, scanner_model())
    far = ls.scan_frame(pose_facing_cone(standoff=0.55), rng=np.random.default_rng(5))
    assert len(far) == 0 and far.rejects.miss == far.ray_count
    near = ls.scan_frame(pose_facing_cone(standoff=0.12), rng=np.random.default_rng(5))
    assert len(near) == 0 and near.hit_count > 0
    assert near.rejects.band == near.hit_count


def test_occluder_blocks_and_is_not_measured(cone):
    T = pose_facing_cone()
    plate = box((0.6, 0.6, 0.005), (0.0, 0.0, 0.15))
    plate.apply_transform(T)
    ls = LaserScanner(cone, scanner_model(), occluders=[plate])
    f = ls.scan_frame(T, rng=np.random.default_rng(6))
    assert len(f) == 0
    assert f.rejects.occluder > 0.99 * f.ray_count
    free = LaserScanner(cone, scanner_model()).scan_frame(T, rng=np.random.default_rng(6))
    assert len(free) > 7000


def test_incidence_limit_on_tilted_plane():
    # plate tilted 40 deg about y: incidence runs from ~17 to ~63 deg across the field;
    # limit 50 deg
    tilt = math.radians(40.0)
    plate = trimesh.creation.box(extents=(3.0, 3.0, 0.002))
    R = np.eye(4)
    R[:3, :3] = trimesh.transformations.rotation_matrix(tilt, [0, 1, 0])[:3, :3]
    plate.apply_transform(R)
    plate.apply_translation((0.0, 0.0, 0.25))
    n = R[:3, 2]
    limit = math.radians(50.0)
    ls = LaserScanner(plate, scanner_model(), max_incidence=limit, check_cameras=False)
    f = ls.scan_frame(np.eye(4), rng=np.random.default_rng(7), noise=False)
    p = f.points.astype(np.float64)
    d = p / np.linalg.norm(p, axis=1)[:, None]
    inc = np.arccos(np.abs(d @ n))
    assert len(f) > 100 and f.rejects.incidence > 100
    assert np.all(inc <= limit + 1e-4)
    assert inc.max() > limit - math.radians(1.0)        # the limit, not something tighter
    # every rejected ray would have hit beyond the limit: kept + rejected = all hits
    assert f.hit_count == len(f) + f.rejects.incidence + f.rejects.band
    wide = LaserScanner(plate, scanner_model(), max_incidence=math.radians(70.0),
                        check_cameras=False)
    assert len(wide.scan_frame(np.eye(4), rng=np.random.default_rng(7), noise=False)) > len(f)


def step_scene():
    """Plate at z = 0.30 facing the scanner, with a 30 mm rib at x in [0, 10 mm]."""
    plate = box((0.6, 0.6, 0.01), (0.0, 0.0, 0.305))
    rib = box((0.01, 0.6, 0.03), (0.005, 0.0, 0.285))
    return trimesh.util.concatenate([plate, rib])


def test_camera_occlusion_behind_a_rib():
    mesh = step_scene()
    rng = np.random.default_rng(8)
    ls = LaserScanner(mesh, scanner_model(), camera_baseline=0.2, camera_axis='x')
    nocam = LaserScanner(mesh, scanner_model(), check_cameras=False)
    T = np.eye(4)
    pts = np.concatenate([f.points for f in ls.scan_frames(np.repeat(T[None], 8, 0), rng=rng,
                                                           noise=False)])
    raw = np.concatenate([f.points for f in nocam.scan_frames(np.repeat(T[None], 8, 0),
                                                              rng=rng, noise=False)])
    on_plate = np.abs(pts[:, 2] - 0.30) < 1e-4
    raw_plate = np.abs(raw[:, 2] - 0.30) < 1e-4
    # laser lights the plate right of the rib from x = 11.1 mm; the camera at x = -0.1 m
    # sees it only from x = 22.2 mm (similar triangles, rib top at z = 0.27)
    shadow = (pts[:, 0] > 0.0115) & (pts[:, 0] < 0.0218) & on_plate
    raw_shadow = (raw[:, 0] > 0.0115) & (raw[:, 0] < 0.0218) & raw_plate
    assert raw_shadow.sum() > 50
    assert shadow.sum() == 0
    # and mirrored on the left of the rib (camera at x = +0.1 m, rib face at x = 0)
    left = (pts[:, 0] < -0.0015) & (pts[:, 0] > -0.0098) & on_plate
    raw_left = (raw[:, 0] < -0.0015) & (raw[:, 0] > -0.0098) & raw_plate
    assert raw_left.sum() > 50 and left.sum() == 0
    # points clear of the shadows are kept
    assert np.count_nonzero((pts[:, 0] > 0.025) & on_plate) > 1000
    f = ls.scan_frame(T, rng=rng)
    assert f.rejects.camera > 0


# ---------------------------------------------------------------- coverage

def test_sweep_covers_patch_at_1mm(cone):
    ls = LaserScanner(cone, scanner_model())
    rng = np.random.default_rng(9)
    v, rate = 0.04, 60.0
    n_frames = 150                                     # 0.1 m of travel
    z_mid = 0.3
    r_mid = R0 + z_mid * TAN_BETA + 0.30 * math.cos(BETA)   # radius of the scanner path
    poses = []
    for k in range(n_frames):
        s = -0.05 + v * k / rate                       # arc length travelled at the standoff
        poses.append(pose_facing_cone(z_mid=z_mid, azimuth=s / r_mid))
    frames = ls.scan_frames(np.array(poses), rng=rng)
    pts = np.concatenate([f.points for f in frames]).astype(np.float64)
    arc = np.arctan2(pts[:, 1], pts[:, 0]) * (R0 + z_mid * TAN_BETA)
    gen = (pts[:, 2] - z_mid) / math.cos(BETA)         # along the generatrix
    # patch 60 mm (arc) x 200 mm (generatrix) in 1 mm cells, under the swath
    ia = np.floor((arc + 0.03) / 1e-3).astype(int)
    ig = np.floor((gen + 0.10) / 1e-3).astype(int)
    ok = (ia >= 0) & (ia < 60) & (ig >= 0) & (ig < 200)
    cells = np.zeros((60, 200), dtype=bool)
    cells[ia[ok], ig[ok]] = True
    assert cells.mean() >= 0.99
    # a stationary scanner with a frozen pattern does not cover it: the test discriminates
    still = ls.scan_frames(np.repeat(poses[75][None], n_frames, 0), rng=rng,
                           phases=[0.0] * n_frames)
    sp = np.concatenate([f.points for f in still]).astype(np.float64)
    arc = np.arctan2(sp[:, 1], sp[:, 0]) * (R0 + z_mid * TAN_BETA)
    gen = (sp[:, 2] - z_mid) / math.cos(BETA)
    ia = np.floor((arc + 0.03) / 1e-3).astype(int)
    ig = np.floor((gen + 0.10) / 1e-3).astype(int)
    ok = (ia >= 0) & (ia < 60) & (ig >= 0) & (ig < 200)
    still_cells = np.zeros((60, 200), dtype=bool)
    still_cells[ia[ok], ig[ok]] = True
    assert still_cells.mean() < 0.5


# ---------------------------------------------------------------- API

def test_batched_frames_match_single_frames(cone):
    poses = np.stack([pose_facing_cone(), pose_facing_cone(azimuth=0.05),
                      pose_facing_cone(z_mid=0.35)])
    phases = [0.1, 0.6, 0.9]
    batch = LaserScanner(cone, scanner_model(), n_threads=2).scan_frames(
        poses, rng=np.random.default_rng(10), noise=False, phases=phases)
    single = LaserScanner(cone, scanner_model(), n_threads=1)
    rng = np.random.default_rng(10)
    for T, ph, fb in zip(poses, phases, batch):
        fs = single.scan_frame(T, rng=rng, noise=False, phase=ph)
        assert len(fs) > 7000
        assert np.array_equal(fs.points, fb.points)
        assert np.array_equal(fs.line, fb.line)
        assert fs.rejects == fb.rejects
    # frames differ from each other (poses and phases are used per frame)
    assert not np.array_equal(batch[0].points[:100], batch[1].points[:100])


def test_cast_wrapper_hits_plane():
    ls = LaserScanner(box((1, 1, 0.01), (0, 0, 0.305)), scanner_model())
    o = np.zeros((3, 3))
    d = np.array([[0, 0, 1.0], [0, 0, -1.0], [0.6, 0, 0.8]])
    res = ls.cast(o, d)
    assert list(res['geomID']) == [0, -1, 0]
    assert res['tfar'][0] == pytest.approx(0.30, abs=1e-6)
    assert res['tfar'][2] == pytest.approx(0.30 / 0.8, abs=1e-6)
    limited = ls.cast(o, d, tfar=np.full(3, 0.2))
    assert list(limited['geomID']) == [-1, -1, -1]


def test_bad_input_raises_laser_error():
    plate = box((1, 1, 0.01), (0, 0, 0.305))
    with pytest.raises(LaserError):
        LaserScanner(plate, scanner_model(standoff_min=0.5))
    with pytest.raises(LaserError):
        LaserScanner(plate, SimpleNamespace(standoff=0.3))
    with pytest.raises(LaserError):
        LaserScanner(trimesh.Trimesh(), scanner_model())
    with pytest.raises(LaserError):
        LaserScanner(plate, scanner_model(), camera_axis='z')
    with pytest.raises(LaserError):
        LaserScanner(plate, scanner_model(), pattern=LaserPattern((), 7))
    ls = LaserScanner(plate, scanner_model())
    with pytest.raises(LaserError):
        ls.scan_frame(np.eye(3))
    with pytest.raises(LaserError):
        ls.scan_frame(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(LaserError):
        ls.rays_for_frame(-1, np.random.default_rng(0))
    empty = ls.scan_frame(np.eye(4), n_points=0)
    assert len(empty) == 0 and empty.ray_count == 0


def test_batched_rib_scene_matches_single_frames_and_threads():
    # camera test with a different pose per frame inside one batch (per-frame cameras)
    mesh = step_scene()
    poses = np.repeat(np.eye(4)[None], 3, axis=0)
    poses[1, :3, 3] = (0.004, 0.0, 0.0)
    poses[2, :3, 3] = (-0.006, 0.01, 0.0)
    phases = [0.2, 0.5, 0.8]
    batch = LaserScanner(mesh, scanner_model(), n_threads=2).scan_frames(
        poses, rng=np.random.default_rng(11), noise=False, phases=phases)
    single = LaserScanner(mesh, scanner_model(), n_threads=1)
    rng = np.random.default_rng(11)
    for T, ph, fb in zip(poses, phases, batch):
        fs = single.scan_frame(T, rng=rng, noise=False, phase=ph)
        assert fs.rejects.camera > 0
        assert np.array_equal(fs.points, fb.points)
        assert np.array_equal(fs.intensity, fb.intensity)
        assert fs.rejects == fb.rejects and fs.hit_count == fb.hit_count
        assert fb.ray_count == len(fb) + fb.rejects.total()


def test_noisy_frames_do_not_depend_on_threads(cone):
    poses = np.stack([pose_facing_cone(), pose_facing_cone(azimuth=0.02)])
    one = LaserScanner(cone, scanner_model(), n_threads=1).scan_frames(
        poses, rng=np.random.default_rng(12), with_normals=True)
    two = LaserScanner(cone, scanner_model(), n_threads=2).scan_frames(
        poses, rng=np.random.default_rng(12), with_normals=True)
    for f1, f2 in zip(one, two):
        assert np.array_equal(f1.points, f2.points)
        assert np.array_equal(f1.normals, f2.normals)
        assert np.array_equal(f1.line, f2.line)
        assert f1.rejects == f2.rejects


def test_rays_for_frame_consumes_rng_like_scan_frames():
    plate = box((2.0, 2.0, 0.01), (0.0, 0.0, 0.305))
    ls = LaserScanner(plate, scanner_model(), check_cameras=False)
    rng = np.random.default_rng(13)
    rays = [ls.rays_for_frame(3000, rng, ph) for ph in (0.1, 0.7)]
    frames = ls.scan_frames(np.repeat(np.eye(4)[None], 2, 0), 3000,
                            np.random.default_rng(13), noise=False, phases=[0.1, 0.7])
    for r, f in zip(rays, frames):
        assert len(f) == 3000                   # every ray hits the plate at normal-ish incidence
        d = r.directions.astype(np.float64)
        expected = d * (0.30 / d[:, 2])[:, None]
        assert np.allclose(f.points, expected, atol=2e-6)
        assert np.array_equal(f.line, r.line)


def test_measure_occluders_counts_their_points(cone):
    T = pose_facing_cone()
    plate = box((0.6, 0.6, 0.005), (0.0, 0.0, 0.25))
    plate.apply_transform(T)
    ls = LaserScanner(cone, scanner_model(), occluders=[plate], measure_occluders=True)
    f = ls.scan_frame(T, rng=np.random.default_rng(14), noise=False)
    assert len(f) > 7000 and f.rejects.occluder == 0
    assert f.ray_count == len(f) + f.rejects.total()
    # the points lie on the occluder's near face (scanner depth 0.2475 m)
    assert np.allclose(to_scanner(T, f.points)[:, 2], 0.2475, atol=1e-5)
