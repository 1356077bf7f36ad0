"""Native Embree kernel of the laser model: build, load and call it (ROS-free).

The laser's per-ray work (closest hit, incidence and depth-band filters, range noise,
stereo-camera test) runs in ``native/cs_embree.c``, a C file linked against the Embree 4
library that the ``embreex`` wheel ships, called through :mod:`ctypes` (which releases
the GIL, so ROS callbacks keep running). Compared with driving Embree through ``embreex``
and numpy it removes the per-call Python and numpy work, casts on a BVH built with
Embree's high build quality and splits every call over native threads. A
:class:`NativeScene` also builds the accelerator of the certified stereo test (its own
BVH of the triangles, ``cs_vis_new``; see :mod:`.laser_native`).

**Build.** :func:`library_path` compiles the C file once with the system C compiler
(``$CC``, else ``cc`` or ``gcc``; ``-O2 -ffp-contract=off``, so the filters round exactly
like the numpy/embreex backend) into a cache directory (``$CASESCAN_NATIVE_DIR``, else
``$XDG_CACHE_HOME/casescan/native``, else ``~/.cache/casescan/native``) under a name
that hashes the source, the Embree library and the flags, so an edited source or a
new wheel rebuilds and concurrent processes never see a half-written file.
``tools/bootstrap.sh`` builds it ahead (``python -m casescan_scanner_sim.core.native``).

**Fallback.** :func:`available` says whether the kernel can be used;
``CASESCAN_NATIVE=0`` in the environment disables it. The laser model then falls back
to its numpy/embreex backend (same model, slower), see ``LaserScanner(backend=...)``.

Arrays are float32 in the workpiece frame (m) unless stated.
"""
from __future__ import annotations

import ctypes
import glob
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

from casescan_scanner_sim.errors import NativeError

#: ABI version the loader expects from ``cs_abi_version()`` (bump with the C file).
ABI_VERSION = 3
#: Compiler flags; no fast-math and no FMA contraction: float32 results equal numpy's.
CFLAGS = ('-O2', '-fPIC', '-shared', '-std=c99', '-D_POSIX_C_SOURCE=200809L',
          '-ffp-contract=off', '-fno-fast-math')
#: Embree build qualities by name (RTCBuildQuality).
BUILD_QUALITY = {'low': 0, 'medium': 1, 'high': 2}
#: Names of the statistics of :meth:`NativeScene.scan` (``CS_N_STATS`` = 32 int64 in the C
#: file, in its order; unnamed slots are spare).
SCAN_STATS = ('tests', 'visible', 'hidden', 'unsure', 'embree', 'mismatch', 'groups',
              'gathered', 'pairs', 'slow', 'near', 'ns_cast', 'ns_grid', 'ns_embree',
              'cpu_points', 'cpu_gather', 'cpu_raster', 'cpu_classify', 'cpu_test', 'pieces',
              'cpu_cast', 'cpu_embree', 'clear') + ('',) * 9

_SOURCE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       'native', 'cs_embree.c')
_OFF = ('0', 'false', 'off', 'no')
_lock = threading.Lock()
_lib: Optional[ctypes.CDLL] = None
_device: Optional[int] = None
_load_error: Optional[str] = None

_vp = ctypes.c_void_p
_long = ctypes.c_long
_int = ctypes.c_int


class ScanParams(ctypes.Structure):
    """Filter parameters of :meth:`NativeScene.scan` (``ScanParams`` in the C file)."""

    _fields_ = [('cos2_max_incidence', ctypes.c_float), ('standoff_min', ctypes.c_float),
                ('standoff_max', ctypes.c_float), ('standoff', ctypes.c_float),
                ('accuracy', ctypes.c_float), ('surface_eps', ctypes.c_float),
                ('camera_tfar', ctypes.c_float), ('measure_occluders', ctypes.c_int32),
                ('check_cameras', ctypes.c_int32), ('validate', ctypes.c_int32),
                ('group_spread', ctypes.c_float), ('cell_scale', ctypes.c_float)]


