"""The laser's native backend: the C kernel of :mod:`.native` (ROS-free).

Implements :class:`~.laser_backend.LaserBackend` on ``native/cs_embree.c``: Embree 4 called
directly (high-quality BVH, native threads, the GIL released), the primary rays sampled on
the laser lines in C, the filters in the float32 arithmetic of the numpy/embreex backend.

**Stereo test.** ``stereo_test='per_point'`` (the default) makes one Embree occlusion query
per camera and point, as the embreex backend. ``'certified'`` decides the camera rays of a
group of consecutive frames together, with the same answers (it is not faster on the paper
casing's mesh on this machine: see the laser row of ``bench_laser.py``):

1. the camera rays of a frame group (cameras within ``group_spread`` of each other) are
   projected from the cameras' mean position into a grid over their image; the triangles
   that can cross a ray (found in a BVH of the scene built once, cut into pieces of at
   most three median edges) are rasterised into the grid, grown by the parallax of the
   cameras and culled by depth;
2. a triangle that holds points is *clear* when no piece sharing a cell with it, not all
   deeper than it and with an overlapping image, reaches above its plane by more than the
   rays' lift (``surface_eps``) minus the float margins: every camera ray of a point on it
   starts ``surface_eps`` above its plane and ends at a camera above it, so nothing else
   can meet the ray. Its points are visible;
3. the points of the other triangles are tested exactly (double precision, margins that
   bound Embree's float32 error) against their triangle's dangerous pieces only;
4. what stays uncertain (a ray within a few micrometres of an edge or a plane) gets the
   Embree query.

``validate=True`` also queries Embree for every point and counts the certain decisions it
contradicts (:attr:`NativeBackend.totals` ``['mismatch']``; the result is then Embree's):
the tests and the benchmark check that this count is zero.
"""
from __future__ import annotations

from typing import ClassVar, Dict, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core import native
from casescan_scanner_sim.core.laser_backend import (KEPT, STEREO_TESTS, BatchHits,
                                                     BatchRays, LaserModel)
from casescan_scanner_sim.core.laser_pattern import line_table
from casescan_scanner_sim.core.raycast import SEGMENT_TFAR
from casescan_scanner_sim.errors import NativeError

#: Largest camera travel within a frame group of the certified test, m.
GROUP_SPREAD = 0.008
#: Grid cell of the certified test, in median triangle edges at the nearest point.
CELL_SCALE = 1.0
#: Batches of fewer frames use the per-point test (same points): the certified test's
#: per-group work only pays over several frames.
MIN_CERTIFIED_FRAMES = 4


