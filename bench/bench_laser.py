#!/usr/bin/env python3
"""Benchmark of the Embree laser scanner model (casescan_scanner_sim.core.laser).

Scans the paper's casing (``casescan_planner.core.casing.paper_casing``) along a ring of
the outer wall at the scan speed 0.04 m/s with 60 frames/s at the full 480,000 points/s
(8,000 rays per frame), and prints one table whose lines are all measured in the same
run, interleaved round by round (best of ``--repeat``), on the very same rays:

* raw casts: the pipeline's primary rays (same jitter, poses, phases, ``tfar`` bound and
  batches of ``--batch`` frames), closest hit, through embreex (``scene.run``, 1 thread
  and split over 2 threads) and through the native kernel on the pipeline's own scene
  (``NativeScene.intersect`` on 1 and 2 threads);
* embree floor: every Embree query the full pipeline makes (primary rays and the camera
  occlusion rays), cast raw on 2 native threads, i.e. the pipeline minus everything else;
* the full pipeline (cast + incidence + depth band + noise + stereo camera visibility +
  PointCloud2 packing of every frame) on the native backend, per frame, in batches of
  ``--batch`` and of 30 frames (the simulator's batch), with the certified stereo test and
  with the exact per-point test (one Embree occlusion query per camera and point), without
  the camera test, and the same pipeline on the embreex backend (numpy around embreex).

Then the laser row of issue 17: certified vs per-point, ms/frame, x real time and their
ratio, the differences between their kept points (must be 0), the certain decisions that a
validating run finds contradicted by Embree (must be 0), the fraction of camera tests left to
Embree and the CPU time of the certified test by phase.

Ratios: ``sim/wall`` = simulated time / wall time (goal >= 10); ``vs emb2``/``vs nat2``
= a line's throughput over the raw embreex / raw native cast on 2 threads (goal >= 0.70);
``vs floor`` = over the embree floor. Then cost vs mesh size (about 10k, 100k, 500k and
1M triangles) and vs point rate. ``--profile`` prints a cProfile of the batched pipeline.

Run: ``source setup.sh && python bench/bench_laser.py [--quick] [--batch K] [--profile]``.
"""
from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Dict, List, Tuple

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('casescan_scanner_sim', 'casescan_planner'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

from casescan_planner.core.casing import paper_casing  # noqa: E402
from casescan_planner.core.scanner import ScannerModel  # noqa: E402
from casescan_scanner_sim.core.laser import GOLDEN_STEP, LaserScanner  # noqa: E402
from casescan_scanner_sim.core.pointcloud import pack, to_bytes  # noqa: E402

FRAME_RATE = 60.0
SPEED = 0.04
STANDOFF = 0.30
#: Frames per scan_frames call of the simulator's executor (ExecutorOptions.batch_frames).
EXECUTOR_BATCH = 30


def ring_poses(casing, n_frames: int, z_mid: float = 0.30) -> np.ndarray:
    """Scanner poses along a ring of the outer wall at the scan speed, workpiece frame.

    :returns: ``(n_frames, 4, 4)`` poses; x_s tangent (travel), y_s up the generatrix,
        z_s along the inward wall normal, origin at the standoff.
    """
    beta = casing.cone_angle
    r_surf = float(casing.outer_radius(np.array([z_mid]))[0])
    r_path = r_surf + STANDOFF * math.cos(beta)
    poses = np.empty((n_frames, 4, 4))
    for k in range(n_frames):
        az = SPEED * k / FRAME_RATE / r_path
        radial = np.array([math.cos(az), math.sin(az), 0.0])
        n_out = math.cos(beta) * radial - np.array([0.0, 0.0, math.sin(beta)])
        y_s = math.sin(beta) * radial + np.array([0.0, 0.0, math.cos(beta)])
        z_s = -n_out
        poses[k] = np.eye(4)
        poses[k, :3, :3] = np.c_[np.cross(y_s, z_s), y_s, z_s]
        poses[k, :3, 3] = r_surf * radial + np.array([0.0, 0.0, z_mid]) + STANDOFF * n_out
    return poses


def timed(fns: Dict[str, Callable[[], None]], repeat: int = 5) -> Dict[str, float]:
    """Return the best wall time (s) of ``repeat`` runs of each function.

    The functions are run in interleaved rounds (all of them once per round), so that
    load from other processes affects every line of a table alike.
    """
    best = {name: math.inf for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def phases(first: int, k: int) -> np.ndarray:
    """Return the line phases of frames ``first .. first + k - 1`` (golden sequence)."""
    return (np.arange(first, first + k) * GOLDEN_STEP) % 1.0


class RecordingScene:
    """Stand-in for the scanner's Embree scene that records every query (to replay raw)."""

    def __init__(self, scene) -> None:
        """Wrap ``scene``."""
        self.scene = scene
        self.calls: List[tuple] = []

    def run(self, origins, directions, dists=None, query='INTERSECT', output=None):
        """Record the query's input arrays, then run it."""
        d = dists.copy() if isinstance(dists, np.ndarray) else dists
        self.calls.append((origins.copy(), directions.copy(), d, query, output))
        return self.scene.run(origins, directions, dists=dists, query=query, output=output)


def batch_rays(ls: LaserScanner, poses: np.ndarray, n: int, batch: int, seed: int
               ) -> List[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Return the pipeline's primary rays per batch of frames: origins, directions, tfar.

    Same rays as ``scan_frames`` casts with ``np.random.default_rng(seed)`` and the
    phases of :func:`phases` (same jitter, same pose, same ``tfar = standoff_max / z``
    bound), one float32 array per batch.
    """
    rng = np.random.default_rng(seed)
    out = []
    for a in range(0, len(poses), batch):
        Ts = poses[a:a + batch]
        k = len(Ts)
        ph = phases(a, k)
        ds, _, counts = ls._sample_pattern(n, rng.random((k, n)), ph)
        if ls.accuracy > 0:
            rng.standard_normal(int(counts.sum()), dtype=np.float32)   # keep streams aligned
        dw = np.concatenate([ds[i * n:(i + 1) * n] @ T[:3, :3].T.astype(np.float32)
                             for i, T in enumerate(Ts)])
        o = np.repeat(Ts[:, :3, 3].astype(np.float32), n, axis=0)
        tfar = (np.float32(ls.standoff_max) / ds[:, 2]).astype(np.float32)
        out.append((np.ascontiguousarray(o), np.ascontiguousarray(dw), tfar))
    return out


def measure(ls: LaserScanner, ref: LaserScanner, poses: np.ndarray, n: int, batch: int,
            pool: ThreadPoolExecutor, repeat: int = 5, extra: bool = True
            ) -> Dict[str, float]:
    """Wall time per frame (s) of the raw casts and the pipeline variants, interleaved.

    ``ls`` is the pipeline on the native backend, ``ref`` the same mesh on the embreex
    backend (the numpy/embreex pipeline of earlier versions, and the embreex scene of the
    raw embreex baseline). Raw lines cast exactly the pipeline's primary rays (same
    batching, same ``tfar``); ``embree floor`` casts raw, on two native threads, every
    Embree query the pipeline makes (primary rays and the camera occlusion rays).
    """
    rays = batch_rays(ls, poses, n, batch, seed=1)
    scene = ref.engine.scene     # embreex
    nat = ls.engine.scene        # the pipeline's own native scene
    nf = len(poses)

    def raw1() -> None:
        for o, d, t in rays:
            scene.run(o, d, dists=t.copy(), output=1)

    def raw2() -> None:
        def half(i: int) -> None:
            for o, d, t in rays:
                h = len(o) // 2
                s = slice(0, h) if i == 0 else slice(h, len(o))
                scene.run(o[s], d[s], dists=t[s].copy(), output=1)
        list(pool.map(half, (0, 1)))

    def native_raw(threads: int) -> Callable[[], None]:
        def run() -> None:
            for o, d, t in rays:
                nat.intersect(o, d, t, n_threads=threads)
        return run

    rec = RecordingScene(scene)
    ref.engine.scene = rec
    rng = np.random.default_rng(1)
    for a in range(0, nf, batch):
        k = len(poses[a:a + batch])
        ref.scan_frames(poses[a:a + batch], n, rng, phases=phases(a, k))
    ref.engine.scene = scene
    camera_calls = [c for c in rec.calls if c[3] == 'OCCLUDED']

    def floor() -> None:
        native_raw(2)()
        for o, d, t, _, _ in camera_calls:
            nat.occluded(o, d, t, n_threads=2)

    def full_single() -> None:
        rng = np.random.default_rng(1)
        for a, T in enumerate(poses):
            f = ls.scan_frame(T, n, rng, phase=float(phases(a, 1)[0]))
            to_bytes(pack(f.points, f.intensity, f.line))

    def full_batched(scanner: LaserScanner, cameras: bool, k: int = batch,
                     stereo: str = 'certified') -> Callable[[], None]:
        def run() -> None:
            scanner.check_cameras = cameras
            if scanner.backend == 'native':
                scanner.stereo_test = stereo
            rng = np.random.default_rng(1)
            for a in range(0, nf, k):
                kk = len(poses[a:a + k])
                for f in scanner.scan_frames(poses[a:a + k], n, rng, phases=phases(a, kk)):
                    to_bytes(pack(f.points, f.intensity, f.line))
            scanner.check_cameras = True
            if scanner.backend == 'native':
                scanner.stereo_test = 'certified'
        return run

    fns = {'raw embreex cast, 1 thread': raw1,
           'raw embreex cast, 2 threads': raw2,
           'raw native cast, 1 thread': native_raw(1),
           'raw native cast, 2 threads': native_raw(2),
           'embree floor (all rays, 2 thr)': floor}
    if extra:
        fns['scan_frame (per frame) + pack'] = full_single
    batches = [batch] + ([EXECUTOR_BATCH] if extra and nf >= EXECUTOR_BATCH
                         and batch != EXECUTOR_BATCH else [])
    for k in batches:
        fns[f'scan_frames {k} + pack'] = full_batched(ls, True, k)
        fns[f'exact per-point, {k} + pack'] = full_batched(ls, True, k, 'per_point')
    fns[f'no camera test, {batch} + pack'] = full_batched(ls, False)
    if extra:
        fns[f'embreex backend, {batch} + pack'] = full_batched(ref, True)
    res = {name: dt / nf for name, dt in timed(fns, repeat).items()}
    points = sum(len(f) for f in ls.scan_frames(poses[:batch], n, np.random.default_rng(2)))
    res['_points_per_frame'] = points / min(batch, nf)
    res['_camera_rays_per_frame'] = sum(len(c[0]) for c in camera_calls) / nf
    return res


def certified_counts(ls: LaserScanner, poses: np.ndarray, n: int, batch: int
                     ) -> Dict[str, float]:
    """Compare the certified stereo test with the exact per-point test on the same rays.

    :returns: ``differences`` (rays whose outcome differs between the two), ``mismatch``
        (certain decisions Embree contradicts, from a validating run), the camera tests per
        frame, the fraction of them left to Embree, and the kept points per frame.
    """
    def frames(stereo: str, validate: bool = False):
        ls.stereo_test = stereo
        ls.engine.validate = validate
        ls.engine.reset_totals()
        rng = np.random.default_rng(1)
        out = []
        for a in range(0, len(poses), batch):
            kk = len(poses[a:a + batch])
            out += ls.scan_frames(poses[a:a + batch], n, rng, phases=phases(a, kk))
        return out, ls.camera_stats()

    exact, _ = frames('per_point')
    cert, st = frames('certified')
    _, sv = frames('certified', validate=True)
    ls.stereo_test, ls.engine.validate = 'certified', False
    diff = sum(int(a.rejects != b.rejects or not np.array_equal(a.points, b.points))
               for a, b in zip(exact, cert))
    nf = len(poses)
    return dict(differences=diff, mismatch=sv['mismatch'], tests=st['tests'] / nf,
                embree=st['embree'] / max(1, st['tests']), unsure=st['unsure'] / nf,
                points=sum(len(f) for f in cert) / nf,
                cpu_cast=st['cpu_cast'] / nf / 1e6, cpu_embree=st['cpu_embree'] / nf / 1e6,
                **{k: st[k] / nf / 1e6 for k in ('cpu_points', 'cpu_gather', 'cpu_raster',
                                                 'cpu_classify', 'cpu_test')})


def print_main(res: Dict[str, float], n: int) -> None:
    """Print the main table (every figure of it measured in the same interleaved run)."""
    frame_s = 1.0 / FRAME_RATE
    e2, n2 = res['raw embreex cast, 2 threads'], res['raw native cast, 2 threads']
    fl = res['embree floor (all rays, 2 thr)']
    print(f'{"line":34s} {"ms/frame":>9s} {"Mrays/s":>8s} {"sim/wall":>9s} '
          f'{"vs emb2":>8s} {"vs nat2":>8s} {"vs floor":>9s}')
    for name, dt in res.items():
        if name.startswith('_'):
            continue
        print(f'{name:34s} {dt * 1e3:9.3f} {n / dt / 1e6:8.2f} {frame_s / dt:9.1f} '
              f'{e2 / dt:8.2f} {n2 / dt:8.2f} {fl / dt:9.2f}')
    print(f'(points kept per frame: {res["_points_per_frame"]:.0f} of {n} rays; camera '
          f'occlusion rays per frame: {res["_camera_rays_per_frame"]:.0f})')
    print('Mrays/s = primary rays per second; sim/wall = simulated / wall time (goal >= 10); '
          'vs emb2, vs nat2 = throughput relative to a raw closest-hit Embree cast of the '
          'same primary rays (same batches, same tfar) on 2 threads through embreex / '
          'through the native kernel on the pipeline\'s own scene (goal >= 0.70); '
          'vs floor = relative to casting raw, on 2 native threads, every Embree query the '
          'pipeline makes (primary + camera rays). The scan lines use the native backend '
          'with the certified stereo test, "exact per-point" the same backend with one '
          'Embree occlusion query per camera and point, "embreex backend" the '
          'numpy/embreex pipeline.')


def print_laser_row(res: Dict[str, float], counts: Dict[str, float], batches: List[int]
                    ) -> None:
    """Print the laser row of issue 17: certified vs exact per-point test, same run."""
    frame_s = 1.0 / FRAME_RATE
    print('\n## issue 17, laser row: 480,000 points/s with the exact stereo-camera visibility '
          '(goal >= 10x real time, kept points identical to the per-point test)')
    print(f'{"batch":>5s} {"certified ms":>12s} {"x real":>7s} {"per-point ms":>12s} '
          f'{"x real":>7s} {"ratio":>6s}')
    for k in batches:
        c, e = res[f'scan_frames {k} + pack'], res[f'exact per-point, {k} + pack']
        print(f'{k:5d} {c * 1e3:12.3f} {frame_s / c:7.2f} {e * 1e3:12.3f} {frame_s / e:7.2f} '
              f'{e / c:6.2f}')
    print(f'kept points identical: {counts["differences"] == 0} ({counts["differences"]} '
          f'differing frames/rejects); certain decisions contradicted by Embree: '
          f'{counts["mismatch"]}; camera tests {counts["tests"]:.0f}/frame, '
          f'{100 * counts["embree"]:.3f} % left to Embree '
          f'({counts["unsure"]:.1f} per frame); {counts["points"]:.0f} points/frame')
    print('CPU ms/frame of the certified test (batch {}): points {:.3f}, gather {:.3f}, '
          'raster {:.3f}, classify {:.3f}, per-point tests {:.3f}, Embree left {:.3f}; '
          'primary cast + filters {:.3f}'.format(
              batches[-1], counts['cpu_points'], counts['cpu_gather'], counts['cpu_raster'],
              counts['cpu_classify'], counts['cpu_test'], counts['cpu_embree'],
              counts['cpu_cast']))


def mesh_near(casing, target: int) -> Tuple[object, float]:
    """Mesh of the casing with about ``target`` triangles (spacing found by a secant on log)."""
    s = 0.02 * math.sqrt(27180.0 / target)
    m = casing.mesh(s)
    for _ in range(3):
        if abs(len(m.faces) / target - 1.0) < 0.08:
            break
        s *= math.sqrt(len(m.faces) / target)
        s = min(max(s, 0.0005), 0.1)
        m = casing.mesh(s)
    return m, s


def main() -> None:
    """Run the benchmark and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--frames', type=int, default=120, help='frames per measurement')
    ap.add_argument('--batch', type=int, default=10, help='frames per scan_frames call')
    ap.add_argument('--spacing', type=float, default=0.005, help='main mesh spacing (m)')
    ap.add_argument('--repeat', type=int, default=5, help='interleaved rounds (best of)')
    ap.add_argument('--profile', action='store_true', help='cProfile the batched pipeline')
    ap.add_argument('--quick', action='store_true', help='skip the 1M-triangle mesh')
    args = ap.parse_args()

    scanner = ScannerModel()
    casing = paper_casing(with_features=True)
    poses = ring_poses(casing, args.frames)
    pool = ThreadPoolExecutor(2)
    print(f'casescan laser benchmark: {os.cpu_count()} CPUs, {FRAME_RATE:.0f} frames/s, '
          f'{SPEED} m/s, {args.frames} frames per measurement, best of {args.repeat} '
          'interleaved rounds')

    mesh = casing.mesh(args.spacing)
    t0 = time.perf_counter()
    ls = LaserScanner(mesh, scanner, frame_rate=FRAME_RATE)
    build = time.perf_counter() - t0
    if ls.backend != 'native':
        sys.exit(f'the native laser kernel is unavailable: {ls.native_error}')
    ref = LaserScanner(mesh, scanner, frame_rate=FRAME_RATE, backend='embreex')
    n = ls.frame_points
    print(f'\n## 480,000 points/s ({n} rays/frame), paper casing with features, '
          f'{len(mesh.faces)} triangles (native scene build {build:.2f} s), cameras on '
          'unless noted')
    res = measure(ls, ref, poses, n, args.batch, pool, args.repeat)
    print_main(res, n)
    batches = sorted({args.batch} | ({EXECUTOR_BATCH} if args.frames >= EXECUTOR_BATCH
                                     else set()))
    print_laser_row(res, certified_counts(ls, poses, n, batches[-1]), batches)
    ref.close()

    b = args.batch
    print(f'\n## cost vs mesh size (480,000 points/s, batch {b}, full pipeline = cast + '
          'filters + cameras + noise + pack, native backend)')
    head = (f'{"emb2 ms":>8s} {"nat2 ms":>8s} {"full ms":>8s} {"sim/wall":>9s} '
            f'{"vs emb2":>8s} {"vs nat2":>8s}')
    print(f'{"triangles":>10s} {"build s":>8s} {head} {"nocam ms":>9s} {"sim/wall":>9s}')
    targets = [10_000, 100_000, 500_000] + ([] if args.quick else [1_000_000])

    def row(res: Dict[str, float]) -> str:
        e2, n2 = res['raw embreex cast, 2 threads'], res['raw native cast, 2 threads']
        full = res[f'scan_frames {b} + pack']
        return (f'{e2 * 1e3:8.3f} {n2 * 1e3:8.3f} {full * 1e3:8.3f} '
                f'{1 / FRAME_RATE / full:9.1f} {e2 / full:8.2f} {n2 / full:8.2f}')

    for target in targets:
        m, _ = mesh_near(casing, target)
        t0 = time.perf_counter()
        lsm = LaserScanner(m, scanner, frame_rate=FRAME_RATE)
        bt = time.perf_counter() - t0
        refm = LaserScanner(m, scanner, frame_rate=FRAME_RATE, backend='embreex')
        res = measure(lsm, refm, poses[:60], n, b, pool, max(3, args.repeat - 2),
                      extra=False)
        nocam = res[f'no camera test, {b} + pack']
        print(f'{len(m.faces):10d} {bt:8.2f} {row(res)} {nocam * 1e3:9.3f} '
              f'{1 / FRAME_RATE / nocam:9.1f}')
        lsm.close()
        refm.close()

    print(f'\n## cost vs point rate ({len(mesh.faces)} triangles, batch {b}, '
          'full pipeline + pack, native backend)')
    print(f'{"points/s":>9s} {"rays/frame":>10s} {head}')
    ref = LaserScanner(mesh, scanner, frame_rate=FRAME_RATE, backend='embreex')
    for rate in (60_000, 120_000, 240_000, 480_000):
        nr = ls.points_per_frame(float(rate))
        res = measure(ls, ref, poses[:60], nr, b, pool, max(3, args.repeat - 2), extra=False)
        print(f'{rate:9d} {nr:10d} {row(res)}')
    ref.close()

    if args.profile:
        prof = cProfile.Profile()
        rng = np.random.default_rng(3)
        prof.enable()
        for a in range(0, len(poses), b):
            for f in ls.scan_frames(poses[a:a + b], n, rng):
                to_bytes(pack(f.points, f.intensity, f.line))
        prof.disable()
        print('\n## cProfile of the batched pipeline (tottime)')
        pstats.Stats(prof).sort_stats('tottime').print_stats(12)
    ls.close()
    pool.shutdown()


if __name__ == '__main__':
    main()
