"""The certified stereo-camera test keeps exactly the points of the per-point test.

The oracle is the exact per-point test: one Embree occlusion query per camera and point
(``stereo_test='per_point'``, the model of the embreex reference backend). The certified
test (native backend) decides most camera rays without a query; on the same rays it must
keep the very same points, on the paper casing and on scenes built to defeat it: thin and
single-sided occluders, occluders just above the surface and next to the cameras, grazing
views, long and degenerate triangles, and every grid size (points on cell edges). With
``validate`` the kernel also queries Embree for every point and counts the certain
decisions Embree contradicts: that count must be zero.
"""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.scanner import ScannerModel
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.core.laser_backend import backend_types, LaserBackend
from casescan_scanner_sim.errors import LaserError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from laser_helpers import ring_poses  # noqa: E402


def run(ls, poses, method, seed=5, validate=False, batch=None):
    """Frames of ``poses`` with one stereo test (same rays for every call)."""
    ls.stereo_test = method
    ls.engine.validate = validate
    ls.engine.reset_totals()
    rng = np.random.default_rng(seed)
    batch = batch or len(poses)
    frames = []
    for a in range(0, len(poses), batch):
        frames += ls.scan_frames(poses[a:a + batch], rng=rng, phases=np.arange(a, a + len(
            poses[a:a + batch])) * 0.37 % 1.0)
    return frames, ls.camera_stats()


def assert_same_points(ls, poses, min_camera_rejects=1, **kw):
    """Certified and per-point keep the same points; validation finds no contradiction."""
    exact, _ = run(ls, poses, 'per_point', **kw)
    cert, st = run(ls, poses, 'certified', **kw)
    _, sv = run(ls, poses, 'certified', validate=True, **kw)
    for a, b in zip(exact, cert):
        assert a.rejects == b.rejects
        assert np.array_equal(a.points, b.points)
        assert np.array_equal(a.line, b.line)
    assert sv['mismatch'] == 0
    assert st['visible'] + st['hidden'] + st['unsure'] == st['tests']
    assert sum(f.rejects.camera for f in exact) >= min_camera_rejects
    return st


@pytest.fixture(scope='module')
def paper_scanner():
    """Native scanner on the paper casing with features (1 cm mesh)."""
    ls = LaserScanner(paper_casing(with_features=True).mesh(0.01), ScannerModel(),
                      backend='native', stereo_test='certified')
    assert ls.stereo_test == 'certified'
    return ls


def test_paper_ring_certified_equals_per_point_and_reference(paper_scanner):
    casing = paper_casing(with_features=True)
    poses = ring_poses(casing, 8)
    st = assert_same_points(paper_scanner, poses, min_camera_rejects=50)
    # most camera tests are decided without a ray query (a count, not a timing)
    assert st['unsure'] < 0.01 * st['tests'] and st['embree'] < 0.01 * st['tests']
    assert st['visible'] > 0.95 * st['tests'] and st['hidden'] > 0
    ref = LaserScanner(casing.mesh(0.01), ScannerModel(), backend='embreex')
    got, _ = run(paper_scanner, poses, 'certified')
    want = ref.scan_frames(poses, rng=np.random.default_rng(5),
                           phases=np.arange(len(poses)) * 0.37 % 1.0)
    for a, b in zip(want, got):
        assert a.rejects == b.rejects
        assert np.abs(a.points - b.points).max() < 1e-6


def plane_scene(size=0.6, n=48, wave=0.0, k=40.0):
    """A square surface at z = 0 (normal +z), ``n x n`` quads, optional waves (m, rad/m)."""
    m = trimesh.creation.box(extents=(size, size, 0.01))
    m.apply_translation((0.0, 0.0, -0.005))
    g = np.linspace(-size / 2, size / 2, n + 1)
    x, y = np.meshgrid(g, g)
    z = wave * np.sin(k * x) * np.cos(0.9 * k * y)
    v = np.c_[x.ravel(), y.ravel(), z.ravel()]
    i = np.arange(n * n).reshape(n, n) + np.arange(n)[:, None]
    f = np.r_[np.c_[i.ravel(), i.ravel() + 1, i.ravel() + n + 2],
              np.c_[i.ravel(), i.ravel() + n + 2, i.ravel() + n + 1]]
    return trimesh.Trimesh(v, f, process=False), m