class NativeBackend:
    """Native laser backend over one scene.

    :param arrays: ``(vertices, faces)`` of the workpiece, then of the occluders.
    :param model: the laser model's parameters.
    :param n_threads: native threads per batch.
    :param stereo_test: ``'certified'`` or ``'per_point'`` (:data:`STEREO_TESTS`).
    :raises NativeError: when the kernel cannot be built or loaded, or Embree refuses the
        meshes.
    """

    name: ClassVar[str] = 'native'

    def __init__(self, arrays: Sequence[Tuple[np.ndarray, np.ndarray]], model: LaserModel,
                 n_threads: int, stereo_test: str = 'per_point') -> None:
        """Build the native scene and the accelerator of the certified stereo test."""
        if stereo_test not in STEREO_TESTS:
            raise NativeError(f'stereo_test must be one of {STEREO_TESTS}, got '
                              f'{stereo_test!r}')
        self.model = model
        self.n_threads = int(n_threads)
        #: the native scene (:class:`~.native.NativeScene`)
        self.scene = native.NativeScene(arrays, visibility=stereo_test == 'certified')
        self.camera_rays = 0
        self.stereo_test = stereo_test
        #: certified test: also query Embree for every point and count contradictions
        self.validate = False
        #: certified test: frame groups and grid cells (tuning; results do not depend on it)
        self.group_spread = GROUP_SPREAD
        self.cell_scale = CELL_SCALE
        self._params = native.ScanParams(
            cos2_max_incidence=np.float32(model.cos_max_incidence ** 2),
            standoff_min=model.standoff_min, standoff_max=model.standoff_max,
            standoff=model.standoff, accuracy=model.accuracy, surface_eps=model.surface_eps,
            camera_tfar=SEGMENT_TFAR, measure_occluders=0, check_cameras=1)

    @property
    def totals(self) -> Dict[str, int]:
        """Statistics of every batch so far, by name (:data:`~.native.SCAN_STATS`).

        Camera tests needed, certified visible / hidden, left to Embree, Embree queries,
        mismatches (with :attr:`validate`), CPU times by phase (ns), ...
        """
        return {k: int(v) for k, v in zip(native.SCAN_STATS, self.scene.totals) if k}

    def reset_totals(self) -> None:
        """Zero :attr:`totals`."""
        self.scene.totals[:] = 0

    # ------------------------------------------------------------------ rays
    def sample(self, n: int, jitter: np.ndarray, phases: np.ndarray,
               rotations: np.ndarray) -> BatchRays:
        """Place the rays on the lines of :func:`~.laser_pattern.line_table` in C."""
        m = self.model
        s_lo, length, pu, pv, eu, ev = line_table(m.pattern, phases)
        total = length.sum(axis=1)
        ok = total > 0.0
        counts = np.where(ok, n, 0)
        idx = np.flatnonzero(ok).astype(np.int32)
        if n == 0 or idx.size == 0:
            return BatchRays(np.zeros((0, 3), np.float32), np.zeros(0, np.float32),
                             np.zeros(0, np.float32), np.zeros(0, np.uint16),
                             np.zeros(0, np.int32), counts)
        cum = np.cumsum(length[ok], axis=1)
        off = s_lo[ok] - (cum - length[ok])
        dw, dz, tmax, line, frame = self.scene.pattern(
            n, jitter[ok], cum, off, pu[ok], pv[ok], total[ok] / n, eu, ev, m.tan_u,
            m.tan_v, rotations[ok], idx, m.standoff_max, self.n_threads)
        return BatchRays(dw, dz, tmax, line, frame, counts)

    def cast(self, origins: np.ndarray, directions: np.ndarray,
             tfar: Optional[np.ndarray]) -> Dict[str, np.ndarray]:
        """One raw native closest-hit query on the calling thread."""
        return self.scene.intersect(origins, directions, tfar)

    def scan(self, rays: BatchRays, origins: np.ndarray, eps: Optional[np.ndarray],
             cameras: np.ndarray, *, check_cameras: bool, measure_occluders: bool,
             with_normals: bool) -> BatchHits:
        """Cast and filter the batch in the kernel (``cs_scan``)."""
        p = self._params
        certified = check_cameras and self.stereo_test == 'certified' and (
            self.validate or len(rays.counts) >= MIN_CERTIFIED_FRAMES)
        if certified:
            self.scene.build_visibility()     # once, the first time it is needed
        p.check_cameras = 0 if not check_cameras else (2 if certified else 1)
        p.measure_occluders = int(measure_occluders)
        p.validate = int(self.validate)
        p.group_spread = float(self.group_spread)
        p.cell_scale = float(self.cell_scale)
        code, pts, inten, nrm, n_rays = self.scene.scan(
            p, rays.directions, origins, rays.frame, rays.tmax, rays.dz, eps, cameras,
            self.n_threads)
        self.camera_rays += n_rays
        idx = np.flatnonzero(code == KEPT)
        return BatchHits(idx, np.take(pts, idx, axis=0), np.take(inten, idx),
                         np.take(nrm, idx, axis=0) if with_normals else None, code)

    def close(self) -> None:
        """Nothing to stop (native threads live for one call)."""
