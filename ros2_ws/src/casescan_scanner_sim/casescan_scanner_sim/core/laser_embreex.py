"""The laser's numpy/embreex backend: the fallback and the reference (ROS-free).

Implements :class:`~.laser_backend.LaserBackend` with numpy around ``embreex``. The rays of
a batch are split over ``n_threads`` workers (embreex releases the GIL in ``run``, so the
casts of the workers run in parallel); each worker casts and filters blocks of rays small
enough for the caches: one Embree closest-hit call per block, whole-block float32 ufuncs for
the filters (no per-ray Python, no ``(N, 3)`` temporaries), then the stereo rule of
:func:`~.visibility.stereo_visible` (one occlusion query per camera and point, the second
camera only for the points the first one sees). Results do not depend on the number of
threads. The native backend repeats this arithmetic in C, in this order.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any, ClassVar, Dict, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core.laser_backend import BatchHits, BatchRays, LaserModel
from casescan_scanner_sim.core.laser_pattern import sample_pattern
from casescan_scanner_sim.core.raycast import RayScene
from casescan_scanner_sim.core.visibility import stereo_visible

#: Batches with fewer rays than this per thread are not split (overhead dominates).
_MIN_RAYS_PER_THREAD = 2048
#: Rays filtered per block inside a worker: the block's temporaries stay in the caches.
_BLOCK_RAYS = 8192


class EmbreexBackend:
    """numpy/embreex laser backend over one scene.

    :param arrays: ``(vertices, faces)`` of the workpiece, then of the occluders
        (validated by :func:`~.raycast.mesh_arrays`).
    :param model: the laser model's parameters.
    :param n_threads: worker threads per batch.
    """

    name: ClassVar[str] = 'embreex'

    def __init__(self, arrays: Sequence[Tuple[np.ndarray, np.ndarray]], model: LaserModel,
                 n_threads: int) -> None:
        """Build the Embree scene (its BVH too, so frame timings never include the build)."""
        self.model = model
        self.n_threads = int(n_threads)
        #: the embreex scene (:class:`~.raycast.RayScene`; benchmarks may wrap it)
        self.scene: Any = RayScene(arrays)
        self.camera_rays = 0
        self.stereo_test = 'per_point'
        self._pool: Optional[ThreadPoolExecutor] = None

    # ------------------------------------------------------------------ rays
    def sample(self, n: int, jitter: np.ndarray, phases: np.ndarray,
               rotations: np.ndarray) -> BatchRays:
        """Place the rays (:func:`~.laser_pattern.sample_pattern`), then rotate them."""
        m = self.model
        ds, line, counts = sample_pattern(m.pattern, m.tan_u, m.tan_v, n, jitter, phases)
        offs = np.concatenate([[0], np.cumsum(counts)])
        # rays in the workpiece frame: one (N, 3) @ (3, 3) product per frame, in place
        dw = np.empty(ds.shape, dtype=np.float32)
        for k in np.flatnonzero(counts):
            np.matmul(ds[offs[k]:offs[k + 1]], rotations[k].T, out=dw[offs[k]:offs[k + 1]])
        dz = ds[:, 2]
        # primary rays end at the far end of the depth band (Embree overwrites with hits)
        tmax = np.divide(np.float32(m.standoff_max), dz)
        frame = np.repeat(np.arange(len(counts), dtype=np.intp), counts)
        return BatchRays(dw, dz, tmax, line, frame, counts)

    def cast(self, origins: np.ndarray, directions: np.ndarray,
             tfar: Optional[np.ndarray]) -> Dict[str, np.ndarray]:
        """One raw embreex closest-hit query (adds the barycentrics ``u``, ``v``)."""
        if tfar is None:
            return self.scene.run(origins, directions, output=1)
        return self.scene.run(origins, directions, dists=tfar, output=1)

    def scan(self, rays: BatchRays, origins: np.ndarray, eps: Optional[np.ndarray],
             cameras: np.ndarray, *, check_cameras: bool, measure_occluders: bool,
             with_normals: bool) -> BatchHits:
        """Cast and filter the batch in blocks over the worker threads."""
        total = int(rays.directions.shape[0])
        codes = np.empty(total, dtype=np.int8)
        orig = np.repeat(origins.astype(np.float32), rays.counts, axis=0)
        n_chunks = max(1, min(self.n_threads, total // _MIN_RAYS_PER_THREAD))
        bounds = np.linspace(0, total, n_chunks + 1).astype(int)
        job = (rays, orig, eps, cameras, codes, check_cameras, measure_occluders,
               with_normals)
        args = [(a, b) + job for a, b in zip(bounds[:-1], bounds[1:])]
        if n_chunks == 1:
            parts = [self._process(*args[0])]
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.n_threads - 1,
                                                thread_name_prefix='laser')
            futures = [self._pool.submit(self._process, *a) for a in args[1:]]
            parts = [self._process(*args[0])] + [f.result() for f in futures]
        if len(parts) == 1:
            idx, pts, inten, nrm = parts[0]
        else:
            idx = np.concatenate([p[0] for p in parts])
            pts = np.concatenate([p[1] for p in parts])
            inten = np.concatenate([p[2] for p in parts])
            nrm = np.concatenate([p[3] for p in parts]) if with_normals else None
        return BatchHits(idx, pts, inten, nrm, codes)

    def _process(self, a: int, b: int, *job: Any
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Cast and filter rays ``[a, b)`` of a batch in cache-sized blocks (a worker).

        :returns: as :meth:`_process_block`, for all the blocks.
        """
        cuts = list(range(a, b, _BLOCK_RAYS)) + [b]
        parts = [self._process_block(lo, hi, *job) for lo, hi in zip(cuts[:-1], cuts[1:])]
        if len(parts) == 1:
            return parts[0]
        with_normals = job[-1]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
                np.concatenate([p[3] for p in parts]) if with_normals else None)

    def _process_block(self, a: int, b: int, rays: BatchRays, orig_all: np.ndarray,
                       eps_all: Optional[np.ndarray], cams: np.ndarray,
                       codes_all: np.ndarray, check_cameras: bool, measure_occluders: bool,
                       with_normals: bool
                       ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Cast and filter rays ``[a, b)`` of a batch.

        The outcome code of a ray is the number of filters it passed (the filters are
        nested), written into ``codes_all[a:b]``.

        :returns: batch indices of the points, ``(M, 3)`` points, ``(M,)`` intensity,
            ``(M, 3)`` normals or ``None``.
        """
        m = self.model
        dw, orig, dz = rays.directions[a:b], orig_all[a:b], rays.dz[a:b]
        codes = codes_all[a:b]
        res = self.scene.run(orig, dw, dists=rays.tmax[a:b], output=1)
        geom = res['geomID']
        tfar = res['tfar']
        ng = res['Ng']
        hit = geom >= 0
        ok = hit if measure_occluders else geom == 0
        with np.errstate(all='ignore'):      # Ng and tfar of missed rays are undefined
            gx, gy, gz = ng[:, 0], ng[:, 1], ng[:, 2]
            dot = dw[:, 0] * gx
            tmp = dw[:, 1] * gy
            dot += tmp
            np.multiply(dw[:, 2], gz, out=tmp)
            dot += tmp
            nn2 = gx * gx
            np.multiply(gy, gy, out=tmp)
            nn2 += tmp
            np.multiply(gz, gz, out=tmp)
            nn2 += tmp
            # incidence: cos^2 >= cos_max^2 without a square root
            np.multiply(dot, dot, out=tmp)
            lim = nn2 * np.float32(m.cos_max_incidence ** 2)
            ok_inc = np.greater_equal(tmp, lim)
            ok_inc &= ok
            if eps_all is None:
                tn = tfar
            else:
                tn = eps_all[a:b] * np.float32(m.accuracy)
                tn += tfar
            np.multiply(tn, dz, out=tmp)     # noisy depth along the viewing axis
            ok_band = np.greater_equal(tmp, np.float32(m.standoff_min))
            ok_band &= tmp <= np.float32(m.standoff_max)
            ok_band &= ok_inc
        # outcome code = number of nested filters passed (see laser_backend.MISS ... KEPT)
        np.add(hit.view(np.int8), ok.view(np.int8), out=codes)
        codes += ok_inc.view(np.int8)
        codes += ok_band.view(np.int8)
        idx = np.flatnonzero(ok_band)
        d = np.take(dw, idx, axis=0)
        o = np.take(orig, idx, axis=0)
        nrm = np.take(ng, idx, axis=0)
        tn = np.take(tn, idx)
        dot = np.take(dot, idx)
        inv_len = np.take(nn2, idx)
        np.sqrt(inv_len, out=inv_len)
        np.divide(np.float32(1.0), inv_len, out=inv_len)
        cos_i = np.abs(dot)
        cos_i *= inv_len
        # unit normal facing the scanner (against the ray)
        np.copysign(inv_len, dot, out=inv_len)
        np.negative(inv_len, out=inv_len)
        nrm *= inv_len[:, None]
        if check_cameras and idx.shape[0] > 0:
            sel = self._cameras_see(idx + a, d, o, np.take(tfar, idx), nrm, rays.frame, cams)
            if sel.shape[0] < idx.shape[0]:
                idx, d, o, tn, cos_i, nrm = (np.take(x, sel, axis=0)
                                             for x in (idx, d, o, tn, cos_i, nrm))
        if idx.shape[0]:
            codes[idx] += 1                  # passed the camera test (or none is made)
        pts = d * tn[:, None]
        pts += o
        rr = np.divide(np.float32(m.standoff), tn)
        rr *= rr
        rr *= cos_i
        return idx + a, pts, rr, nrm if with_normals else None

    def _cameras_see(self, idx: np.ndarray, d: np.ndarray, o: np.ndarray, t: np.ndarray,
                     nrm: np.ndarray, frame_all: np.ndarray, cams: np.ndarray) -> np.ndarray:
        """Stereo visibility of ``m`` surface points (:func:`~.visibility.stereo_visible`).

        :param idx: ``(m,)`` batch indices of the rays.
        :param d: ``(m, 3)`` ray directions; ``o`` ``(m, 3)`` origins; ``t`` ``(m,)`` exact
            hit parameters; ``nrm`` ``(m, 3)`` unit normals facing the scanner.
        :param frame_all: frame index of every ray of the batch.
        :param cams: ``(2, K, 3)`` camera centres per frame (workpiece frame).
        :returns: indices into ``idx`` of the points both cameras see.
        """
        start = d * t[:, None]
        start += o                                                   # exact hit points
        start += nrm * np.float32(self.model.surface_eps)
        if cams.shape[1] == 1:
            per_point = [cams[0], cams[1]]
        else:
            fr = np.take(frame_all, idx)
            per_point = [np.take(cams[c], fr, axis=0) for c in range(2)]
        sel, n_rays = stereo_visible(self.scene, start, nrm, per_point)
        self.camera_rays += n_rays
        return sel

    def close(self) -> None:
        """Stop the worker threads (the backend stays usable; a new pool starts lazily)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:
        """Release the worker pool."""
        pool = getattr(self, '_pool', None)
        if pool is not None:
            pool.shutdown(wait=False)