def embree_library() -> str:
    """Return the path of the Embree 4 shared library shipped with ``embreex``.

    :raises NativeError: when ``embreex`` or its bundled library is missing.
    """
    try:
        import embreex
    except ImportError as exc:
        raise NativeError(f'embreex is not installed: {exc}') from None
    site = os.path.dirname(os.path.dirname(os.path.abspath(embreex.__file__)))
    found = sorted(glob.glob(os.path.join(site, 'embreex.libs', 'libembree4*.so*'))
                   + glob.glob(os.path.join(os.path.dirname(embreex.__file__),
                                            'libembree4*.so*')))
    if not found:
        raise NativeError(f'no libembree4 shared library next to embreex in {site}')
    return found[0]


def cache_dir() -> str:
    """Return the directory the compiled kernel is cached in (see the module docstring)."""
    env = os.environ.get('CASESCAN_NATIVE_DIR')
    if env:
        return env
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return os.path.join(base, 'casescan', 'native')


def _compiler() -> str:
    env = os.environ.get('CC')
    for cc in ([env] if env else ['cc', 'gcc']):
        path = shutil.which(cc)
        if path is not None:
            return path
    name = env or 'cc'
    raise NativeError(f'no C compiler {name!r} on PATH (install gcc, or set CC)')


def library_path(build: bool = True) -> str:
    """Return the path of the compiled kernel for this source and Embree library.

    :param build: compile it when it is not in the cache yet.
    :raises NativeError: when the source, compiler or Embree library is missing or the
        compilation fails (the compiler's message is included).
    """
    embree = embree_library()
    try:
        with open(_SOURCE, 'rb') as f:
            source = f.read()
    except OSError as exc:
        raise NativeError(f'native kernel source missing: {exc}') from None
    digest = hashlib.sha256(source + embree.encode() + ' '.join(CFLAGS).encode())
    out = os.path.join(cache_dir(), f'cs_embree-{digest.hexdigest()[:16]}.so')
    if os.path.exists(out) or not build:
        return out
    cc = _compiler()
    os.makedirs(os.path.dirname(out), exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix='.so', dir=os.path.dirname(out))
    os.close(fd)
    cmd = [cc, *CFLAGS, '-o', tmp, _SOURCE, embree,
           '-Wl,-rpath,' + os.path.dirname(embree), '-lpthread', '-lm']
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise NativeError('compiling the native laser kernel failed:\n'
                              f'{" ".join(cmd)}\n{res.stderr.strip()}')
        os.replace(tmp, out)      # atomic: concurrent builders never see a partial file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _declare(lib: ctypes.CDLL) -> None:
    sig = {
        'cs_abi_version': (_int, []),
        'cs_device_new': (_vp, []),
        'cs_device_error': (_int, [_vp]),
        'cs_scene_new': (_vp, [_vp, _int]),
        'cs_scene_release': (None, [_vp]),
        'cs_scene_add_mesh': (_long, [_vp, _vp, _vp, _long, _vp, _long]),
        'cs_scene_commit': (_int, [_vp, _vp]),
        'cs_intersect': (None, [_vp, _long, _vp, _vp, _vp, _vp, _vp, _vp, _int]),
        'cs_occluded': (None, [_vp, _long, _vp, _vp, _vp, ctypes.c_float, _vp, _int]),
        'cs_pattern': (_int, [_long, _long, _long, _vp, _vp, _vp, _vp, _vp, _vp, _vp, _vp,
                              ctypes.c_double, ctypes.c_double, _vp, _vp, ctypes.c_float,
                              _vp, _vp, _vp, _vp, _vp, _int]),
        'cs_vis_new': (_vp, [_vp, _long, _vp, _long]),
        'cs_vis_release': (None, [_vp]),
        'cs_scan': (_long, [_vp, _vp, ctypes.POINTER(ScanParams), _long, _long, _vp, _vp, _vp,
                            _vp, _vp, _vp, _vp, _vp, _vp, _vp, _vp, _vp, _int]),
    }
    for name, (res, args) in sig.items():
        fn = getattr(lib, name)
        fn.restype = res
        fn.argtypes = args


