"""Tests of the native Embree laser kernel (casescan_scanner_sim.core.native).

The kernel must give the laser model's results (the numpy/embreex path is the
reference), independent of the thread count, and fail with clear errors.
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from casescan_planner.core.casing import paper_casing
from casescan_planner.core.scanner import ScannerModel
from casescan_scanner_sim.core import native
from casescan_scanner_sim.core.laser import LaserScanner
from casescan_scanner_sim.errors import LaserError, NativeError, SimError

sys.path.insert(0, str(Path(__file__).resolve().parent))
from laser_helpers import ring_poses  # noqa: E402

PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope='module')
def casing_mesh():
    """The paper casing with pockets, ribs and bosses, 1 cm mesh (about 50k faces)."""
    return paper_casing(with_features=True).mesh(0.01)


def run_python(code: str, **env) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter (the kernel's load state is per process)."""
    full = dict(os.environ)
    full.update(env)
    return subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          env=full, timeout=300)


def test_kernel_is_available_here():
    # the bootstrap builds it; a missing compiler would fail the bootstrap first
    assert native.available()
    assert os.path.exists(native.library_path(build=False))
    assert os.path.basename(native.embree_library()).startswith('libembree4')


def test_intersect_and_occluded_match_embreex(casing_mesh):
    rng = np.random.default_rng(0)
    n = 20000
    origins = (rng.uniform(-0.8, 0.8, (n, 3)) + [0.0, 0.0, 0.3]).astype(np.float32)
    targets = rng.uniform(-0.6, 0.6, (n, 3)) + [0.0, 0.0, 0.3]
    dirs = targets - origins
    dirs = (dirs / np.linalg.norm(dirs, axis=1, keepdims=True)).astype(np.float32)
    scene = rtcore_scene.EmbreeScene()
    TriangleMesh(scene, casing_mesh.vertices.astype(np.float32),
                 casing_mesh.faces.astype(np.int32))
    ref = scene.run(origins, dirs, output=1)
    ns = native.NativeScene([(casing_mesh.vertices, casing_mesh.faces)])
    for threads in (1, 2):
        got = ns.intersect(origins, dirs, n_threads=threads)
        hit = ref['geomID'] >= 0
        assert 0.3 < hit.mean() < 0.95
        assert np.array_equal(got['geomID'] >= 0, hit)
        assert np.array_equal(got['primID'][hit], ref['primID'][hit])
        assert np.allclose(got['tfar'][hit], ref['tfar'][hit], atol=1e-6)
        # geometric normals: both within float32 rounding of the exact face normal
        exact = casing_mesh.face_normals[ref['primID'][hit]]
        for res in (ref, got):
            ng = res['Ng'][hit] / np.linalg.norm(res['Ng'][hit], axis=1, keepdims=True)
            assert np.abs(np.abs(np.sum(ng * exact, axis=1)) - 1.0).max() < 1e-6
    # occlusion within a distance that cuts some rays before their hit
    occ_ref = scene.run(origins, dirs, dists=0.5, query='OCCLUDED') >= 0
    assert np.array_equal(ns.occluded(origins, dirs, 0.5, n_threads=2), occ_ref)
    per_ray = np.full(n, 0.5, np.float32)
    assert np.array_equal(ns.occluded(origins, dirs, per_ray), occ_ref)
    ns.close()
    with pytest.raises(NativeError):
        ns.intersect(origins, dirs)


@pytest.mark.parametrize('stereo_test', ['per_point', 'certified'])
def test_laser_frames_match_the_numpy_path(casing_mesh, stereo_test):
    casing = paper_casing(with_features=True)
    poses = ring_poses(casing, 6)
    scanner = ScannerModel()
    ref_ls = LaserScanner(casing_mesh, scanner, backend='embreex')
    nat_ls = LaserScanner(casing_mesh, scanner, backend='native', stereo_test=stereo_test)
    assert (ref_ls.backend, nat_ls.backend) == ('embreex', 'native')
    assert (ref_ls.stereo_test, nat_ls.stereo_test) == ('per_point', stereo_test)
    ref = ref_ls.scan_frames(poses, rng=np.random.default_rng(3), with_normals=True)
    got = nat_ls.scan_frames(poses, rng=np.random.default_rng(3), with_normals=True)
    camera_rejects = 0
    for a, b in zip(ref, got):
        assert len(a) > 5000
        assert a.rejects == b.rejects
        assert (a.ray_count, a.hit_count) == (b.ray_count, b.hit_count)
        assert np.array_equal(a.line, b.line)
        # the two BVHs may round a hit differently in the last float bit
        assert np.abs(a.points - b.points).max() < 1e-6
        assert np.abs(a.intensity - b.intensity).max() < 1e-4
        # geometric normals of small faces round differently by a few 1e-5 (see above)
        assert np.abs(a.normals - b.normals).max() < 5e-4
        camera_rejects += a.rejects.camera
    assert camera_rejects > 0            # the casing's features hide points from a camera
    if stereo_test == 'per_point':       # the same occlusion queries
        assert nat_ls.camera_rays == ref_ls.camera_rays
    else:                                # a few left to Embree
        assert 0 < nat_ls.camera_rays < 0.01 * ref_ls.camera_rays


