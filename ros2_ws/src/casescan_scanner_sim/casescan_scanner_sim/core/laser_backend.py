"""The interface between the laser model and its ray-casting backends (ROS-free).

:class:`~.laser.LaserScanner` validates its parameters, draws the random numbers, and turns
the backends' per-ray outcomes into frames. A backend does the per-ray work of a batch of
frames: it places the primary rays on the laser lines (:meth:`LaserBackend.sample`), casts
them and applies the model's filters (:meth:`LaserBackend.scan`: closest hit, occluder,
incidence, depth band with noise, stereo-camera visibility), and exposes the raw closest
hit (:meth:`LaserBackend.cast`). Two implement it:

* :class:`~.laser_embreex.EmbreexBackend`: numpy around ``embreex``. Always available; it
  is the fallback and the reference the native backend is tested against.
* :class:`~.laser_native.NativeBackend`: the C kernel of :mod:`.native` (Embree 4 directly,
  native threads), with the certified stereo test.

Both apply the same float32 arithmetic in the same order and keep the same points on the
same rays (``test_core_native.py``); :func:`backend_types` lists them for the contract
test (``test_core_stereo.py``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Dict, Optional, Protocol, runtime_checkable

import numpy as np

from casescan_scanner_sim.core.laser_pattern import LaserPattern

#: Outcome code of a ray: the number of nested filters it passed, i.e. the first filter
#: that rejected it (``MISS`` ... ``CAMERA``), or ``KEPT``.
MISS, OCCLUDER, INCIDENCE, BAND, CAMERA, KEPT = range(6)
#: Number of outcome codes.
N_CODES = 6
#: Stereo-camera tests: ``'certified'`` decides most points without a ray query (native
#: backend only, see :mod:`.laser_native`), ``'per_point'`` makes one occlusion query per
#: camera and point. Both keep the same points.
STEREO_TESTS = ('certified', 'per_point')


@dataclass(frozen=True)
class LaserModel:
    """The validated scalar parameters of the laser model that the backends apply.

    :ivar standoff: best standoff, m (intensity reference).
    :ivar standoff_min: near end of the depth band, m.
    :ivar standoff_max: far end of the depth band, m.
    :ivar accuracy: range noise, m (1 sigma).
    :ivar tan_u: ``tan(fan_angle / 2)``.
    :ivar tan_v: ``tan(sector_angle / 2)``.
    :ivar cos_max_incidence: cosine of the largest accepted incidence angle.
    :ivar surface_eps: camera rays start this far off the surface along its normal, m.
    :ivar pattern: the laser line pattern.
    """

    standoff: float
    standoff_min: float
    standoff_max: float
    accuracy: float
    tan_u: float
    tan_v: float
    cos_max_incidence: float
    surface_eps: float
    pattern: LaserPattern


@dataclass
class BatchRays:
    """The primary rays of a batch of ``K`` frames (``R`` rays, frame by frame).

    :ivar directions: ``(R, 3)`` float32 unit directions, workpiece frame.
    :ivar dz: ``(R,)`` float32 viewing-axis component of each scanner-frame direction
        (depth = ``t * dz``).
    :ivar tmax: ``(R,)`` float32 primary-ray ``tfar`` (``standoff_max / dz``).
    :ivar line: ``(R,)`` uint16 laser line of each ray.
    :ivar frame: ``(R,)`` integer frame of each ray, in ``[0, K)``.
    :ivar counts: ``(K,)`` rays per frame.
    """

    directions: np.ndarray
    dz: np.ndarray
    tmax: np.ndarray
    line: np.ndarray
    frame: np.ndarray
    counts: np.ndarray


@dataclass
class BatchHits:
    """What a batch of rays measured.

    :ivar index: ``(M,)`` ascending indices of the rays that kept a point.
    :ivar points: ``(M, 3)`` float32 noisy points, workpiece frame, m.
    :ivar intensity: ``(M,)`` float32 relative intensity.
    :ivar normals: ``(M, 3)`` float32 unit normals facing the scanner, or ``None``.
    :ivar codes: ``(R,)`` int8 outcome code of every ray (``MISS`` ... ``KEPT``).
    """

    index: np.ndarray
    points: np.ndarray
    intensity: np.ndarray
    normals: Optional[np.ndarray]
    codes: np.ndarray


@runtime_checkable
class LaserBackend(Protocol):
    """Per-ray work of the laser model over one scene (workpiece, then occluders).

    :ivar name: the backend's name (``LaserScanner(backend=...)``).
    :ivar camera_rays: camera occlusion queries made so far.
    :ivar stereo_test: the stereo test in use, one of :data:`STEREO_TESTS`.
    """

    name: ClassVar[str]
    camera_rays: int
    stereo_test: str

    def sample(self, n: int, jitter: np.ndarray, phases: np.ndarray,
               rotations: np.ndarray) -> BatchRays:
        """Place ``n`` rays on the laser lines of each of ``K`` frames.

        :param n: rays per frame.
        :param jitter: ``(K, n)`` uniform numbers in ``[0, 1)``.
        :param phases: ``(K,)`` line phases.
        :param rotations: ``(K, 3, 3)`` float32 scanner-to-workpiece rotations.
        :returns: the batch's rays (a frame whose lines all miss the field gets none).
        """

    def scan(self, rays: BatchRays, origins: np.ndarray, eps: Optional[np.ndarray],
             cameras: np.ndarray, *, check_cameras: bool, measure_occluders: bool,
             with_normals: bool) -> BatchHits:
        """Cast the rays and apply the filters.

        :param rays: the batch's rays.
        :param origins: ``(K, 3)`` scanner origin of each frame, workpiece frame, m.
        :param eps: ``(R,)`` float32 standard normal range noise, or ``None``.
        :param cameras: ``(2, K, 3)`` float32 camera centres per frame, workpiece frame.
        :param check_cameras: apply the stereo-camera test.
        :param measure_occluders: points on occluder meshes count.
        :param with_normals: return the normals.
        :returns: what the rays measured.
        """

    def cast(self, origins: np.ndarray, directions: np.ndarray,
             tfar: Optional[np.ndarray]) -> Dict[str, np.ndarray]:
        """One raw closest-hit query (no filtering).

        :param origins: ``(N, 3)`` float32 origins; ``directions`` ``(N, 3)`` float32.
        :param tfar: ``(N,)`` float32 largest ray parameters, or ``None`` (unbounded).
        :returns: ``geomID``, ``primID``, ``tfar``, ``Ng`` (as :meth:`.LaserScanner.cast`).
        """

    def close(self) -> None:
        """Release worker threads (the backend stays usable)."""


def backend_types() -> Dict[str, Any]:
    """Return the backend classes by name (imported here, so this module stays light)."""
    from casescan_scanner_sim.core.laser_embreex import EmbreexBackend
    from casescan_scanner_sim.core.laser_native import NativeBackend
    return {EmbreexBackend.name: EmbreexBackend, NativeBackend.name: NativeBackend}
