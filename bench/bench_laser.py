#!/usr/bin/env python3
"""Benchmark of the Embree laser scanner model (casescan_scanner_sim.core.laser).

Scans the paper's casing (``casescan_planner.core.casing.paper_casing``) along a ring of
the outer wall at the scan speed 0.04 m/s with 60 frames/s at the full 480,000 points/s
(8,000 rays per frame), and prints, measured side by side in the same run:

* (a) the raw Embree cast of the frame's rays (one ``scene.run`` call, closest hit, no
  filtering), on one thread and split over two threads;
* (b) the full pipeline: cast + depth band + incidence + stereo camera visibility (one
  occlusion ray per camera and point) + noise, frame by frame (``scan_frame``) and in
  batches of frames (``scan_frames``), with and without the camera test;
* (c) (b) plus packing every frame into the PointCloud2 byte layout.

Ratios: ``sim/wall`` = simulated time / wall time (goal >= 10), and each line's
throughput as a fraction of the raw casts (goal >= 0.70 of raw). Then cost vs mesh size
and vs point rate. ``--profile`` prints a cProfile of the batched pipeline.

Run: ``source setup.sh && python bench/bench_laser.py [--frames N] [--profile]``.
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
from typing import Callable, List, Tuple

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


def timed(fn: Callable[[], None], repeat: int = 3) -> float:
    """Return the best wall time (s) of ``repeat`` runs of ``fn``."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def frame_rays(ls: LaserScanner, poses: np.ndarray, n: int, seed: int
               ) -> List[Tuple[np.ndarray, np.ndarray]]:
    """Return the frames' rays (origins, directions) in the workpiece frame, float32."""
    rng = np.random.default_rng(seed)
    out = []
    for k, T in enumerate(poses):
        d = ls.rays_for_frame(n, rng, (k * GOLDEN_STEP) % 1.0).directions
        dw = np.ascontiguousarray(d @ T[:3, :3].T.astype(np.float32))
        o = np.ascontiguousarray(np.repeat(T[None, :3, 3], n, 0).astype(np.float32))
        out.append((o, dw))
    return out


def measure(ls: LaserScanner, poses: np.ndarray, n: int, batch: int, pool: ThreadPoolExecutor
            ) -> dict:
    """Wall time per frame (s) of the raw casts and the pipeline variants."""
    rays = frame_rays(ls, poses, n, seed=1)
    scene = ls._scene   # the raw baseline uses the very same Embree scene
    half = n // 2

    def raw1() -> None:
        for o, d in rays:
            scene.run(o, d)

    def raw2() -> None:
        for o, d in rays:
            list(pool.map(lambda s: scene.run(o[s], d[s]),
                          (slice(0, half), slice(half, n))))

    def full_single() -> None:
        rng = np.random.default_rng(1)
        for T in poses:
            ls.scan_frame(T, n, rng)

    def full_batched(with_pack: bool) -> Callable[[], None]:
        def run() -> None:
            rng = np.random.default_rng(1)
            for a in range(0, len(poses), batch):
                frames = ls.scan_frames(poses[a:a + batch], n, rng)
                if with_pack:
                    for f in frames:
                        to_bytes(pack(f.points, f.intensity, f.line))
        return run

    nf = len(poses)
    res = {'raw 1 thread': timed(raw1) / nf, 'raw 2 threads': timed(raw2) / nf}
    res['scan_frame (per frame)'] = timed(full_single) / nf
    res[f'scan_frames (batch {batch})'] = timed(full_batched(False)) / nf
    res[f'scan_frames (batch {batch}) + pack'] = timed(full_batched(True)) / nf
    ls.check_cameras = False
    res[f'no camera test, batch {batch} + pack'] = timed(full_batched(True)) / nf
    ls.check_cameras = True
    points = sum(len(f) for f in ls.scan_frames(poses[:batch], n, np.random.default_rng(2)))
    res['_points_per_frame'] = points / batch
    return res


def print_main(res: dict, n: int) -> None:
    """Print the main table."""
    frame_s = 1.0 / FRAME_RATE
    r1, r2 = res['raw 1 thread'], res['raw 2 threads']
    print(f'{"stage":40s} {"ms/frame":>9s} {"Mrays/s":>8s} {"sim/wall":>9s} '
          f'{"vs raw1":>8s} {"vs raw2":>8s}')
    for name, dt in res.items():
        if name.startswith('_'):
            continue
        print(f'{name:40s} {dt * 1e3:9.3f} {n / dt / 1e6:8.2f} {frame_s / dt:9.1f} '
              f'{r1 / dt:8.2f} {r2 / dt:8.2f}')
    print(f'(points kept per frame: {res["_points_per_frame"]:.0f} of {n} rays)')