def test_results_do_not_depend_on_threads(casing_mesh):
    poses = ring_poses(paper_casing(with_features=True), 4)
    out = []
    for threads in (1, 2, 5):
        ls = LaserScanner(casing_mesh, ScannerModel(), n_threads=threads)
        out.append(ls.scan_frames(poses, rng=np.random.default_rng(8)))
    for frames in out[1:]:
        for a, b in zip(out[0], frames):
            assert np.array_equal(a.points, b.points)
            assert np.array_equal(a.intensity, b.intensity)
            assert a.rejects == b.rejects


def test_occluders_and_switches(casing_mesh):
    casing = paper_casing(with_features=True)
    T = ring_poses(casing, 1)[0]
    plate = trimesh.creation.box(extents=(0.05, 0.05, 0.002))
    plate.apply_transform(T)
    plate.apply_translation(T[:3, 2] * 0.25)          # 0.25 m in front of the scanner
    for backend in ('embreex', 'native'):
        ls = LaserScanner(casing_mesh, ScannerModel(), occluders=[plate], backend=backend)
        f = ls.scan_frame(T, rng=np.random.default_rng(1))
        assert f.rejects.occluder > 50
        ls.measure_occluders = True
        g = ls.scan_frame(T, rng=np.random.default_rng(1))
        assert g.rejects.occluder == 0 and len(g) > len(f)
        ls.measure_occluders = False
        ls.check_cameras = False
        h = ls.scan_frame(T, rng=np.random.default_rng(1))
        assert h.rejects.camera == 0
    assert ls.cast(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))['geomID'].shape == (1,)


def test_disabled_kernel_falls_back_with_the_reason():
    code = ('from types import SimpleNamespace\n'
            'import trimesh\n'
            'from casescan_scanner_sim.core.laser import LaserScanner\n'
            'from casescan_scanner_sim.errors import LaserError\n'
            'from casescan_planner.core.scanner import ScannerModel\n'
            'm = trimesh.creation.box(extents=(1, 1, 0.01))\n'
            'ls = LaserScanner(m, ScannerModel())\n'
            'print(ls.backend, "|", ls.native_error)\n'
            'try:\n'
            '    LaserScanner(m, ScannerModel(), backend="native")\n'
            'except LaserError as exc:\n'
            '    print("refused:", exc)\n')
    res = run_python(code, CASESCAN_NATIVE='0')
    assert res.returncode == 0, res.stderr
    first, second = res.stdout.strip().splitlines()
    assert first.startswith('embreex |') and 'CASESCAN_NATIVE' in first
    assert second.startswith('refused: native laser backend unavailable')


def test_missing_compiler_is_a_clear_error(tmp_path):
    code = ('from casescan_scanner_sim.core import native\n'
            'from casescan_scanner_sim.errors import NativeError\n'
            'try:\n'
            '    native.load()\n'
            'except NativeError as exc:\n'
            '    print("error:", exc)\n'
            'print("available:", native.available())\n')
    res = run_python(code, CASESCAN_NATIVE_DIR=str(tmp_path), CC='no-such-cc')
    assert res.returncode == 0, res.stderr
    assert "error: no C compiler 'no-such-cc' on PATH" in res.stdout
    assert 'available: False' in res.stdout
    assert list(tmp_path.iterdir()) == []           # nothing half-written is left


def test_build_into_a_fresh_cache(tmp_path):
    res = subprocess.run([sys.executable, '-m', 'casescan_scanner_sim.core.native'],
                         capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, CASESCAN_NATIVE_DIR=str(tmp_path)))
    assert res.returncode == 0, res.stderr
    path = res.stdout.strip()
    assert os.path.dirname(path) == str(tmp_path) and os.path.isfile(path)
    assert [p.name for p in tmp_path.iterdir()] == [os.path.basename(path)]
    # the same source and Embree library give the same cached file name
    assert os.path.basename(path) == os.path.basename(native.library_path(build=False))


def test_bad_arguments_raise():
    assert issubclass(NativeError, SimError)
    with pytest.raises(NativeError, match='quality'):
        native.NativeScene([(np.zeros((3, 3)), np.array([[0, 1, 2]]))], quality='best')
    ns = native.NativeScene([(np.eye(3), np.array([[0, 1, 2]]))])
    with pytest.raises(NativeError, match='origins'):
        ns.intersect(np.zeros((4, 2)), np.zeros((4, 2)))
    with pytest.raises(NativeError, match='directions'):
        ns.occluded(np.zeros((4, 3)), np.zeros((3, 3)))
    with pytest.raises(LaserError, match='backend'):
        LaserScanner(trimesh.creation.box(), ScannerModel(), backend='gpu')


def test_source_ships_with_the_package():
    src = os.path.join(PKG_ROOT, 'casescan_scanner_sim', 'native', 'cs_embree.c')
    assert os.path.isfile(src)
    with open(os.path.join(PKG_ROOT, 'setup.py')) as f:
        assert "'native/*.c'" in f.read()
