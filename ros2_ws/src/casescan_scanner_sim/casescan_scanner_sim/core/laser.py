"""Embree ray-cast model of the MetraSCAN-class laser scanner (ROS-free).

The scanner projects a pattern of laser lines (planes through its origin) into a
pyramidal field and triangulates the lit surface with two stereo cameras. This module
turns that into ray casting:

* **Field.** In the scanner frame (optical convention, ``docs/DEVELOPING.md``: ``z`` the
  viewing direction, ``x`` the direction of travel, ``y = z x x`` along the casing
  generatrix) a direction ``(x, y, z)`` is inside the field when
  ``|x / z| <= tan(fan_angle / 2)`` (transverse, 45 deg) and
  ``|y / z| <= tan(sector_angle / 2)`` (vertical, 50 deg). The field is defined by the
  two angles; at the 0.30 m standoff it is 0.249 m x 0.280 m (the paper prints
  0.25 m x 0.275 m; the angles are what this model keeps).
* **Laser lines.** A laser plane through the origin is a straight line in the normalised
  image plane ``(u, v) = (x / z / tan(fan/2), y / z / tan(sector/2))`` in ``[-1, 1]^2``.
  The default :class:`LaserPattern` is the MetraSCAN's "7 crosses": two families of 7
  parallel lines at +45 deg and -45 deg in ``(u, v)``. Diagonal lines were chosen over a
  vertical/horizontal cross because (a) every line then sweeps new surface while the
  scanner travels along ``x`` (a line parallel to ``x`` would sweep nothing) and (b) no
  line is parallel to the stereo baseline (along ``x``), i.e. to the epipolar lines,
  where stereo matching of a line fails. From frame to frame the families shift by a
  fraction ``phase`` of their line spacing (a golden-ratio sequence by default), and the
  samples along the lines are jittered by the caller's random generator, so that
  consecutive frames of a stationary scanner fill the whole field and a moving scanner
  covers the surface densely.
* **Depth of field.** A point is measured when its depth along the viewing axis (its
  scanner-frame ``z``) lies in ``[standoff_min, standoff_max]``. The primary rays are
  cast with ``tfar = standoff_max / z_dir`` so Embree never traverses beyond the band.
* **Incidence.** The angle between the ray and the surface normal must not exceed
  ``max_incidence`` (default 70 deg).
* **Stereo visibility.** Two camera centres at ``+/- camera_baseline / 2`` along the
  scanner's ``camera_axis`` (``x`` by default); a point is kept only when the surface
  faces both cameras and Embree occlusion queries find nothing between the
  point and either camera (self-occlusion by ribs and bosses, extra occluder meshes).
  Camera fields of view are not modelled (the cameras are assumed to see the whole laser
  field).
* **Noise.** Gaussian, ``sigma = accuracy`` (0.03 mm), along the ray direction; the depth
  band is applied to the noisy measurement, so every emitted point is inside the band.
* **Intensity.** ``cos(incidence) * (standoff / range) ** 2``: 1 at normal incidence at
  the best standoff, Lambertian with an inverse-square fall-off elsewhere.

All work is vectorised over a batch of frames: the pattern of all frames is sampled at
once, the rays are split over ``n_threads`` workers (embreex releases the GIL in
``run``, so the casts of the workers run in parallel), and each worker casts and filters
blocks of rays small enough for the caches: one Embree closest-hit call per block, then
one Embree occlusion call per camera for the points that face both cameras (the second
camera only for the points the first one sees). Camera rays run from the point (offset
off the surface along its normal) to the camera centre along the unnormalised segment,
so ``tfar`` just below 1 stops them at the camera. Results do not depend on the number
of threads. The raw cast is exposed as :meth:`LaserScanner.cast` for benchmarks and
tests.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core import native
from casescan_scanner_sim.core.raycast import SEGMENT_TFAR, RayScene, mesh_arrays
from casescan_scanner_sim.core.visibility import (CAMERA_AXES, CAMERA_AXIS, CAMERA_BASELINE,
                                                  MAX_INCIDENCE, SURFACE_EPS, camera_centres,
                                                  stereo_visible)
from casescan_scanner_sim.errors import LaserError, NativeError, RayCastError

#: Golden-ratio conjugate: the default frame-to-frame step of the line phase.
GOLDEN_STEP = (math.sqrt(5.0) - 1.0) / 2.0

#: Outcome codes of a ray (internal): the number of nested filters it passed, i.e. the
#: first filter that rejected it, or kept.
_MISS, _OCCLUDER, _INCIDENCE, _BAND, _CAMERA, _KEPT = range(6)
_N_CODES = 6
#: Frames with fewer rays than this are not split over threads (overhead dominates).
_MIN_RAYS_PER_THREAD = 2048
#: Rays filtered per block inside a worker: the block's temporaries stay in the caches.
_BLOCK_RAYS = 8192
#: Ray-casting backends of :class:`LaserScanner`.
BACKENDS = ('auto', 'native', 'embreex')


@dataclass(frozen=True)
class LaserPattern:
    """Laser line pattern in the normalised image plane of the scanner.

    :param family_angles: direction of each family of parallel lines in the normalised
        image plane ``(u, v)`` (rad, 0 = along ``u`` i.e. the scanner's ``x``, pi/2 =
        along ``v``); default +/- 45 deg (a cross).
    :param lines_per_family: number of parallel lines of each family (default 7).
    """

    family_angles: Tuple[float, ...] = (math.radians(45.0), math.radians(-45.0))
    lines_per_family: int = 7

    @property
    def n_lines(self) -> int:
        """Total number of laser lines (= distinct ``ring`` indices)."""
        return len(self.family_angles) * self.lines_per_family


@dataclass
class RejectCounts:
    """Why rays of one frame produced no point (each ray counted once, in this order).

    :ivar miss: no surface within ``standoff_max`` along the viewing axis.
    :ivar occluder: the first surface hit is an extra occluder mesh (not measured).
    :ivar incidence: incidence angle above the limit.
    :ivar band: (noisy) depth outside ``[standoff_min, standoff_max]`` (too near).
    :ivar camera: surface faces away from a camera or is hidden from one.
    """

    miss: int = 0
    occluder: int = 0
    incidence: int = 0
    band: int = 0
    camera: int = 0

    def total(self) -> int:
        """Return the number of rejected rays."""
        return self.miss + self.occluder + self.incidence + self.band + self.camera

    def add(self, other: 'RejectCounts') -> None:
        """Accumulate the counts of ``other`` into this object."""
        self.miss += other.miss
        self.occluder += other.occluder
        self.incidence += other.incidence
        self.band += other.band
        self.camera += other.camera


@dataclass
class ScanFrame:
    """One measured frame, in the workpiece frame.

    :ivar points: ``(M, 3)`` float32 measured points (m, workpiece frame).
    :ivar intensity: ``(M,)`` float32 relative intensity in ``[0, ~2.3]`` (1 at normal
        incidence at the best standoff).
    :ivar line: ``(M,)`` uint16 index of the laser line that lit each point (the
        PointCloud2 ``ring``), in ``[0, pattern.n_lines)``.
    :ivar normals: ``(M, 3)`` float32 unit surface normals facing the scanner
        (workpiece frame), or ``None`` when not requested.
    :ivar ray_count: rays cast for this frame.
    :ivar hit_count: rays whose first surface lies within ``standoff_max`` along the
        viewing axis.
    :ivar rejects: per-reason counts; ``ray_count == len(points) + rejects.total()``.
    """

    points: np.ndarray
    intensity: np.ndarray
    line: np.ndarray
    normals: Optional[np.ndarray]
    ray_count: int
    hit_count: int
    rejects: RejectCounts = field(default_factory=RejectCounts)

    def __len__(self) -> int:
        """Return the number of measured points ``M``."""
        return int(self.points.shape[0])


@dataclass(frozen=True)
class FrameRays:
    """Ray directions of one frame, in the scanner frame.

    :ivar directions: ``(N, 3)`` float32 unit directions (scanner frame), inside the field.
    :ivar line: ``(N,)`` uint16 laser line index of each ray.
    """

    directions: np.ndarray
    line: np.ndarray


def _scanner_param(scanner: Any, name: str) -> float:
    try:
        value = float(getattr(scanner, name))
    except AttributeError:
        raise LaserError(f'scanner model has no attribute {name!r}; it needs standoff, '
                         'standoff_min, standoff_max, fan_angle, sector_angle, accuracy '
                         'and point_rate (SI units)') from None
    except (TypeError, ValueError):
        raise LaserError(f'scanner.{name} must be a number, got '
                         f'{getattr(scanner, name)!r}') from None
    if not math.isfinite(value):
        raise LaserError(f'scanner.{name} must be finite, got {value}')
    return value


class LaserScanner:
    """Ray-cast laser line scanner over a workpiece mesh.

    The Embree scene (the workpiece as geometry 0, then the occluders) is built once in
    the constructor. Instances are not meant to be shared between threads; each call of
    :meth:`scan_frame` uses an internal pool of ``n_threads`` workers.

    :param mesh: workpiece mesh (``trimesh.Trimesh`` or any object with ``vertices``
        ``(V, 3)`` and ``faces`` ``(F, 3)``), in the workpiece frame (m); only its points
        are measured.
    :param scanner: scanner model with ``standoff``, ``standoff_min``, ``standoff_max``
        (m), ``fan_angle`` (transverse), ``sector_angle`` (vertical) (rad), ``accuracy``
        (m, 1 sigma) and ``point_rate`` (points/s), e.g.
        ``casescan_planner.core.scanner.ScannerModel``.
    :param occluders: extra meshes in the workpiece frame that block rays and camera
        views (positioner, fixtures, robot links) but are not measured.
    :param pattern: laser line pattern; default :class:`LaserPattern` ``()``.
    :param frame_rate: frames per second (Hz); a frame has
        ``round(point_rate / frame_rate)`` rays at full rate.
    :param max_incidence: largest accepted angle between ray and surface normal (rad).
    :param camera_baseline: distance between the two camera centres (m).
    :param camera_axis: ``'x'`` or ``'y'``: scanner axis along which the cameras sit,
        symmetric about the laser origin.
    :param check_cameras: when ``False``, skip the stereo visibility test (faster;
        points hidden from a camera are then measured).
    :param measure_occluders: when ``True``, points on occluder meshes are measured too.
    :param n_threads: worker threads per frame (default: up to 2, the CPU count).
    :param backend: ``'native'`` runs the per-ray work in the C kernel of
        :mod:`casescan_scanner_sim.core.native` (Embree 4 directly, high-quality BVH,
        native threads); ``'embreex'`` in numpy around ``embreex``; ``'auto'`` (default)
        the native kernel when it can be built here, else ``embreex``. Both apply the same
        model with the same float32 arithmetic; :attr:`backend` tells which one is used.
    :raises LaserError: on a bad mesh, scanner model or parameter, or
        ``backend='native'`` when the native kernel is unavailable.
    """

    def __init__(self, mesh: Any, scanner: Any, *, occluders: Sequence[Any] = (),
                 pattern: Optional[LaserPattern] = None, frame_rate: float = 60.0,
                 max_incidence: float = MAX_INCIDENCE,
                 camera_baseline: float = CAMERA_BASELINE,
                 camera_axis: str = CAMERA_AXIS, check_cameras: bool = True,
                 measure_occluders: bool = False,
                 n_threads: Optional[int] = None, backend: str = 'auto') -> None:
        """Validate the parameters and build the Embree scene (see the class docstring)."""
        self.standoff = _scanner_param(scanner, 'standoff')
        self.standoff_min = _scanner_param(scanner, 'standoff_min')
        self.standoff_max = _scanner_param(scanner, 'standoff_max')
        self.fan_angle = _scanner_param(scanner, 'fan_angle')
        self.sector_angle = _scanner_param(scanner, 'sector_angle')
        self.accuracy = _scanner_param(scanner, 'accuracy')
        self.point_rate = _scanner_param(scanner, 'point_rate')
        if not 0.0 < self.standoff_min < self.standoff_max:
            raise LaserError('need 0 < standoff_min < standoff_max, got '
                             f'{self.standoff_min} and {self.standoff_max} m')
        if not self.standoff_min <= self.standoff <= self.standoff_max:
            raise LaserError(f'standoff {self.standoff} m must lie in [standoff_min, '
                             f'standoff_max] = [{self.standoff_min}, {self.standoff_max}] m')
        for name in ('fan_angle', 'sector_angle'):
            if not 0.0 < getattr(self, name) < math.pi:
                raise LaserError(f'scanner.{name} must be in (0, pi) rad, got '
                                 f'{getattr(self, name)}')
        if self.accuracy < 0.0:
            raise LaserError(f'scanner.accuracy must be >= 0 m, got {self.accuracy}')
        if self.point_rate <= 0.0:
            raise LaserError(f'scanner.point_rate must be > 0 points/s, got {self.point_rate}')
        if not (math.isfinite(frame_rate) and frame_rate > 0.0):
            raise LaserError(f'frame_rate must be > 0 Hz, got {frame_rate}')
        if not 0.0 < max_incidence <= math.pi / 2:
            raise LaserError(f'max_incidence must be in (0, pi/2] rad, got {max_incidence}')
        if not (math.isfinite(camera_baseline) and camera_baseline >= 0.0):
            raise LaserError(f'camera_baseline must be >= 0 m, got {camera_baseline}')
        if camera_axis not in CAMERA_AXES:
            raise LaserError(f"camera_axis must be 'x' or 'y', got {camera_axis!r}")
        self.pattern = LaserPattern() if pattern is None else pattern
        if len(self.pattern.family_angles) == 0 or self.pattern.lines_per_family < 1:
            raise LaserError('pattern needs at least one family and one line per family, '
                             f'got {self.pattern}')
        if self.pattern.n_lines > np.iinfo(np.uint16).max:
            raise LaserError(f'pattern has {self.pattern.n_lines} lines; at most 65535 fit '
                             'the uint16 ring field')
        self.frame_rate = float(frame_rate)
        self.max_incidence = float(max_incidence)
        self.camera_baseline = float(camera_baseline)
        self.camera_axis = camera_axis
        self.check_cameras = bool(check_cameras)
        self.measure_occluders = bool(measure_occluders)
        if n_threads is None:
            n_threads = min(2, os.cpu_count() or 1)
        if int(n_threads) < 1:
            raise LaserError(f'n_threads must be >= 1, got {n_threads}')
        self.n_threads = int(n_threads)
        if backend not in BACKENDS:
            raise LaserError(f'backend must be one of {BACKENDS}, got {backend!r}')

        self._tan_u = math.tan(self.fan_angle / 2.0)
        self._tan_v = math.tan(self.sector_angle / 2.0)
        self._cos_max_inc = math.cos(self.max_incidence)
        #: ``(2, 3)`` camera centres in the scanner frame (m).
        self.cameras_s = camera_centres(self.camera_baseline, camera_axis)
        self._frame_index = 0

        try:
            arrays = [mesh_arrays(m, 'mesh' if k == 0 else f'occluders[{k - 1}]')
                      for k, m in enumerate([mesh, *occluders])]
        except RayCastError as exc:
            raise LaserError(str(exc)) from None
        self.n_triangles = sum(len(f) for _, f in arrays)
        self._pool: Optional[ThreadPoolExecutor] = None
        self._native: Optional[native.NativeScene] = None
        self._scene: Any = None
        #: why the native kernel is not used (``None`` when it is)
        self.native_error: Optional[str] = None
        if backend != 'embreex':
            try:
                self._native = native.NativeScene(arrays)
            except NativeError as exc:
                if backend == 'native':
                    raise LaserError(f'native laser backend unavailable: {exc}') from None
                self.native_error = str(exc)
        #: ray-casting backend in use: ``'native'`` or ``'embreex'``
        self.backend = 'native' if self._native is not None else 'embreex'
        if self._native is None:
            # the BVH is built here, so frame timings never include the build
            self._scene = RayScene(arrays)
        self._params = native.ScanParams(
            cos2_max_incidence=np.float32(self._cos_max_inc ** 2),
            standoff_min=self.standoff_min, standoff_max=self.standoff_max,
            standoff=self.standoff, accuracy=self.accuracy, surface_eps=SURFACE_EPS,
            camera_tfar=SEGMENT_TFAR, measure_occluders=int(self.measure_occluders),
            check_cameras=1)
        #: camera occlusion queries made so far (both backends)
        self.camera_rays = 0

    # ------------------------------------------------------------------ rates
    @property
    def frame_points(self) -> int:
        """Rays per frame at the scanner's full point rate (``point_rate / frame_rate``)."""
        return max(1, int(round(self.point_rate / self.frame_rate)))

    def points_per_frame(self, rate: Optional[float] = None) -> int:
        """Return the rays per frame for a point rate.

        :param rate: points per second (``None``: the scanner's ``point_rate``); must be
            in ``(0, point_rate]``.
        :returns: ``round(rate / frame_rate)``, at least 1.
        :raises LaserError: when ``rate`` is outside ``(0, point_rate]``.
        """
        if rate is None:
            return self.frame_points
        if not (math.isfinite(rate) and 0.0 < rate <= self.point_rate):
            raise LaserError(f'point rate must be in (0, {self.point_rate}] points/s, '
                             f'got {rate}')
        return max(1, int(round(rate / self.frame_rate)))

    # ------------------------------------------------------------------ pattern
    def _line_table(self, phases: np.ndarray) -> Tuple[np.ndarray, ...]:
        """Clip the pattern's lines of ``K`` frames to the field (vectorised over frames).

        :param phases: ``(K,)`` line phases (fractions of the line spacing).
        :returns: ``(K, L)`` arrays ``s_lo`` and ``length`` (start and clipped length of
            each line, in the normalised image plane), and ``(K, L)`` arrays ``pu``,
            ``pv`` (point of each line at ``s = 0``) with ``(L,)`` arrays ``eu``, ``ev``
            (line directions), ``L = pattern.n_lines`` in ``ring`` order.
        """
        fams = np.asarray(self.pattern.family_angles, dtype=np.float64)
        k_lines = self.pattern.lines_per_family
        e = np.stack([np.cos(fams), np.sin(fams)], axis=1)          # (F, 2) line direction
        m = np.stack([-e[:, 1], e[:, 0]], axis=1)                    # (F, 2) line normal
        half = np.abs(m).sum(axis=1)                                 # c range of the square
        # each family gets its own phase so that crossings move too
        fam_phase = (phases[:, None] + np.arange(len(fams))[None, :] / len(fams)) % 1.0
        k = np.arange(k_lines)
        c = (-half[None, :, None] + (k[None, None, :] + fam_phase[:, :, None])
             * (2.0 * half[None, :, None] / k_lines))                # (K, F, k_lines)
        # clip each line p = c m + s e to |p_u| <= 1, |p_v| <= 1
        s_lo = np.full(c.shape, -np.inf)
        s_hi = np.full(c.shape, np.inf)
        for ax in range(2):
            ea = e[:, ax][None, :, None]
            pa = c * m[:, ax][None, :, None]
            with np.errstate(divide='ignore', invalid='ignore'):
                a = (-1.0 - pa) / ea
                b = (1.0 - pa) / ea
            inside = np.abs(pa) <= 1.0
            lo = np.where(ea == 0.0, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
            hi = np.where(ea == 0.0, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
            s_lo = np.maximum(s_lo, lo)
            s_hi = np.minimum(s_hi, hi)
        kf = c.shape[0]
        length = np.clip(s_hi - s_lo, 0.0, None).reshape(kf, -1)    # (K, L)
        s_lo = np.where(length > 0.0, s_lo.reshape(kf, -1), 0.0)
        pu = (c * m[:, 0][None, :, None]).reshape(kf, -1)
        pv = (c * m[:, 1][None, :, None]).reshape(kf, -1)
        eu = np.repeat(e[:, 0], k_lines)
        ev = np.repeat(e[:, 1], k_lines)
        return s_lo, length, pu, pv, eu, ev

    def _sample_pattern(self, n: int, jitter: np.ndarray, phases: np.ndarray
                        ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Place ``n`` rays on the lines of each of ``K`` frames (see :meth:`rays_for_frame`).

        :param n: rays per frame.
        :param jitter: ``(K, n)`` uniform numbers in ``[0, 1)`` (stratified jitter).
        :param phases: ``(K,)`` line phases.
        :returns: ``(R, 3)`` float32 unit directions (scanner frame), ``(R,)`` uint16 line
            index and ``(K,)`` ray counts, ``R = sum(counts)``; a frame whose lines all
            miss the field gets no rays, every other frame ``n``.
        """
        s_lo, length, pu, pv, eu, ev = self._line_table(phases)
        kf, n_lines = length.shape
        total = length.sum(axis=1)                                   # (K,)
        ok = total > 0.0
        counts = np.where(ok, n, 0)
        if not np.all(ok):
            s_lo, length, pu, pv, jitter, total = (x[ok] for x in
                                                   (s_lo, length, pu, pv, jitter, total))
        kk = s_lo.shape[0]
        directions = np.empty((kk * n, 3), dtype=np.float32)
        if kk == 0 or n == 0:
            return directions, np.zeros(0, dtype=np.uint16), counts
        # stratified samples along the concatenated lines of every frame; normalising
        # each frame's length to 1 and adding the frame index makes one sorted key array
        step = total / n                                             # (K,)
        key = np.arange(n, dtype=np.float64)[None, :] + jitter       # (K, n), in [0, n)
        cum = np.cumsum(length, axis=1)                              # (K, L)
        frame0 = np.arange(kk)[:, None] * float(n)
        ends = np.searchsorted((key + frame0).ravel(),
                               (cum / step[:, None] + frame0).ravel(), side='right')
        pos = key * step[:, None]                                    # arc position
        ends = np.minimum(ends, np.repeat(np.arange(1, kk + 1) * n, n_lines))
        ends[n_lines - 1::n_lines] = np.arange(1, kk + 1) * n        # every ray on a line
        line_counts = np.diff(ends, prepend=0)                       # (K * L,)
        flat_line = np.repeat(np.tile(np.arange(n_lines), kk), line_counts)
        s = pos.ravel() + np.repeat((s_lo - (cum - length)).ravel(), line_counts)
        u = np.repeat(pu.ravel(), line_counts) + s * eu[flat_line]
        v = np.repeat(pv.ravel(), line_counts) + s * ev[flat_line]
        np.clip(u, -1.0, 1.0, out=u)
        np.clip(v, -1.0, 1.0, out=v)
        u *= self._tan_u
        v *= self._tan_v
        inv = u * u
        inv += v * v
        inv += 1.0
        np.sqrt(inv, out=inv)
        np.divide(1.0, inv, out=inv)
        np.multiply(u, inv, out=directions[:, 0], casting='same_kind')
        np.multiply(v, inv, out=directions[:, 1], casting='same_kind')
        directions[:, 2] = inv
        return directions, flat_line.astype(np.uint16), counts

    def rays_for_frame(self, n_points: int, rng: np.random.Generator,
                       phase: float = 0.0) -> FrameRays:
        """Sample the laser pattern of one frame.

        Each family of parallel lines is shifted by ``phase`` (of its line spacing); the
        samples are spread uniformly over the total clipped length of all lines with a
        stratified random jitter, so every line gets samples in proportion to its length.
        Draws exactly ``rng.random(n_points)``, so ``K`` calls consume the generator as
        :meth:`scan_frames` does for ``K`` frames.

        :param n_points: number of rays ``N`` (>= 0).
        :param rng: random generator for the jitter along the lines.
        :param phase: line shift as a fraction of the line spacing (any real; taken
            modulo 1); consecutive frames should use a low-discrepancy sequence such as
            ``k * GOLDEN_STEP``.
        :returns: :class:`FrameRays` with ``(N, 3)`` unit directions in the scanner frame
            and the ``(N,)`` line index of each ray.
        :raises LaserError: when ``n_points`` is negative or ``phase`` not finite.
        """
        n = int(n_points)
        if n < 0 or n != n_points:
            raise LaserError(f'n_points must be a non-negative integer, got {n_points}')
        if not math.isfinite(phase):
            raise LaserError(f'phase must be finite, got {phase}')
        jitter = rng.random((1, n))
        d, line, _ = self._sample_pattern(n, jitter, np.array([float(phase)]))
        return FrameRays(d, line)

    # ------------------------------------------------------------------ casting
    def cast(self, origins: np.ndarray, directions: np.ndarray,
             tfar: Optional[np.ndarray] = None) -> Dict[str, np.ndarray]:
        """Cast rays with one raw Embree closest-hit query (current thread, no filtering).

        :param origins: ``(N, 3)`` ray origins (m, workpiece frame).
        :param directions: ``(N, 3)`` ray directions (workpiece frame; unit length makes
            ``tfar`` a distance in m).
        :param tfar: optional ``(N,)`` largest ray parameter (default: unbounded).
        :returns: dict of ``geomID`` ``(N,)`` int32 (-1 = miss, 0 = workpiece, k =
            ``occluders[k - 1]``), ``primID`` ``(N,)`` int32 face index, ``tfar`` ``(N,)``
            float32 hit parameter, ``Ng`` ``(N, 3)`` float32 unnormalised geometric
            normal (the embreex backend adds ``u``/``v`` barycentrics).
        :raises LaserError: on mismatched shapes.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise LaserError(f'origins and directions must both be (N, 3), got {o.shape} '
                             f'and {d.shape}')
        t = None
        if tfar is not None:
            t = np.array(tfar, dtype=np.float32).reshape(-1)
            if t.shape[0] != o.shape[0]:
                raise LaserError(f'tfar must be (N,) = ({o.shape[0]},), got {t.shape}')
        if self._native is not None:
            return self._native.intersect(o, d, t)
        if t is None:
            return self._scene.run(o, d, output=1)
        return self._scene.run(o, d, dists=t, output=1)

    # ------------------------------------------------------------------ frames
    def scan_frame(self, T_ws: np.ndarray, n_points: Optional[int] = None,
                   rng: Optional[np.random.Generator] = None, *, noise: bool = True,
                   phase: Optional[float] = None,
                   with_normals: bool = False) -> ScanFrame:
        """Measure one frame from a scanner pose.

        :param T_ws: ``(4, 4)`` pose of the scanner frame in the workpiece frame (maps
            scanner-frame points to workpiece-frame points; m).
        :param n_points: rays in this frame (default :attr:`frame_points`).
        :param rng: random generator for the pattern jitter and the noise (default: a
            fresh unseeded one).
        :param noise: add Gaussian range noise of ``sigma = accuracy`` along the rays.
        :param phase: line phase of the frame (fraction of the line spacing); default:
            ``k * GOLDEN_STEP`` for the ``k``-th frame of this scanner.
        :param with_normals: also return the unit normals of the measured points.
        :returns: the measured :class:`ScanFrame` (workpiece frame).
        :raises LaserError: on a malformed pose or ray count.
        """
        T = np.asarray(T_ws, dtype=np.float64)
        if T.shape != (4, 4):
            raise LaserError(f'T_ws must be a (4, 4) transform, got shape {T.shape}')
        phases = None if phase is None else [phase]
        return self.scan_frames(T[None], n_points, rng, noise=noise, phases=phases,
                                with_normals=with_normals)[0]

    def scan_frames(self, T_ws: np.ndarray, n_points: Optional[int] = None,
                    rng: Optional[np.random.Generator] = None, *, noise: bool = True,
                    phases: Optional[Sequence[float]] = None,
                    with_normals: bool = False) -> List[ScanFrame]:
        """Measure ``K`` consecutive frames in one batched pipeline.

        Equivalent to ``K`` calls of :meth:`scan_frame` (same pattern sequence; with
        ``noise=False`` the very same points), but all ``K * N`` rays go through one
        Embree call per worker thread and the per-call Python overhead is paid once,
        which is what a simulator running faster than real time should use (tens of
        frames per call). The generator is consumed as ``rng.random((K, N))`` (pattern
        jitter) then ``rng.standard_normal(K * N)`` (noise).

        :param T_ws: ``(K, 4, 4)`` scanner poses in the workpiece frame (m).
        :param n_points: rays per frame (default :attr:`frame_points`).
        :param rng: random generator for pattern jitter and noise.
        :param noise: add Gaussian range noise of ``sigma = accuracy`` along the rays.
        :param phases: ``K`` line phases; default: the scanner's golden-ratio sequence.
        :param with_normals: also return the unit normals.
        :returns: ``K`` :class:`ScanFrame` objects, in pose order.
        :raises LaserError: on malformed poses, ray count or phases.
        """
        T = np.asarray(T_ws, dtype=np.float64)
        if T.ndim != 3 or T.shape[1:] != (4, 4) or not np.all(np.isfinite(T)):
            raise LaserError(f'T_ws must be finite (K, 4, 4) transforms, got shape {T.shape}')
        k_frames = T.shape[0]
        R = T[:, :3, :3]
        ortho = np.einsum('kji,kjl->kil', R, R)
        if not np.allclose(ortho, np.eye(3), atol=1e-6) or np.any(np.linalg.det(R) <= 0.0):
            raise LaserError('T_ws rotations must be proper orthonormal')
        n_req = self.frame_points if n_points is None else n_points
        n = int(n_req)
        if n < 0 or n != n_req:
            raise LaserError(f'n_points must be a non-negative integer, got {n_req}')
        if phases is None:
            ph = (np.arange(self._frame_index, self._frame_index + k_frames)
                  * GOLDEN_STEP) % 1.0
        else:
            if len(phases) != k_frames:
                raise LaserError(f'need one phase per pose ({k_frames}), got {len(phases)}')
            ph = np.asarray(phases, dtype=np.float64).reshape(k_frames)
            if not np.all(np.isfinite(ph)):
                raise LaserError(f'phases must be finite, got {list(phases)}')
        rng = np.random.default_rng() if rng is None else rng
        self._frame_index += k_frames
        sample = self._pattern_native if self._native is not None else self._pattern_numpy
        dw, dz, tmax, line, frame_of_ray, counts = sample(n, rng.random((k_frames, n)), ph,
                                                          R.astype(np.float32))
        total = int(counts.sum())
        offs = np.zeros(k_frames + 1, dtype=np.intp)
        np.cumsum(counts, out=offs[1:])
        if total == 0:
            empty3 = np.zeros((0, 3), dtype=np.float32)
            return [ScanFrame(empty3, np.zeros(0, np.float32), np.zeros(0, np.uint16),
                              empty3 if with_normals else None, int(c), 0,
                              RejectCounts(miss=int(c))) for c in counts]
        eps = rng.standard_normal(total, dtype=np.float32) \
            if noise and self.accuracy > 0 else None
        origins = T[:, :3, 3]
        cams = (np.einsum('kij,cj->cki', R, self.cameras_s)
                + origins[None, :, :]).astype(np.float32)             # (2, K, 3)
        if self._native is not None:
            idx, pts, inten, nrm, codes = self._scan_native(
                dw, origins, frame_of_ray, tmax, dz, eps, cams, with_normals)
        else:
            orig = np.repeat(origins.astype(np.float32), counts, axis=0)
            idx, pts, inten, nrm, codes = self._scan_numpy(
                dw, orig, tmax, dz, eps, frame_of_ray, cams, with_normals, total)
        ring = np.take(line, idx)
        cuts = np.searchsorted(idx, offs)
        stats = np.bincount(frame_of_ray * _N_CODES + codes,
                            minlength=_N_CODES * k_frames).reshape(k_frames, _N_CODES)
        frames = []
        for k in range(k_frames):
            a, b = cuts[k], cuts[k + 1]
            st = stats[k]
            rej = RejectCounts(miss=int(st[_MISS]), occluder=int(st[_OCCLUDER]),
                               incidence=int(st[_INCIDENCE]), band=int(st[_BAND]),
                               camera=int(st[_CAMERA]))
            nk = int(counts[k])
            frames.append(ScanFrame(points=pts[a:b], intensity=inten[a:b], line=ring[a:b],
                                    normals=nrm[a:b] if with_normals else None,
                                    ray_count=nk, hit_count=nk - rej.miss, rejects=rej))
        return frames

    def _pattern_numpy(self, n: int, jitter: np.ndarray, phases: np.ndarray,
                       R32: np.ndarray) -> Tuple[np.ndarray, ...]:
        """Primary rays of ``K`` frames in numpy: :meth:`_sample_pattern`, then rotated.

        :param R32: ``(K, 3, 3)`` float32 scanner-to-workpiece rotations.
        :returns: ``(R, 3)`` workpiece-frame directions, ``(R,)`` viewing-axis components
            ``dz`` and primary ``tfar`` (float32), ``(R,)`` uint16 lines, ``(R,)`` frame
            of each ray and ``(K,)`` ray counts.
        """
        ds, line, counts = self._sample_pattern(n, jitter, phases)
        offs = np.concatenate([[0], np.cumsum(counts)])
        # rays in the workpiece frame: one (N, 3) @ (3, 3) product per frame, in place
        dw = np.empty(ds.shape, dtype=np.float32)
        for k in np.flatnonzero(counts):
            np.matmul(ds[offs[k]:offs[k + 1]], R32[k].T, out=dw[offs[k]:offs[k + 1]])
        dz = ds[:, 2]
        # primary rays end at the far end of the depth band (Embree overwrites with hits)
        tmax = np.divide(np.float32(self.standoff_max), dz)
        frame_of_ray = np.repeat(np.arange(len(counts), dtype=np.intp), counts)
        return dw, dz, tmax, line, frame_of_ray, counts

    def _pattern_native(self, n: int, jitter: np.ndarray, phases: np.ndarray,
                        R32: np.ndarray) -> Tuple[np.ndarray, ...]:
        """Primary rays of ``K`` frames in the native kernel (as :meth:`_pattern_numpy`)."""
        s_lo, length, pu, pv, eu, ev = self._line_table(phases)
        total = length.sum(axis=1)
        ok = total > 0.0
        counts = np.where(ok, n, 0)
        idx = np.flatnonzero(ok).astype(np.int32)
        if n == 0 or idx.size == 0:
            return (np.zeros((0, 3), np.float32), np.zeros(0, np.float32),
                    np.zeros(0, np.float32), np.zeros(0, np.uint16), np.zeros(0, np.int32),
                    counts)
        cum = np.cumsum(length[ok], axis=1)
        off = s_lo[ok] - (cum - length[ok])
        dw, dz, tmax, line, frame = self._native.pattern(
            n, jitter[ok], cum, off, pu[ok], pv[ok], total[ok] / n, eu, ev, self._tan_u,
            self._tan_v, R32[ok], idx, self.standoff_max, self.n_threads)
        return dw, dz, tmax, line, frame, counts

    def _scan_native(self, dw: np.ndarray, origins: np.ndarray, frame_of_ray: np.ndarray,
                     tmax: np.ndarray, dz: np.ndarray,
                     eps: Optional[np.ndarray], cams: np.ndarray, with_normals: bool
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray],
                                np.ndarray]:
        """Run the batch through the native kernel; return kept indices, points, ... codes."""
        self._params.check_cameras = int(self.check_cameras)
        self._params.measure_occluders = int(self.measure_occluders)
        code, pts, inten, nrm, rays = self._native.scan(
            self._params, dw, origins, frame_of_ray, tmax, dz, eps, cams, self.n_threads)
        self.camera_rays += rays
        idx = np.flatnonzero(code == _KEPT)
        return (idx, np.take(pts, idx, axis=0), np.take(inten, idx),
                np.take(nrm, idx, axis=0) if with_normals else None, code)

    def _scan_numpy(self, dw: np.ndarray, orig: np.ndarray, tmax: np.ndarray,
                    dz: np.ndarray, eps: Optional[np.ndarray], frame_of_ray: np.ndarray,
                    cams: np.ndarray, with_normals: bool, total: int
                    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray],
                               np.ndarray]:
        """Run the batch through numpy and embreex; return kept indices, points, ... codes."""
        codes = np.empty(total, dtype=np.int8)
        n_chunks = max(1, min(self.n_threads, total // _MIN_RAYS_PER_THREAD))
        bounds = np.linspace(0, total, n_chunks + 1).astype(int)
        args = [(a, b, dw, orig, tmax, dz, eps, frame_of_ray, cams, codes, with_normals)
                for a, b in zip(bounds[:-1], bounds[1:])]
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
        return idx, pts, inten, nrm, codes

    def _process(self, a: int, b: int, *args: Any
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Cast and filter rays ``[a, b)`` of a batch in cache-sized blocks (a worker).

        :returns: as :meth:`_process_block`, for all the blocks.
        """
        cuts = list(range(a, b, _BLOCK_RAYS)) + [b]
        parts = [self._process_block(lo, hi, *args) for lo, hi in zip(cuts[:-1], cuts[1:])]
        if len(parts) == 1:
            return parts[0]
        with_normals = args[-1]
        return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
                np.concatenate([p[3] for p in parts]) if with_normals else None)

    def _process_block(self, a: int, b: int, dw_all: np.ndarray, orig_all: np.ndarray,
                       tmax_all: np.ndarray, dz_all: np.ndarray,
                       eps_all: Optional[np.ndarray], frame_all: np.ndarray,
                       cams: np.ndarray, codes_all: np.ndarray, with_normals: bool
                       ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Cast and filter rays ``[a, b)`` of a batch.

        Filters are evaluated with whole-chunk ufuncs on component views (no per-ray
        Python, no ``(N, 3)`` temporaries); survivors are gathered once with ``take``.
        The outcome code of a ray is the number of filters it passed (the filters are
        nested), written into ``codes_all[a:b]``. Camera rays are Embree occlusion
        queries along the unnormalised segment point -> camera (``tfar`` just short of
        1), the second camera only for points the first one sees.

        :returns: global ray indices of the points, ``(M, 3)`` points, ``(M,)``
            intensity, ``(M, 3)`` normals or ``None``.
        """
        dw, orig, dz = dw_all[a:b], orig_all[a:b], dz_all[a:b]
        codes = codes_all[a:b]
        res = self._scene.run(orig, dw, dists=tmax_all[a:b], output=1)
        geom = res['geomID']
        tfar = res['tfar']
        ng = res['Ng']
        hit = geom >= 0
        ok = hit if self.measure_occluders else geom == 0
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
            lim = nn2 * np.float32(self._cos_max_inc ** 2)
            ok_inc = np.greater_equal(tmp, lim)
            ok_inc &= ok
            if eps_all is None:
                tn = tfar
            else:
                tn = eps_all[a:b] * np.float32(self.accuracy)
                tn += tfar
            np.multiply(tn, dz, out=tmp)     # noisy depth along the viewing axis
            ok_band = np.greater_equal(tmp, np.float32(self.standoff_min))
            ok_band &= tmp <= np.float32(self.standoff_max)
            ok_band &= ok_inc
        # outcome code = number of nested filters passed (see _MISS ... _KEPT)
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
        if self.check_cameras and idx.shape[0] > 0:
            sel = self._cameras_see(idx, a, d, o, np.take(tfar, idx), nrm, frame_all, cams)
            if sel.shape[0] < idx.shape[0]:
                idx, d, o, tn, cos_i, nrm = (np.take(x, sel, axis=0)
                                             for x in (idx, d, o, tn, cos_i, nrm))
        if idx.shape[0]:
            codes[idx] += 1                  # passed the camera test (or none is made)
        pts = d * tn[:, None]
        pts += o
        rr = np.divide(np.float32(self.standoff), tn)
        rr *= rr
        rr *= cos_i
        return idx + a, pts, rr, nrm if with_normals else None

    def _cameras_see(self, idx: np.ndarray, a: int, d: np.ndarray, o: np.ndarray,
                     t: np.ndarray, nrm: np.ndarray, frame_all: np.ndarray,
                     cams: np.ndarray) -> np.ndarray:
        """Stereo visibility of ``m`` surface points (a face test, then Embree occlusion).

        :param idx: ``(m,)`` ray indices within the chunk starting at ray ``a``.
        :param d: ``(m, 3)`` ray directions; ``o`` ``(m, 3)`` origins; ``t`` ``(m,)`` exact
            hit parameters; ``nrm`` ``(m, 3)`` unit normals facing the scanner.
        :param frame_all: frame index of every ray of the batch.
        :param cams: ``(2, K, 3)`` camera centres per frame (workpiece frame).
        :returns: indices into ``idx`` of the points both cameras see.
        """
        start = d * t[:, None]
        start += o                                                   # exact hit points
        start += nrm * np.float32(SURFACE_EPS)
        if cams.shape[1] == 1:
            per_point = [cams[0], cams[1]]
        else:
            fr = np.take(frame_all, idx + a)
            per_point = [np.take(cams[c], fr, axis=0) for c in range(2)]
        sel, rays = stereo_visible(self._scene, start, nrm, per_point)
        self.camera_rays += rays
        return sel

    def close(self) -> None:
        """Stop the worker threads (the scanner stays usable; a new pool starts lazily)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __del__(self) -> None:
        """Release the worker pool."""
        pool = getattr(self, '_pool', None)
        if pool is not None:
            pool.shutdown(wait=False)