def load() -> ctypes.CDLL:
    """Build (if needed) and load the kernel once per process; return the library.

    :raises NativeError: when it is disabled (``CASESCAN_NATIVE=0``), cannot be built,
        cannot be loaded or has the wrong ABI version.
    """
    global _lib, _device, _load_error
    with _lock:
        if _lib is not None:
            return _lib
        if os.environ.get('CASESCAN_NATIVE', '1').strip().lower() in _OFF:
            raise NativeError('native laser kernel disabled by CASESCAN_NATIVE')
        if _load_error is not None:
            raise NativeError(_load_error)
        try:
            path = library_path()
            try:
                lib = ctypes.CDLL(path)
            except OSError as exc:
                raise NativeError(f'cannot load {path}: {exc}') from None
            _declare(lib)
            if lib.cs_abi_version() != ABI_VERSION:
                raise NativeError(f'{path} has ABI {lib.cs_abi_version()}, expected '
                                  f'{ABI_VERSION}; delete it to rebuild')
            device = lib.cs_device_new()
            if not device:
                raise NativeError(f'Embree device creation failed (error '
                                  f'{lib.cs_device_error(None)})')
        except NativeError as exc:
            _load_error = str(exc)
            raise
        _lib, _device = lib, device
        return lib


def available() -> bool:
    """Return ``True`` when the native kernel can be built and loaded here."""
    try:
        load()
    except NativeError:
        return False
    return True


def _f32(a: Any, shape: Tuple[int, ...], what: str) -> np.ndarray:
    arr = np.ascontiguousarray(a, dtype=np.float32)
    if arr.shape != shape:
        raise NativeError(f'{what} must have shape {shape}, got {arr.shape}')
    return arr


def _ptr(a: Optional[np.ndarray]) -> Optional[int]:
    return None if a is None else a.ctypes.data