def down_poses(k=6, height=0.3, tilt=0.0, step=0.0007):
    """Scanner poses looking down (-z) at the plane from ``height``, moving along x."""
    poses = np.tile(np.eye(4), (k, 1, 1))
    c, s = math.cos(tilt), math.sin(tilt)
    # scanner z = view direction, tilted about the scanner y axis
    z_s = np.array([s, 0.0, -c])
    x_s = np.array([c, 0.0, s])
    y_s = np.cross(z_s, x_s)
    for j in range(k):
        poses[j, :3, :3] = np.c_[x_s, y_s, z_s]
        poses[j, :3, 3] = -height * z_s + [step * j, 0.0, 0.0]
    return poses


def slab(center, extents, rotation=None):
    """A box occluder."""
    b = trimesh.creation.box(extents=extents)
    if rotation is not None:
        b.apply_transform(rotation)
    b.apply_translation(center)
    return b


def sheet(corners):
    """A single-sided, open quad (two triangles) through four corners."""
    return trimesh.Trimesh(np.asarray(corners, float), [[0, 1, 2], [0, 2, 3]], process=False)


def scanner_on(surface, occluders=(), **kw):
    return LaserScanner(surface, ScannerModel(), occluders=list(occluders),
                        backend='native', stereo_test='certified', **kw)


@pytest.mark.parametrize('name', ['thin plates', 'single-sided sheets', 'just above',
                                  'next to the cameras', 'steps and ribs', 'flipped faces',
                                  'grazing', 'wavy', 'long and degenerate'])
def test_adversarial_scenes(name):
    surf, _ = plane_scene()
    occ = []
    poses = down_poses()
    if name == 'thin plates':
        # 50 um plates at 0.5, 3 and 30 mm over parts of the field, edges across it
        occ = [slab((-0.05, 0.02, 0.0005), (0.06, 0.3, 5e-5)),
               slab((0.04, -0.03, 0.003), (0.05, 0.05, 5e-5)),
               slab((0.0, 0.08, 0.03), (0.3, 0.01, 5e-5))]
    elif name == 'single-sided sheets':
        # open sheets facing away from the cameras (their back faces must still block)
        occ = [sheet([(-0.1, -0.02, 0.01), (-0.1, 0.02, 0.01), (0.1, 0.02, 0.02),
                      (0.1, -0.02, 0.02)]),
               sheet([(0.02, -0.1, 0.004), (0.06, -0.1, 0.004), (0.06, 0.1, 0.004),
                      (0.02, 0.1, 0.004)][::-1])]
    elif name == 'just above':
        # a foil 30 um above the surface: above the camera rays' 20 um lift
        occ = [slab((0.0, 0.0, 4.5e-5), (0.04, 0.2, 3e-5)),
               slab((0.05, 0.05, 2.5e-5), (0.03, 0.03, 1e-5))]
    elif name == 'next to the cameras':
        # small plates 2-5 cm in front of the cameras: the nearest triangles
        occ = [slab((-0.1, 0.0, 0.27), (0.02, 0.02, 0.002)),
               slab((0.1, 0.03, 0.25), (0.01, 0.04, 0.002))]
    elif name == 'steps and ribs':
        # ribs 4 mm high and a step of 2 mm: concave corners, walls seen edge-on
        occ = []
        surf = trimesh.util.concatenate(
            [surf] + [slab((x, 0.0, 0.002), (0.003, 0.4, 0.004)) for x in (-0.06, 0.0, 0.05)]
            + [slab((-0.03, 0.09, 0.001), (0.3, 0.05, 0.002))])
    elif name == 'flipped faces':
        # the ribs of 'steps and ribs' with every other face wound the other way: the
        # measured side of a triangle is not the side its normal points to
        ribbed = trimesh.util.concatenate(
            [surf] + [slab((x, 0.0, 0.002), (0.003, 0.4, 0.004)) for x in (-0.06, 0.0, 0.05)]
            + [slab((-0.03, 0.09, 0.001), (0.3, 0.05, 0.002))])
        f = np.array(ribbed.faces)
        f[::2] = f[::2, ::-1]
        surf = trimesh.Trimesh(ribbed.vertices, f, process=False)
    elif name == 'grazing':
        # the surface seen at about 70 deg: camera rays graze the ribs' tops and the plane
        surf = trimesh.util.concatenate(
            [surf] + [slab((0.0, y, 0.0015), (0.4, 0.002, 0.003)) for y in (-0.04, 0.03)])
        poses = down_poses(tilt=math.radians(62.0))
    elif name == 'wavy':
        # egg-box waves of 1 cm, flanks up to 60 deg: the surface hides itself
        surf, _ = plane_scene(size=0.34, n=280, wave=0.003, k=600.0)
    elif name == 'long and degenerate':
        # two huge triangles (cut into pieces) and zero-area triangles in the occluder
        surf = trimesh.Trimesh([(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)],
                               [[0, 1, 2], [0, 2, 3]], process=False)
        bar = slab((0.0, 0.0, 0.006), (0.004, 0.5, 0.004))
        v = np.vstack([bar.vertices, [(0.0, 0.05, 0.01), (0.0, 0.05, 0.01), (0.01, 0.05, 0.01)]])
        f = np.vstack([bar.faces, [(8, 9, 10), (8, 8, 9)]])
        occ = [trimesh.Trimesh(v, f, process=False)]
    ls = scanner_on(surf, occ)
    assert_same_points(ls, poses, batch=3)


