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
  faces both cameras and one batched Embree occlusion query finds nothing between the
  point and either camera (self-occlusion by ribs and bosses, extra occluder meshes).
  Camera fields of view are not modelled (the cameras are assumed to see the whole laser
  field).
* **Noise.** Gaussian, ``sigma = accuracy`` (0.03 mm), along the ray direction; the depth
  band is applied to the noisy measurement, so every emitted point is inside the band.
* **Intensity.** ``cos(incidence) * (standoff / range) ** 2``: 1 at normal incidence at
  the best standoff, Lambertian with an inverse-square fall-off elsewhere.

All work per frame is vectorised: one Embree intersection call for the frame's rays and
one occlusion call for the surviving points (two rays each), per worker thread; frames
are split over ``n_threads`` threads (Embree releases the GIL). The raw cast is exposed
as :meth:`LaserScanner.cast` for benchmarks and tests.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

#: Golden-ratio conjugate: the default frame-to-frame step of the line phase.
GOLDEN_STEP = (math.sqrt(5.0) - 1.0) / 2.0

#: Offset (m) of camera-ray origins off the surface, along the sensor-facing normal.
_SURFACE_EPS = 2e-5
#: Outcome codes of a ray (internal): point kept or the first filter that rejected it.
_KEPT, _MISS, _OCCLUDER, _INCIDENCE, _BAND, _CAMERA = range(6)
_N_CODES = 6
#: Frames with fewer rays than this are not split over threads (overhead dominates).
_MIN_RAYS_PER_THREAD = 2048


class LaserError(ValueError):
    """Bad input to the laser scanner model (mesh, pose, pattern or parameters).

    Lives here until ``casescan_scanner_sim.errors`` exists; it derives from
    :class:`ValueError` so generic callers can catch it too.
    """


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