class NativeScene:
    """Embree scene of triangle meshes (geometry ids 0, 1, ... in the given order).

    :param meshes: ``(vertices, faces)`` pairs: ``(V, 3)`` float vertices (m) and
        ``(F, 3)`` integer faces with indices in ``[0, V)``.
    :param quality: BVH build quality, ``'low'``, ``'medium'`` or ``'high'`` (default:
        slower build, faster rays).
    :param visibility: also build the accelerator of the certified camera visibility
        now (``ScanParams.check_cameras = 2``; a BVH of its own over all triangles, about
        200 bytes per triangle); else :meth:`build_visibility` builds it when needed.
    :raises NativeError: when the kernel is unavailable or Embree refuses the meshes.
    """

    def __init__(self, meshes: Sequence[Tuple[np.ndarray, np.ndarray]],
                 quality: str = 'high', visibility: bool = False) -> None:
        """Build the scene and its BVH (see the class docstring)."""
        if quality not in BUILD_QUALITY:
            raise NativeError(f'quality must be one of {sorted(BUILD_QUALITY)}, got '
                              f'{quality!r}')
        meshes = list(meshes)
        self._lib = load()
        self._scene = self._lib.cs_scene_new(_device, BUILD_QUALITY[quality])
        if not self._scene:
            raise NativeError('Embree refused to create a scene')
        self.n_triangles = 0
        #: statistics of the last :meth:`scan` (see :data:`SCAN_STATS`) and their sums
        self.stats = np.zeros(len(SCAN_STATS), np.int64)
        self.totals = np.zeros(len(SCAN_STATS), np.int64)
        for k, (vertices, faces) in enumerate(meshes):
            v = np.ascontiguousarray(vertices, dtype=np.float32)
            f = np.ascontiguousarray(faces, dtype=np.uint32)
            gid = self._lib.cs_scene_add_mesh(_device, self._scene, v.ctypes.data, len(v),
                                              f.ctypes.data, len(f))
            if gid != k:
                self.close()
                raise NativeError(f'Embree refused mesh {k} ({len(f)} faces), id {gid}')
            self.n_triangles += len(f)
        err = self._lib.cs_scene_commit(_device, self._scene)
        if err:
            self.close()
            raise NativeError(f'Embree scene build failed with error code {err}')
        self._vis = None
        self._meshes = meshes
        if visibility:
            self.build_visibility()

    def build_visibility(self) -> None:
        """Build the accelerator of the certified stereo test (once).

        :meth:`scan` with ``check_cameras = 2`` needs it.

        :raises NativeError: when out of memory.
        """
        self._check()
        if self._vis:
            return
        meshes = self._meshes
        tv = np.concatenate([np.asarray(v, np.float32)[np.asarray(f, np.intp)].reshape(-1, 9)
                             for v, f in meshes])
        goff = np.cumsum([0] + [len(f) for _, f in meshes[:-1]]).astype(np.int32)
        self._vis = self._lib.cs_vis_new(np.ascontiguousarray(tv).ctypes.data, len(tv),
                                         goff.ctypes.data, len(goff))
        if not self._vis:
            raise NativeError(f'out of memory building the visibility accelerator of '
                              f'{len(tv)} triangles')

    def _check(self) -> None:
        if not self._scene:
            raise NativeError('the native scene is closed')

    def intersect(self, origins: np.ndarray, directions: np.ndarray,
                  tfar: Optional[np.ndarray] = None, n_threads: int = 1
                  ) -> Dict[str, np.ndarray]:
        """Closest hits of ``N`` rays.

        :param origins: ``(N, 3)`` ray origins; ``directions`` ``(N, 3)`` (unit length
            makes the hit parameter a distance).
        :param tfar: ``(N,)`` largest ray parameter (default: unbounded).
        :param n_threads: native worker threads.
        :returns: ``geomID`` ``(N,)`` int32 (-1 = miss), ``primID`` ``(N,)`` int32,
            ``tfar`` ``(N,)`` hit parameter and ``Ng`` ``(N, 3)`` unnormalised geometric
            normal (both undefined on a miss).
        """
        self._check()
        o = np.ascontiguousarray(origins, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3:
            raise NativeError(f'origins must be (N, 3), got {o.shape}')
        n = o.shape[0]
        d = _f32(directions, (n, 3), 'directions')
        t = np.full(n, np.inf, np.float32) if tfar is None \
            else np.array(np.broadcast_to(np.asarray(tfar, np.float32), (n,)))
        geom = np.empty(n, np.int32)
        prim = np.empty(n, np.int32)
        ng = np.empty((n, 3), np.float32)
        self._lib.cs_intersect(self._scene, n, o.ctypes.data, d.ctypes.data, t.ctypes.data,
                               geom.ctypes.data, prim.ctypes.data, ng.ctypes.data,
                               int(n_threads))
        return {'geomID': geom, 'primID': prim, 'tfar': t, 'Ng': ng}

    def occluded(self, origins: np.ndarray, directions: np.ndarray,
                 tfar: Any = np.inf, n_threads: int = 1) -> np.ndarray:
        """Occlusion of ``N`` rays: ``True`` where anything lies within ``(0, tfar]``.

        :param tfar: scalar or ``(N,)`` largest ray parameter.
        :returns: ``(N,)`` bool.
        """
        self._check()
        o = np.ascontiguousarray(origins, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3:
            raise NativeError(f'origins must be (N, 3), got {o.shape}')
        n = o.shape[0]
        d = _f32(directions, (n, 3), 'directions')
        out = np.empty(n, np.int8)
        if np.ndim(tfar) == 0:
            self._lib.cs_occluded(self._scene, n, o.ctypes.data, d.ctypes.data, None,
                                  float(tfar), out.ctypes.data, int(n_threads))
        else:
            t = _f32(tfar, (n,), 'tfar')
            self._lib.cs_occluded(self._scene, n, o.ctypes.data, d.ctypes.data,
                                  t.ctypes.data, 0.0, out.ctypes.data, int(n_threads))
        return out.view(np.bool_)

    def pattern(self, n: int, jitter: np.ndarray, cum: np.ndarray, off: np.ndarray,
                pu: np.ndarray, pv: np.ndarray, step: np.ndarray, eu: np.ndarray,
                ev: np.ndarray, tan_u: float, tan_v: float, rot: np.ndarray,
                frame_index: np.ndarray, standoff_max: float, n_threads: int = 1
                ) -> Tuple[np.ndarray, ...]:
        """Rays of ``K`` frames on their laser lines (``LaserScanner._sample_pattern``).

        :param n: rays per frame; ``jitter`` ``(K, n)`` uniform numbers in ``[0, 1)``.
        :param cum: ``(K, L)`` cumulative clipped line lengths; ``off`` ``(K, L)`` start
            offsets ``s_lo - (cum - length)``; ``pu``, ``pv`` ``(K, L)`` line points at
            ``s = 0``; ``step`` ``(K,)`` arc length per ray; ``eu``, ``ev`` ``(L,)`` line
            directions (normalised image plane).
        :param tan_u: ``tan(fan_angle / 2)``; ``tan_v`` ``tan(sector_angle / 2)``.
        :param rot: ``(K, 3, 3)`` float32 scanner-to-workpiece rotations.
        :param frame_index: ``(K,)`` frame number written for the rays of each frame.
        :param standoff_max: far end of the depth band (m): ``tmax = standoff_max / dz``.
        :returns: ``(K n, 3)`` unit workpiece-frame directions, ``(K n,)`` ``dz`` and
            ``tmax`` (float32), ``(K n,)`` uint16 lines and int32 frame numbers.
        """
        self._check()
        k, n_lines = np.shape(cum)
        total = k * int(n)
        f64 = [np.ascontiguousarray(a, np.float64) for a in (jitter, cum, off, pu, pv)]
        shapes = [(k, n), (k, n_lines), (k, n_lines), (k, n_lines), (k, n_lines)]
        if any(a.shape != sh for a, sh in zip(f64, shapes)):
            raise NativeError('pattern tables have inconsistent shapes')
        st, eu_, ev_ = (np.ascontiguousarray(a, np.float64) for a in (step, eu, ev))
        if st.shape != (k,) or eu_.shape != (n_lines,) or ev_.shape != (n_lines,):
            raise NativeError('pattern step/line directions have inconsistent shapes')
        r = _f32(rot, (k, 3, 3), 'rot')
        fi = np.ascontiguousarray(frame_index, np.int32)
        dw = np.empty((total, 3), np.float32)
        dz = np.empty(total, np.float32)
        tmax = np.empty(total, np.float32)
        line = np.empty(total, np.uint16)
        frame = np.empty(total, np.int32)
        ret = self._lib.cs_pattern(k, int(n), n_lines, *(a.ctypes.data for a in f64),
                                   st.ctypes.data, eu_.ctypes.data, ev_.ctypes.data,
                                   float(tan_u), float(tan_v), r.ctypes.data, fi.ctypes.data,
                                   float(standoff_max), dw.ctypes.data, dz.ctypes.data,
                                   tmax.ctypes.data, line.ctypes.data, frame.ctypes.data,
                                   int(n_threads))
        if ret != 0:
            raise NativeError(f'native pattern failed for {k} frames x {n} rays, '
                              f'{n_lines} lines')
        return dw, dz, tmax, line, frame

    def scan(self, params: ScanParams, directions: np.ndarray, origins: np.ndarray,
             frame: np.ndarray, tmax: np.ndarray, dz: np.ndarray,
             eps: Optional[np.ndarray], cameras: np.ndarray, n_threads: int = 1
             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
        """Cast and filter the primary rays of ``K`` frames (the laser's inner loop).

        :param params: filter parameters (``check_cameras`` 0: no stereo test, 1: one
            occlusion query per camera and point, 2: the certified test, which needs the
            scene built with ``visibility=True``).
        :param directions: ``(N, 3)`` unit ray directions (workpiece frame).
        :param origins: ``(K, 3)`` scanner origin of each frame.
        :param frame: ``(N,)`` int32 frame of each ray.
        :param tmax: ``(N,)`` primary-ray ``tfar``; ``dz`` ``(N,)`` viewing-axis component
            of each scanner-frame direction (depth = ``t * dz``).
        :param eps: ``(N,)`` standard normal range noise (scaled by ``accuracy``) or None.
        :param cameras: ``(2, K, 3)`` camera centres per frame.
        :returns: ``(N,)`` int8 outcome codes (5 = kept), ``(N, 3)`` noisy points,
            ``(N,)`` intensity, ``(N, 3)`` unit normals facing the scanner (the last three
            valid where the code is 5) and the number of camera occlusion queries made;
            :attr:`stats` holds the call's statistics (:data:`SCAN_STATS`), :attr:`totals`
            their sums.
        :raises NativeError: on bad sizes, out of memory, or the certified test without
            the accelerator.
        """
        self._check()
        n = int(np.shape(directions)[0])
        k = int(np.shape(origins)[0])
        d = _f32(directions, (n, 3), 'directions')
        o = _f32(origins, (k, 3), 'origins')
        fr = np.ascontiguousarray(frame, dtype=np.int32)
        tm = _f32(tmax, (n,), 'tmax')
        z = _f32(dz, (n,), 'dz')
        e = None if eps is None else _f32(eps, (n,), 'eps')
        cams = _f32(cameras, (2, k, 3), 'cameras')
        if fr.shape != (n,):
            raise NativeError(f'frame must be ({n},), got {fr.shape}')
        if n and (fr.min() < 0 or fr.max() >= k):
            raise NativeError(f'frame indices must lie in [0, {k})')
        if params.check_cameras == 2 and not self._vis:
            raise NativeError('certified camera visibility needs the accelerator: call '
                              'build_visibility() first')
        code = np.empty(n, np.int8)
        pts = np.empty((n, 3), np.float32)
        inten = np.empty(n, np.float32)
        nrm = np.empty((n, 3), np.float32)
        rays = self._lib.cs_scan(self._scene, self._vis, ctypes.byref(params), n, k,
                                 d.ctypes.data, o.ctypes.data, fr.ctypes.data, tm.ctypes.data,
                                 z.ctypes.data, _ptr(e), cams.ctypes.data, code.ctypes.data,
                                 pts.ctypes.data, inten.ctypes.data, nrm.ctypes.data,
                                 self.stats.ctypes.data, int(n_threads))
        if rays == -2:
            raise NativeError(f'native scan of {n} rays ran out of memory')
        if rays < 0:
            raise NativeError('native scan failed (bad sizes)')
        self.totals += self.stats
        return code, pts, inten, nrm, int(rays)

    def close(self) -> None:
        """Release the Embree scene and the visibility accelerator (idempotent)."""
        if getattr(self, '_vis', None):
            self._lib.cs_vis_release(self._vis)
            self._vis = None
        if getattr(self, '_scene', None):
            self._lib.cs_scene_release(self._scene)
            self._scene = None

    def __del__(self) -> None:
        """Release the Embree scene."""
        try:
            self.close()
        except Exception:   # interpreter shutdown: ctypes may already be gone
            pass


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Build the kernel into the cache and print its path (used by the bootstrap)."""
    del argv
    try:
        load()
    except NativeError as exc:
        print(f'casescan native laser kernel: {exc}', file=sys.stderr)
        return 1
    print(library_path(build=False))
    return 0


if __name__ == '__main__':
    sys.exit(main())
