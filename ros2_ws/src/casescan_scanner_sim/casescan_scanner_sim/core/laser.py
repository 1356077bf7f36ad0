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

The per-ray work of a batch of frames is done by a backend (:mod:`.laser_backend`):
:class:`~.laser_native.NativeBackend` (the C kernel; optionally with the certified stereo
test that needs no ray query for most points) or :class:`~.laser_embreex.EmbreexBackend`
(numpy around embreex: the fallback and the reference). Both keep the same points on the same rays;
results do not depend on the number of threads. Camera rays run from the point (offset
:data:`~.visibility.SURFACE_EPS` off the surface along its normal) to the camera centre
along the unnormalised segment, so ``tfar`` just below 1 stops them at the camera. The raw
cast is exposed as :meth:`LaserScanner.cast` for benchmarks and tests.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.core.laser_backend import (BAND, CAMERA, INCIDENCE, MISS, N_CODES,
                                                     OCCLUDER, STEREO_TESTS, LaserBackend,
                                                     LaserModel)
from casescan_scanner_sim.core.laser_embreex import EmbreexBackend
from casescan_scanner_sim.core.laser_native import NativeBackend
from casescan_scanner_sim.core.laser_pattern import GOLDEN_STEP, LaserPattern, sample_pattern
from casescan_scanner_sim.core.raycast import mesh_arrays
from casescan_scanner_sim.core.visibility import (CAMERA_AXES, CAMERA_AXIS, CAMERA_BASELINE,
                                                  MAX_INCIDENCE, SURFACE_EPS, camera_centres)
from casescan_scanner_sim.errors import LaserError, NativeError, RayCastError

__all__ = ['BACKENDS', 'GOLDEN_STEP', 'STEREO_TESTS', 'FrameRays', 'LaserPattern',
           'LaserScanner', 'RejectCounts', 'ScanFrame']