def _mesh_arrays(mesh: Any, what: str) -> Tuple[np.ndarray, np.ndarray]:
    try:
        vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
        faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    except AttributeError:
        raise LaserError(f'{what} must be a mesh with vertices and faces '
                         f'(trimesh.Trimesh), got {type(mesh).__name__}') from None
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 \
            or faces.shape[1] != 3 or len(faces) == 0:
        raise LaserError(f'{what} must have (V, 3) vertices and at least one (F, 3) face, '
                         f'got vertices {vertices.shape} and faces {faces.shape}')
    if not np.all(np.isfinite(vertices)):
        raise LaserError(f'{what} has non-finite vertices')
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise LaserError(f'{what} has face indices outside [0, {len(vertices)})')
    return vertices, faces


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
    :raises LaserError: on a bad mesh, scanner model or parameter.
    """

    def __init__(self, mesh: Any, scanner: Any, *, occluders: Sequence[Any] = (),
                 pattern: Optional[LaserPattern] = None, frame_rate: float = 60.0,
                 max_incidence: float = math.radians(70.0), camera_baseline: float = 0.2,
                 camera_axis: str = 'x', check_cameras: bool = True,
                 measure_occluders: bool = False,
                 n_threads: Optional[int] = None) -> None:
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
        if camera_axis not in ('x', 'y'):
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

        self._tan_u = math.tan(self.fan_angle / 2.0)
        self._tan_v = math.tan(self.sector_angle / 2.0)
        self._cos_max_inc = math.cos(self.max_incidence)
        axis = 0 if camera_axis == 'x' else 1
        cams = np.zeros((2, 3))
        cams[0, axis] = -self.camera_baseline / 2.0
        cams[1, axis] = self.camera_baseline / 2.0
        #: ``(2, 3)`` camera centres in the scanner frame (m).
        self.cameras_s = cams
        self._frame_index = 0

        self._scene = rtcore_scene.EmbreeScene()
        self._geometries: List[Any] = []
        self.n_triangles = 0
        for k, m in enumerate([mesh, *occluders]):
            vertices, faces = _mesh_arrays(m, 'mesh' if k == 0 else f'occluders[{k - 1}]')
            self._geometries.append(TriangleMesh(self._scene, vertices, faces))
            self.n_triangles += len(faces)
        # embreex commits (builds the BVH) lazily on the first query: do it now, so that
        # frame timings never include the build
        probe = np.zeros((1, 3), dtype=np.float32)
        self._scene.run(probe, np.array([[0.0, 0.0, 1.0]], dtype=np.float32))
        self._pool: Optional[ThreadPoolExecutor] = None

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
    def rays_for_frame(self, n_points: int, rng: np.random.Generator,
                       phase: float = 0.0) -> FrameRays:
        """Sample the laser pattern of one frame.

        Each family of parallel lines is shifted by ``phase`` (of its line spacing); the
        samples are spread uniformly over the total clipped length of all lines with a
        stratified random jitter, so every line gets samples in proportion to its length.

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
        fams = np.asarray(self.pattern.family_angles, dtype=np.float64)
        k_lines = self.pattern.lines_per_family
        e = np.stack([np.cos(fams), np.sin(fams)], axis=1)          # (F, 2) line direction
        m = np.stack([-e[:, 1], e[:, 0]], axis=1)                    # (F, 2) line normal
        half = np.abs(m).sum(axis=1)                                 # c range of the square
        # each family gets its own phase so that crossings move too
        fam_phase = (phase + np.arange(len(fams)) / len(fams)) % 1.0
        k = np.arange(k_lines)
        c = -half[:, None] + (k[None, :] + fam_phase[:, None]) * (2.0 * half[:, None] / k_lines)
        # clip each line p = c m + s e to |p_u| <= 1, |p_v| <= 1
        s_lo = np.full(c.shape, -np.inf)
        s_hi = np.full(c.shape, np.inf)
        for ax in range(2):
            ea = e[:, ax][:, None]
            pa = c * m[:, ax][:, None]
            with np.errstate(divide='ignore', invalid='ignore'):
                a = (-1.0 - pa) / ea
                b = (1.0 - pa) / ea
            lo = np.where(ea == 0.0, np.where(np.abs(pa) <= 1.0, -np.inf, np.inf),
                          np.minimum(a, b))
            hi = np.where(ea == 0.0, np.where(np.abs(pa) <= 1.0, np.inf, -np.inf),
                          np.maximum(a, b))
            s_lo = np.maximum(s_lo, lo)
            s_hi = np.minimum(s_hi, hi)
        length = np.clip(s_hi - s_lo, 0.0, None).ravel()            # (F * K,)
        total = float(length.sum())
        directions = np.empty((n, 3), dtype=np.float32)
        if n == 0 or total <= 0.0:
            return FrameRays(directions[:0], np.zeros(0, dtype=np.uint16))
        cum = np.cumsum(length)
        pos = (np.arange(n) + rng.random(n)) * (total / n)          # stratified, sorted
        ends = np.searchsorted(pos, cum, side='right')
        ends[-1] = n
        counts = np.diff(ends, prepend=0)
        line = np.repeat(np.arange(len(length)), counts)
        start = np.repeat(s_lo.ravel() - (cum - length), counts)
        s = start + pos
        eu = np.repeat(np.repeat(e[:, 0], k_lines), counts)
        ev = np.repeat(np.repeat(e[:, 1], k_lines), counts)
        u = np.clip(np.repeat((c * m[:, 0][:, None]).ravel(), counts) + s * eu, -1.0, 1.0)
        v = np.clip(np.repeat((c * m[:, 1][:, None]).ravel(), counts) + s * ev, -1.0, 1.0)
        x = u * self._tan_u
        y = v * self._tan_v
        inv = 1.0 / np.sqrt(x * x + y * y + 1.0)
        directions[:, 0] = x * inv
        directions[:, 1] = y * inv
        directions[:, 2] = inv
        return FrameRays(directions, line.astype(np.uint16))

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
            normal, ``u``/``v`` ``(N,)`` float32 barycentrics.
        :raises LaserError: on mismatched shapes.
        """
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise LaserError(f'origins and directions must both be (N, 3), got {o.shape} '
                             f'and {d.shape}')
        if tfar is None:
            return self._scene.run(o, d, output=1)
        t = np.array(tfar, dtype=np.float32).reshape(-1)
        if t.shape[0] != o.shape[0]:
            raise LaserError(f'tfar must be (N,) = ({o.shape[0]},), got {t.shape}')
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

        Equivalent to ``K`` calls of :meth:`scan_frame` (same pattern sequence), but all
        ``K * N`` rays go through one Embree call per worker thread and the per-call
        Python overhead is paid once, which is what a simulator running faster than real
        time should use.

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
        n = self.frame_points if n_points is None else n_points
        rng = np.random.default_rng() if rng is None else rng
        if phases is None:
            phases = (np.arange(self._frame_index, self._frame_index + k_frames)
                      * GOLDEN_STEP) % 1.0
        elif len(phases) != k_frames:
            raise LaserError(f'need one phase per pose ({k_frames}), got {len(phases)}')
        self._frame_index += k_frames
        frame_rays = [self.rays_for_frame(n, rng, float(ph)) for ph in phases]
        n = frame_rays[0].directions.shape[0] if k_frames else 0
        total = n * k_frames
        if total == 0:
            empty3 = np.zeros((0, 3), dtype=np.float32)
            return [ScanFrame(empty3, np.zeros(0, np.float32), np.zeros(0, np.uint16),
                              empty3 if with_normals else None, n, 0,
                              RejectCounts(miss=n)) for _ in range(k_frames)]
        ds = np.empty((total, 3), dtype=np.float32)
        dw = np.empty((total, 3), dtype=np.float32)
        line = np.empty(total, dtype=np.uint16)
        R32 = R.astype(np.float32)
        for k, fr in enumerate(frame_rays):
            ds[k * n:(k + 1) * n] = fr.directions
            np.matmul(fr.directions, R32[k].T, out=dw[k * n:(k + 1) * n])
            line[k * n:(k + 1) * n] = fr.line
        origins = T[:, :3, 3]
        orig = np.repeat(origins.astype(np.float32), n, axis=0)
        cams = np.einsum('kij,cj->kci', R, self.cameras_s) + origins[:, None, :]   # (K, 2, 3)
        eps = rng.standard_normal(total, dtype=np.float32) \
            if noise and self.accuracy > 0 else None
        codes = np.empty(total, dtype=np.int8)
        n_chunks = max(1, min(self.n_threads, total // _MIN_RAYS_PER_THREAD))
        bounds = np.linspace(0, total, n_chunks + 1).astype(int)
        args = [(a, b, ds, dw, orig, eps, n, cams.astype(np.float32), codes, with_normals)
                for a, b in zip(bounds[:-1], bounds[1:])]
        if n_chunks == 1:
            parts = [self._process(*args[0])]
        else:
            if self._pool is None:
                self._pool = ThreadPoolExecutor(self.n_threads, thread_name_prefix='laser')
            parts = list(self._pool.map(lambda a: self._process(*a), args))
        if len(parts) == 1:
            idx, pts, inten, nrm = parts[0]
        else:
            idx = np.concatenate([p[0] for p in parts])
            pts = np.concatenate([p[1] for p in parts])
            inten = np.concatenate([p[2] for p in parts])
            nrm = np.concatenate([p[3] for p in parts]) if with_normals else None
        ring = np.take(line, idx)
        frame_of_point = idx // n
        cuts = np.searchsorted(frame_of_point, np.arange(k_frames + 1))
        frame_of_ray = np.arange(total) // n
        stats = np.bincount(codes.astype(np.intp) + _N_CODES * frame_of_ray,
                            minlength=_N_CODES * k_frames).reshape(k_frames, _N_CODES)
        frames = []
        for k in range(k_frames):
            a, b = cuts[k], cuts[k + 1]
            st = stats[k]
            rej = RejectCounts(miss=int(st[_MISS]), occluder=int(st[_OCCLUDER]),
                               incidence=int(st[_INCIDENCE]), band=int(st[_BAND]),
                               camera=int(st[_CAMERA]))
            frames.append(ScanFrame(points=pts[a:b], intensity=inten[a:b], line=ring[a:b],
                                    normals=nrm[a:b] if with_normals else None,
                                    ray_count=n, hit_count=n - rej.miss, rejects=rej))
        return frames

    def _process(self, a: int, b: int, ds_all: np.ndarray, dw_all: np.ndarray,
                 orig_all: np.ndarray, eps_all: Optional[np.ndarray], n_frame: int,
                 cams: np.ndarray, codes_all: np.ndarray, with_normals: bool
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Cast and filter rays ``[a, b)`` of a batch (runs in a worker thread).

        Masks are combined over the whole chunk and the survivors gathered once; dot
        products are written out per component (cheaper than ``einsum`` at this size).
        Writes each ray's outcome code into ``codes_all[a:b]``.

        :returns: global ray indices of the points, ``(M, 3)`` points, ``(M,)``
            intensity, ``(M, 3)`` normals or ``None``.
        """
        ds, dw, orig = ds_all[a:b], dw_all[a:b], orig_all[a:b]
        eps = None if eps_all is None else eps_all[a:b]
        codes = codes_all[a:b]
        dz = ds[:, 2]
        res = self._scene.run(orig, dw, dists=np.float32(self.standoff_max) / dz, output=1)
        geom = res['geomID']
        tfar = res['tfar']
        ng = res['Ng']
        hit = geom >= 0
        codes[:] = _MISS
        keep = hit if self.measure_occluders else geom == 0
        codes[keep] = _INCIDENCE
        codes[hit & ~keep] = _OCCLUDER
        with np.errstate(all='ignore'):      # Ng and tfar of missed rays are undefined
            dot = dw[:, 0] * ng[:, 0] + dw[:, 1] * ng[:, 1] + dw[:, 2] * ng[:, 2]
            nn2 = ng[:, 0] * ng[:, 0] + ng[:, 1] * ng[:, 1] + ng[:, 2] * ng[:, 2]
            keep &= dot * dot >= np.float32(self._cos_max_inc ** 2) * nn2
            codes[keep] = _BAND
            tn = tfar + np.float32(self.accuracy) * eps if eps is not None else tfar
            zn = tn * dz
            keep &= zn >= np.float32(self.standoff_min)
            keep &= zn <= np.float32(self.standoff_max)
        idx = np.flatnonzero(keep)
        d = np.take(dw, idx, axis=0)
        dot = np.take(dot, idx)
        inv_len = 1.0 / np.sqrt(np.take(nn2, idx))
        cos_i = np.abs(dot) * inv_len
        # unit normal facing the scanner (against the ray)
        nrm = np.take(ng, idx, axis=0)
        nrm *= (np.copysign(inv_len, dot) * np.float32(-1.0))[:, None]
        tn = np.take(tn, idx)
        o = np.take(orig, idx, axis=0)
        if self.check_cameras and idx.shape[0] > 0:
            codes[idx] = _CAMERA
            t = np.take(tfar, idx)
            start = d * t[:, None]
            start += o                                              # exact hit points
            start += nrm * np.float32(_SURFACE_EPS)
            m = start.shape[0]
            if cams.shape[0] == 1:
                cam = cams[0][:, None, :]                            # (2, 1, 3)
            else:
                cam = np.take(cams, (idx + a) // n_frame, axis=0).transpose(1, 0, 2)
            vec = cam - start[None, :, :]                            # (2, m, 3)
            dist = np.sqrt(vec[..., 0] ** 2 + vec[..., 1] ** 2 + vec[..., 2] ** 2)
            vec /= dist[..., None]
            dist -= np.float32(_SURFACE_EPS)
            fdot = vec[..., 0] * nrm[:, 0] + vec[..., 1] * nrm[:, 1] + vec[..., 2] * nrm[:, 2]
            facing = (fdot[0] > 0.0) & (fdot[1] > 0.0)
            if np.all(facing):
                fi = None
                k = m
                starts = np.concatenate([start, start])
                dirs = vec.reshape(2 * m, 3)
                tmax = dist.reshape(2 * m)
            else:
                fi = np.flatnonzero(facing)
                k = fi.shape[0]
                starts = np.take(start, fi, axis=0)
                starts = np.concatenate([starts, starts])
                dirs = np.ascontiguousarray(np.take(vec, fi, axis=1).reshape(2 * k, 3))
                tmax = np.ascontiguousarray(np.take(dist, fi, axis=1).reshape(2 * k))
            if k > 0:
                occ = self._scene.run(starts, dirs, dists=tmax, query='OCCLUDED')
                visible = occ[:k] < 0
                visible &= occ[k:] < 0
                sel = np.flatnonzero(visible) if fi is None else fi[visible]
            else:
                sel = np.zeros(0, dtype=np.intp)
            if sel.shape[0] < m:
                idx, d, cos_i, tn, nrm, o = (np.take(x, sel, axis=0)
                                             for x in (idx, d, cos_i, tn, nrm, o))
        codes[idx] = _KEPT
        pts = d * tn[:, None]
        pts += o
        rr = np.float32(self.standoff) / tn
        inten = cos_i * rr * rr
        return (idx + a, pts, inten.astype(np.float32, copy=False),
                nrm if with_normals else None)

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