def spacing_for(target: int) -> float:
    """Mesh spacing (m) that gives about ``target`` triangles on the paper casing."""
    return 0.02 * math.sqrt(27180.0 / target)


def main() -> None:
    """Run the benchmark and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--frames', type=int, default=120, help='frames per measurement')
    ap.add_argument('--batch', type=int, default=10, help='frames per scan_frames call')
    ap.add_argument('--spacing', type=float, default=0.005, help='main mesh spacing (m)')
    ap.add_argument('--profile', action='store_true', help='cProfile the batched pipeline')
    ap.add_argument('--quick', action='store_true', help='skip the 1M-triangle mesh')
    args = ap.parse_args()

    scanner = ScannerModel()
    casing = paper_casing(with_features=True)
    poses = ring_poses(casing, args.frames)
    pool = ThreadPoolExecutor(2)
    print(f'casescan laser benchmark: {os.cpu_count()} CPUs, {FRAME_RATE:.0f} frames/s, '
          f'{SPEED} m/s, {args.frames} frames per measurement, best of 3')

    mesh = casing.mesh(args.spacing)
    t0 = time.perf_counter()
    ls = LaserScanner(mesh, scanner, frame_rate=FRAME_RATE)
    build = time.perf_counter() - t0
    n = ls.frame_points
    print(f'\n## 480,000 points/s ({n} rays/frame), paper casing with features, '
          f'{len(mesh.faces)} triangles (scene build {build:.2f} s)')
    print_main(measure(ls, poses, n, args.batch, pool), n)

    print('\n## cost vs mesh size (480,000 points/s, batch '
          f'{args.batch}, cast + filters + cameras + noise + pack)')
    print(f'{"triangles":>10s} {"build s":>8s} {"raw1 ms":>8s} {"full ms":>8s} '
          f'{"sim/wall":>9s} {"vs raw1":>8s} {"nocam ms":>9s} {"sim/wall":>9s}')
    targets = [10_000, 100_000, 500_000] + ([] if args.quick else [1_000_000])
    for target in targets:
        m = casing.mesh(spacing_for(target))
        t0 = time.perf_counter()
        lsm = LaserScanner(m, scanner, frame_rate=FRAME_RATE)
        b = time.perf_counter() - t0
        res = measure(lsm, poses[:60], n, args.batch, pool)
        full = res[f'scan_frames (batch {args.batch}) + pack']
        nocam = res[f'no camera test, batch {args.batch} + pack']
        print(f'{len(m.faces):10d} {b:8.2f} {res["raw 1 thread"] * 1e3:8.3f} '
              f'{full * 1e3:8.3f} {1 / FRAME_RATE / full:9.1f} '
              f'{res["raw 1 thread"] / full:8.2f} {nocam * 1e3:9.3f} '
              f'{1 / FRAME_RATE / nocam:9.1f}')
        lsm.close()

    print(f'\n## cost vs point rate ({len(mesh.faces)} triangles, batch {args.batch}, '
          'full pipeline + pack)')
    print(f'{"points/s":>9s} {"rays/frame":>10s} {"raw1 ms":>8s} {"full ms":>8s} '
          f'{"sim/wall":>9s} {"vs raw1":>8s}')
    for rate in (60_000, 120_000, 240_000, 480_000):
        nr = ls.points_per_frame(float(rate))
        res = measure(ls, poses[:60], nr, args.batch, pool)
        full = res[f'scan_frames (batch {args.batch}) + pack']
        print(f'{rate:9d} {nr:10d} {res["raw 1 thread"] * 1e3:8.3f} {full * 1e3:8.3f} '
              f'{1 / FRAME_RATE / full:9.1f} {res["raw 1 thread"] / full:8.2f}')

    if args.profile:
        prof = cProfile.Profile()
        rng = np.random.default_rng(3)
        prof.enable()
        for a in range(0, len(poses), args.batch):
            for f in ls.scan_frames(poses[a:a + args.batch], n, rng):
                to_bytes(pack(f.points, f.intensity, f.line))
        prof.disable()
        print('\n## cProfile of the batched pipeline (tottime)')
        pstats.Stats(prof).sort_stats('tottime').print_stats(12)
    ls.close()
    pool.shutdown()


if __name__ == '__main__':
    main()