def test_every_grid_size_and_frame_grouping():
    """Points on cell edges: the same scene with every cell size and grouping."""
    surf, _ = plane_scene(n=64, wave=0.002)
    occ = [slab((0.0, 0.0, 0.004), (0.004, 0.3, 0.004)),
           slab((0.03, 0.05, 0.02), (0.05, 0.002, 0.002))]
    ls = scanner_on(surf, occ)
    poses = down_poses(k=8, step=0.002)
    ref, _ = run(ls, poses, 'per_point')
    for cell in (0.05, 0.31, 1.0, 1.7, 6.0):
        for spread in (0.0, 0.002, 0.02):
            ls.engine.cell_scale, ls.engine.group_spread = cell, spread
            got, st = run(ls, poses, 'certified', validate=True)
            assert st['mismatch'] == 0
            got, _ = run(ls, poses, 'certified')
            for a, b in zip(ref, got):
                assert a.rejects == b.rejects and np.array_equal(a.points, b.points)
    assert sum(f.rejects.camera for f in ref) > 20


def test_random_occluder_soups():
    """Random small triangles scattered between the surface and the cameras."""
    rng = np.random.default_rng(12)
    surf, _ = plane_scene(n=40, wave=0.001)
    for trial in range(3):
        n = 400
        c = rng.uniform([-0.15, -0.15, 0.0002], [0.15, 0.15, 0.05], (n, 3))
        tri = c[:, None, :] + rng.normal(0.0, 0.004, (n, 3, 3))
        soup = trimesh.Trimesh(tri.reshape(-1, 3), np.arange(3 * n).reshape(n, 3),
                               process=False)
        ls = scanner_on(surf, [soup])
        assert_same_points(ls, down_poses(k=4, step=0.003), batch=2)


def test_backends_implement_the_interface():
    surf, _ = plane_scene(n=4)
    for name, cls in backend_types().items():
        ls = LaserScanner(surf, ScannerModel(), backend=name)
        assert type(ls.engine) is cls and cls.name == name == ls.backend
        assert isinstance(ls.engine, LaserBackend)
        f = ls.scan_frame(down_poses(k=1)[0], 500, np.random.default_rng(0))
        assert len(f) > 300
    with pytest.raises(LaserError, match='needs the native backend'):
        LaserScanner(surf, ScannerModel(), backend='embreex').stereo_test = 'certified'
    with pytest.raises(LaserError, match='stereo_test'):
        LaserScanner(surf, ScannerModel(), stereo_test='fast')