#: Ray-casting backends of :class:`LaserScanner`.
BACKENDS = ('auto', 'native', 'embreex')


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
    :param backend: ``'native'`` runs the per-ray work in the C kernel
        (:class:`~.laser_native.NativeBackend`: Embree 4 directly, high-quality BVH, native
        threads); ``'embreex'`` in numpy around ``embreex``
        (:class:`~.laser_embreex.EmbreexBackend`); ``'auto'`` (default) the native kernel
        when it can be built here, else ``embreex``. Both apply the same model with the
        same float32 arithmetic; :attr:`backend` tells which one is used.
    :param stereo_test: ``'per_point'`` (default: one occlusion query per camera and point;
        what the embreex backend always does) or ``'certified'`` (native backend only: most
        camera rays decided without a query, see :mod:`.laser_native`). Both keep the same
        points; :attr:`stereo_test` tells which one is used and may be set.
    :raises LaserError: on a bad mesh, scanner model or parameter, or
        ``backend='native'`` when the native kernel is unavailable.
    """

    def __init__(self, mesh: Any, scanner: Any, *, occluders: Sequence[Any] = (),
                 pattern: Optional[LaserPattern] = None, frame_rate: float = 60.0,
                 max_incidence: float = MAX_INCIDENCE,
                 camera_baseline: float = CAMERA_BASELINE,
                 camera_axis: str = CAMERA_AXIS, check_cameras: bool = True,
                 measure_occluders: bool = False,
                 n_threads: Optional[int] = None, backend: str = 'auto',
                 stereo_test: str = 'per_point') -> None:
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
        if stereo_test not in STEREO_TESTS:
            raise LaserError(f'stereo_test must be one of {STEREO_TESTS}, got '
                             f'{stereo_test!r}')

        self._tan_u = math.tan(self.fan_angle / 2.0)
        self._tan_v = math.tan(self.sector_angle / 2.0)
        #: ``(2, 3)`` camera centres in the scanner frame (m).
        self.cameras_s = camera_centres(self.camera_baseline, camera_axis)
        self._frame_index = 0
        #: the parameters the backends apply
        self.model = LaserModel(
            standoff=self.standoff, standoff_min=self.standoff_min,
            standoff_max=self.standoff_max, accuracy=self.accuracy, tan_u=self._tan_u,
            tan_v=self._tan_v, cos_max_incidence=math.cos(self.max_incidence),
            surface_eps=SURFACE_EPS, pattern=self.pattern)

        try:
            arrays = [mesh_arrays(m, 'mesh' if k == 0 else f'occluders[{k - 1}]')
                      for k, m in enumerate([mesh, *occluders])]
        except RayCastError as exc:
            raise LaserError(str(exc)) from None
        self.n_triangles = sum(len(f) for _, f in arrays)
        #: why the native kernel is not used (``None`` when it is)
        self.native_error: Optional[str] = None
        engine: Optional[LaserBackend] = None
        if backend != 'embreex':
            try:
                engine = NativeBackend(arrays, self.model, self.n_threads, stereo_test)
            except NativeError as exc:
                if backend == 'native':
                    raise LaserError(f'native laser backend unavailable: {exc}') from None
                self.native_error = str(exc)
        #: the backend object doing the per-ray work (:class:`~.laser_backend.LaserBackend`)
        self.engine: LaserBackend = engine if engine is not None \
            else EmbreexBackend(arrays, self.model, self.n_threads)
        #: ray-casting backend in use: ``'native'`` or ``'embreex'``
        self.backend = self.engine.name

    @property
    def camera_rays(self) -> int:
        """Camera occlusion queries (Embree) made so far."""
        return self.engine.camera_rays

    @property
    def stereo_test(self) -> str:
        """Stereo test in use: ``'certified'`` or ``'per_point'`` (:data:`STEREO_TESTS`).

        :raises LaserError: on setting another value, or ``'certified'`` on the embreex
            backend.
        """
        return self.engine.stereo_test

    @stereo_test.setter
    def stereo_test(self, value: str) -> None:
        if value not in STEREO_TESTS:
            raise LaserError(f'stereo_test must be one of {STEREO_TESTS}, got {value!r}')
        if value != 'per_point' and self.backend != 'native':
            raise LaserError(f'stereo_test {value!r} needs the native backend (this '
                             f'scanner uses {self.backend})')
        self.engine.stereo_test = value

    def camera_stats(self) -> Dict[str, int]:
        """Statistics of the certified stereo test so far (native backend; else empty).

        :returns: counts by name (:data:`~.native.SCAN_STATS`): ``tests`` (camera tests
            needed), ``visible`` / ``hidden`` (certified), ``unsure`` (left to Embree),
            ``embree`` (occlusion queries made), ``mismatch`` (with validation: certain
            decisions that Embree contradicted), CPU times in ns, ...
        """
        return self.engine.totals if isinstance(self.engine, NativeBackend) else {}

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
    def _sample_pattern(self, n: int, jitter: np.ndarray, phases: np.ndarray
                        ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Place ``n`` rays on the lines of each of ``K`` frames (scanner frame).

        :returns: as :func:`~.laser_pattern.sample_pattern`.
        """
        return sample_pattern(self.pattern, self._tan_u, self._tan_v, n, jitter, phases)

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
        return self.engine.cast(o, d, t)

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
        rays = self.engine.sample(n, rng.random((k_frames, n)), ph, R.astype(np.float32))
        counts = rays.counts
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
        hits = self.engine.scan(rays, origins, eps, cams, check_cameras=self.check_cameras,
                                measure_occluders=self.measure_occluders,
                                with_normals=with_normals)
        idx, pts, inten, nrm = hits.index, hits.points, hits.intensity, hits.normals
        ring = np.take(rays.line, idx)
        cuts = np.searchsorted(idx, offs)
        stats = np.bincount(rays.frame * N_CODES + hits.codes,
                            minlength=N_CODES * k_frames).reshape(k_frames, N_CODES)
        frames = []
        for k in range(k_frames):
            a, b = cuts[k], cuts[k + 1]
            st = stats[k]
            rej = RejectCounts(miss=int(st[MISS]), occluder=int(st[OCCLUDER]),
                               incidence=int(st[INCIDENCE]), band=int(st[BAND]),
                               camera=int(st[CAMERA]))
            nk = int(counts[k])
            frames.append(ScanFrame(points=pts[a:b], intensity=inten[a:b], line=ring[a:b],
                                    normals=nrm[a:b] if with_normals else None,
                                    ray_count=nk, hit_count=nk - rej.miss, rejects=rej))
        return frames

    def close(self) -> None:
        """Stop the backend's worker threads (the scanner stays usable)."""
        self.engine.close()
