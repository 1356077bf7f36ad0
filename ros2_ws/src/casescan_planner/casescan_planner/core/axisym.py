"""Fit an axisymmetric casing to a mesh: units, axis, workpiece frame, wall profile, residuals.

Steps of :func:`fit_axisymmetric` (each documented at its function):

1. **Checks** (:func:`check_mesh`): a non-empty, finite, watertight, consistently wound
   triangle mesh below :data:`MAX_MESH_FACES` faces.
2. **Units** (:func:`detect_units`): metres if the largest extent lies in
   [:data:`MIN_EXTENT_M`, :data:`MAX_EXTENT_M`], millimetres if it lies in
   [:data:`MIN_EXTENT_MM`, :data:`MAX_EXTENT_MM`] (i.e. 0.05-20 m), else the units are unknown
   and the user must say them.
3. **Axis** (:func:`fit_axis`): on a surface of revolution every surface normal line meets the
   axis. With the axis through point ``c`` with direction ``a`` (Pluecker moment
   ``m = a x c``) that is the linear condition ``a . (p x n) - m . n = 0`` per face
   (centroid ``p``, normal ``n``; on a tessellated surface of revolution the centroids lie
   off their normal's meridian plane by a fraction of a facet, alternately to either side,
   which averages out); the area-weighted least-squares solution
   with ``|a| = 1`` is the smallest eigenvector of a 3x3 Schur complement, re-weighted
   (Huber) so that non-axisymmetric features (pocket side walls, bosses) do not pull it. No
   file placement is assumed. When several axes fit the normals about equally (a sphere, a
   cube: every normal line passes through the centre), the one with the least spread of the
   radius around it (:func:`radius_spread`) wins; two with no spread (a sphere) are "no axis
   found".
4. **Bottom** (:func:`fit_axis`, ``up``): by default the end of the axis toward the file's
   ``-z`` is the bottom (CAD files keep their up direction); if the axis lies within
   :data:`HORIZONTAL_AXIS_DEG` of the file's xy plane, the narrow end is the bottom (the part
   widens upward, as the paper's casing). ``up='widening'`` / ``'narrowing'`` or an explicit
   file-frame vector override it. Workpiece frame: origin on the axis at the lowest point of
   the part, z up the axis, x the file's x (else y) projected normal to the axis. A file
   already in that frame (axis within :data:`SNAP_ANGLE` of z, centre within
   :data:`SNAP_OFFSET`) keeps its coordinates exactly.
5. **Profile** (:func:`extract_profile`, after step 6): the mesh is cut by meridian
   half-planes every ``cut_spacing`` of arc at the largest radius; each cut's wall section
   is scan-converted on an ``(r, z)`` grid and the cuts are summed to the share of the
   circumference that has material at each grid point. The nominal wall is where that
   share is at least ``min_share`` (10 %): lands and ribs between pockets are nominal wall,
   pockets are features; bosses on less than 10 % of the circumference are features. Its
   boundary (contour) is simplified to a polygon (Douglas-Peucker, 1.5 grid cells); each
   edge is re-fitted to the mesh vertices near it (the line through two of them that most
   others lie on, then total least squares on those, :func:`_fit_edge`), edges the grid
   adds at corners are dropped (:func:`_drop_grid_edges`) and the corners are the
   intersections of adjacent lines. So the profile is exact to the vertex precision for
   tessellated CAD surfaces of revolution, independent of the grid.
6. **Axisymmetric?** (:func:`radius_spread`, right after the axis): the outer radius about
   the axis, per height and azimuth sector, must not vary around the circumference by more
   than ``max_asymmetry`` (2 %) of the mean radius (RMS), else the part is refused with that
   residual. Pockets and bosses stay far below (the largest radius of a sector counts).
7. **Residuals** (:func:`profile_residuals`): sampled surface points whose normal lies within
   30 deg of the meridian plane and faces like the nearest segment are assigned to it; the
   deviation is the distance from the segment along its normal, reported as a radius
   deviation for walls and an axial one for faces (RMS, max, share within
   :data:`NOMINAL_TOL`), per segment and per section.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple, Union

import contourpy
import numpy as np
import trimesh

from casescan_planner.core.profile import ANGLE_TOL, WallProfile
from casescan_planner.errors import CasingError, MeshError

#: Largest mesh accepted (faces).
MAX_MESH_FACES = 5_000_000
#: Extents (largest side of the bounding box) taken as metres / millimetres.
MIN_EXTENT_M, MAX_EXTENT_M = 0.02, 20.0
MIN_EXTENT_MM, MAX_EXTENT_MM = 50.0, 20000.0
#: Axes within this angle of the file's xy plane use the widening rule for the bottom, deg.
HORIZONTAL_AXIS_DEG = 10.0
#: A fitted axis this close to the file's z axis keeps the file frame (rad, m).
SNAP_ANGLE = 2e-6
SNAP_OFFSET = 2e-6
#: Faces used for the axis fit (a random subset of larger meshes, fixed seed: a subset
#: breaks the pairing of a facet's two triangles, so the fit is then about 1e-5 rad off).
AXIS_FIT_POINTS = 2_000_000
#: Faces of the robust iterations before the final ones on every face.
AXIS_SUBSET = 100_000
#: Share of the circumference with material that makes nominal wall.
MIN_SHARE = 0.10
#: Largest RMS spread of the outer radius around the circumference, share of the mean radius.
MAX_ASYMMETRY = 0.02
#: Deviation counted as "on the nominal profile" in the residual share, m.
NOMINAL_TOL = 1e-4
#: Grid cells of the profile extraction at most.
MAX_GRID_CELLS = 8_000_000
#: Surface samples of the residuals at most.
MAX_SAMPLES = 100_000

UpRule = Union[str, Sequence[float]]


@dataclass(frozen=True)
class UnitsChoice:
    """The length unit of a mesh file and why.

    :param units: ``'m'`` or ``'mm'``.
    :param scale: factor from file units to metres.
    :param reason: the rule that decided, with the extent.
    """

    units: str
    scale: float
    reason: str


@dataclass(frozen=True, eq=False)
class AxisFit:
    """Fitted axis of a mesh and the transform to the workpiece frame.

    :param direction: ``(3,)`` unit axis direction in the file frame, bottom to top.
    :param origin: ``(3,)`` bottom centre in the file frame, file units.
    :param matrix: ``(4, 4)`` homogeneous map from file coordinates (file units) to the
        workpiece frame (m): ``p_wp = (matrix @ [p, 1])[:3]`` (rotation times scale).
    :param rms_miss: RMS distance between the inlier face-normal lines (through the face
        centroids) and the axis, m: about a sixth of a facet width times the radius on a
        tessellated surface of revolution (centroids lie off the meridian of their normal).
    :param inlier_share: area share of the faces whose normal lines meet the axis (inliers
        of the robust fit).
    :param bottom_rule: how the bottom end was chosen.
    :param kept_file_frame: the file was already in the workpiece frame.
    """

    direction: np.ndarray
    origin: np.ndarray
    matrix: np.ndarray
    rms_miss: float
    inlier_share: float
    bottom_rule: str
    kept_file_frame: bool

    @property
    def tilt(self) -> float:
        """Angle between the axis and the file's +z axis, rad."""
        return math.acos(float(np.clip(self.direction[2], -1.0, 1.0)))

    def describe(self, units: str = 'm') -> str:
        """Return a one-line description (direction, bottom centre, tilt, residual)."""
        d, o = self.direction, self.origin
        return (f'axis (file frame) direction ({d[0]:.6f}, {d[1]:.6f}, {d[2]:.6f}), bottom '
                f'centre ({o[0]:.5f}, {o[1]:.5f}, {o[2]:.5f}) {units}, tilt '
                f'{math.degrees(self.tilt):.4f} deg from file z, face normal lines miss it by '
                f'{self.rms_miss * 1e6:.1f} um RMS ({self.inlier_share * 100:.1f} % of the '
                f'area); bottom: {self.bottom_rule}')


@dataclass(frozen=True)
class Residual:
    """Deviation of the mesh surface from (part of) the profile.

    :param rms: RMS deviation, m (radius for walls, axial for faces).
    :param max_abs: largest absolute deviation, m.
    :param nominal_share: area share within :data:`NOMINAL_TOL` of the profile.
    :param area: mesh area assigned, m^2.
    """

    rms: float
    max_abs: float
    nominal_share: float
    area: float

    def describe(self) -> str:
        """Return ``RMS .. mm, max .. mm, .. % on nominal``."""
        return (f'RMS {self.rms * 1000:.3f} mm, max {self.max_abs * 1000:.3f} mm, '
                f'{self.nominal_share * 100:.1f} % within {NOMINAL_TOL * 1000:g} mm')


@dataclass(frozen=True)
class FitOptions:
    """Options of :func:`fit_axisymmetric`.

    :param min_share: circumference share with material that makes nominal wall.
    :param max_asymmetry: refusal threshold: RMS spread of the outer radius around the
        circumference / mean radius (:func:`radius_spread`).
    :param cut_spacing: arc between meridian cuts at the largest radius, m.
    :param grid: extraction grid cell, m (``None``: a sixth of the estimated wall, clamped
        to [0.05, 2] mm and to :data:`MAX_GRID_CELLS`).
    :param angle_tol: edges within this of radial (axial) become faces (cylinders), rad.
    """

    min_share: float = MIN_SHARE
    max_asymmetry: float = MAX_ASYMMETRY
    cut_spacing: float = 0.012
    grid: Optional[float] = None
    angle_tol: float = ANGLE_TOL


@dataclass(frozen=True, eq=False)
class AxisymmetricFit:
    """Everything :func:`fit_axisymmetric` found.

    :param mesh: the mesh in the workpiece frame, m.
    :param profile: the nominal wall section.
    :param axis: the axis and transform.
    :param units: the unit decision.
    :param segment_residuals: per segment of the profile.
    :param section_residuals: per section name.
    :param asymmetry: all walls together (the refusal criterion).
    :param grid: extraction grid cell, m.
    :param cuts: meridian half-plane cuts used.
    :param notes: remarks for the user (units converted, frame changed, ...).
    """

    mesh: trimesh.Trimesh
    profile: WallProfile
    axis: AxisFit
    units: UnitsChoice
    segment_residuals: Tuple[Residual, ...]
    section_residuals: Dict[str, Residual]
    asymmetry: Residual
    grid: float
    cuts: int
    notes: Tuple[str, ...] = field(default_factory=tuple)

    def report(self) -> List[str]:
        """Human-readable lines: units, axis, sections with residuals, segments."""
        lines = [f'units: {self.units.units} ({self.units.reason})',
                 self.axis.describe(self.units.units),
                 f'profile: {len(self.profile.segments)} segments from {self.cuts} meridian '
                 f'cuts on a {self.grid * 1000:.3f} mm grid; all walls: '
                 f'{self.asymmetry.describe()}']
        for sec in self.profile.sections:
            res = self.section_residuals.get(sec.name)
            lines.append('  ' + sec.describe(self.profile)
                         + (f'; {res.describe()}' if res is not None else ''))
        return lines


class MeshArrays:
    """Arrays of a triangle mesh computed once (trimesh re-hashes its caches on every access).

    :param vertices: ``(N, 3)`` positions, m.
    :param faces: ``(M, 3)`` vertex indices.
    :param face_normals: ``(M, 3)`` unit normals (computed if None).
    :param face_areas: ``(M,)`` areas (computed if None).
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray,
                 face_normals: Optional[np.ndarray] = None,
                 face_areas: Optional[np.ndarray] = None) -> None:
        self.vertices = np.ascontiguousarray(vertices, dtype=float)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if face_normals is None or face_areas is None:
            tri = self.vertices[self.faces]
            cr = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            dbl = np.linalg.norm(cr, axis=1)
            face_areas = 0.5 * dbl
            with np.errstate(invalid='ignore', divide='ignore'):
                face_normals = cr / dbl[:, None]
            face_normals[dbl == 0] = 0.0
        self.face_normals = face_normals
        self.face_areas = face_areas
        self.area = float(face_areas.sum())

    @classmethod
    def of(cls, mesh: 'trimesh.Trimesh | MeshArrays') -> 'MeshArrays':
        """Return ``mesh`` itself or its arrays."""
        if isinstance(mesh, MeshArrays):
            return mesh
        return cls(mesh.vertices, mesh.faces)

    @property
    def extent(self) -> float:
        """Largest side of the bounding box."""
        return float(np.max(np.ptp(self.vertices, axis=0)))

    def volume(self) -> float:
        """Return the signed enclosed volume, m^3: positive for outward normals."""
        tri = self.vertices[self.faces]
        return float(np.einsum('ij,ij->i', tri[:, 0],
                               np.cross(tri[:, 1], tri[:, 2])).sum()) / 6.0

    def sample(self, count: int, seed: int = 0) -> Tuple[np.ndarray, np.ndarray]:
        """Area-uniform random surface points (fixed seed).

        :param count: number of points.
        :param seed: random seed.
        :returns: ``(points (count, 3), face index (count,))``.
        """
        rng = np.random.default_rng(seed)
        cum = np.cumsum(self.face_areas)
        f = np.minimum(np.searchsorted(cum, rng.random(count) * cum[-1]), len(cum) - 1)
        r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
        tri = self.vertices[self.faces[f]]
        pts = ((1.0 - r1)[:, None] * tri[:, 0] + (r1 * (1.0 - r2))[:, None] * tri[:, 1]
               + (r1 * r2)[:, None] * tri[:, 2])
        return pts, f

    def transformed(self, matrix: np.ndarray) -> 'MeshArrays':
        """Arrays after a similarity ``p -> matrix @ [p, 1]`` (rotation times uniform scale)."""
        A = matrix[:3, :3]
        s = float(np.cbrt(np.linalg.det(A)))
        R = A / s
        return MeshArrays(self.vertices @ A.T + matrix[:3, 3], self.faces,
                          self.face_normals @ R.T, self.face_areas * s * s)

    def trimesh(self) -> trimesh.Trimesh:
        """Return a trimesh of these arrays (no processing)."""
        return trimesh.Trimesh(vertices=self.vertices, faces=self.faces,
                               face_normals=self.face_normals, process=False)


# ------------------------------------------------------------------------ checks, units
def check_mesh(mesh: trimesh.Trimesh, where: str = '') -> None:
    """Refuse meshes that cannot be a casing solid.

    :param mesh: the mesh.
    :param where: source for messages (`` (file)``).
    :raises MeshError: not a triangle mesh, empty, too large, non-finite, not watertight,
        inconsistent winding.
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise MeshError(f'not a triangle mesh{where}: got {type(mesh).__name__}')
    if len(mesh.faces) == 0 or len(mesh.vertices) < 4:
        raise MeshError(f'mesh is empty{where}: {len(mesh.vertices)} vertices, '
                        f'{len(mesh.faces)} faces')
    if len(mesh.faces) > MAX_MESH_FACES:
        raise MeshError(f'mesh too large{where}: {len(mesh.faces)} faces > '
                        f'{MAX_MESH_FACES}; decimate it first')
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f'mesh has NaN or infinite vertices{where}')
    if not mesh.is_watertight:
        raise MeshError(f'mesh is not watertight (not a closed manifold solid){where}: the '
                        'wall must be a closed surface with outer, inner and rim faces; close '
                        'its holes and merge duplicate vertices (export the solid, not a '
                        'surface) and load it again')
    if not mesh.is_winding_consistent:
        raise MeshError(f'mesh faces are not consistently oriented{where}: fix the normals '
                        '(all pointing out of the material) and load it again')


def detect_units(extent: float, units: str = 'auto', where: str = '') -> UnitsChoice:
    """Decide the length unit of a mesh from its largest extent (see the module docstring).

    :param extent: largest side of the bounding box, file units.
    :param units: ``'auto'``, ``'m'`` or ``'mm'``.
    :param where: source for messages.
    :returns: the decision.
    :raises MeshError: on unknown units or a size no casing has.
    """
    if units not in ('auto', 'm', 'mm'):
        raise MeshError(f"units must be 'auto', 'm' or 'mm', got {units!r}")
    if units == 'm' or (units == 'auto' and MIN_EXTENT_M <= extent <= MAX_EXTENT_M):
        scale, name = 1.0, 'm'
        reason = ('given' if units == 'm' else
                  f'largest extent {extent:.6g} lies in [{MIN_EXTENT_M:g}, {MAX_EXTENT_M:g}]: '
                  'metres')
    elif units == 'mm' or (units == 'auto' and MIN_EXTENT_MM <= extent <= MAX_EXTENT_MM):
        scale, name = 0.001, 'mm'
        reason = ('given' if units == 'mm' else
                  f'largest extent {extent:.6g} lies in [{MIN_EXTENT_MM:g}, {MAX_EXTENT_MM:g}]: '
                  f'millimetres, scaled by 0.001 to {extent * 0.001:.4f} m')
    else:
        raise MeshError(
            f'unknown units{where}: the largest extent is {extent:.6g} file units, which is '
            f'no casing size in metres ({MIN_EXTENT_M:g}-{MAX_EXTENT_M:g}) or millimetres '
            f'({MIN_EXTENT_MM:g}-{MAX_EXTENT_MM:g}); export the mesh in m or mm, or pass the '
            "units ('m' or 'mm') explicitly")
    size = extent * scale
    if not MIN_EXTENT_M <= size <= MAX_EXTENT_M:
        raise MeshError(f'mesh size {size:.6g} m in {name}{where} is outside '
                        f'[{MIN_EXTENT_M:g}, {MAX_EXTENT_M:g}] m: check the units')
    return UnitsChoice(name, scale, reason)


# --------------------------------------------------------------------------------- axis
def _line_complex(pxn: np.ndarray, n: np.ndarray, w: np.ndarray
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares axis of the normal lines (see the module docstring, step 3).

    :param pxn: ``(N, 3)`` cross products of the points (normalised coordinates) and their
        normals.
    :param n: ``(N, 3)`` unit normals.
    :param w: ``(N,)`` weights.
    :returns: ``(eigenvalues (3,), eigenvectors (3, 3) columns, m-map (3, 3), weight sum)``:
        candidate axis ``a = vecs[:, k]`` has moment ``m = mmap @ a``.
    """
    wp = pxn * w[:, None]
    A, B, C = wp.T @ pxn, -(wp.T @ n), (n * w[:, None]).T @ n
    Cinv = np.linalg.pinv(C)
    S = A - B @ Cinv @ B.T
    vals, vecs = np.linalg.eigh(0.5 * (S + S.T))
    return vals, vecs, -Cinv @ B.T, np.asarray(float(w.sum()))


def _miss(pxn: np.ndarray, n: np.ndarray, a: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Linear residual ``a . (p x n) - m . n`` (= (p - c) . (n x a)) per point."""
    return pxn @ a - n @ m


def _irls_step(pxn: np.ndarray, n: np.ndarray, w: np.ndarray, a: np.ndarray, m: np.ndarray,
               hard: bool) -> Tuple[np.ndarray, np.ndarray, float]:
    """One re-weighted solve of the axis: Huber weights, or rejection beyond 4 sigma.

    :returns: ``(axis, moment, change of the axis)``.
    """
    e = _miss(pxn, n, a, m)
    sigma = max(1.4826 * float(np.median(np.abs(e))), 1e-9)
    if hard:
        ww = w * (np.abs(e) <= 4.0 * sigma)
    else:
        ww = w * np.minimum(1.0, 2.0 * sigma / np.maximum(np.abs(e), 1e-300))
    _, vec, mmap, _ = _line_complex(pxn, n, ww)
    a_new = vec[:, 0] * (1.0 if vec[:, 0] @ a >= 0 else -1.0)
    return a_new, mmap @ a_new, float(np.linalg.norm(a_new - a))


def fit_axis(mesh: 'trimesh.Trimesh | MeshArrays', *, up: UpRule = 'auto',
             scale: float = 1.0, where: str = '') -> AxisFit:
    """Fit the axis of revolution of a mesh and choose the workpiece frame.

    :param mesh: the mesh in the file frame, already scaled to metres.
    :param up: bottom rule: ``'auto'`` (see the module docstring), ``'widening'`` (narrow
        end at the bottom), ``'narrowing'`` (wide end at the bottom) or a file-frame vector
        the axis must point along.
    :param scale: file units to metres (for :attr:`AxisFit.matrix` and ``origin``).
    :param where: source for messages.
    :returns: the fit.
    :raises MeshError: when no axis is found (normals meet several axes equally well, or
        none: too few usable faces).
    """
    mesh = MeshArrays.of(mesh)
    idx = np.arange(len(mesh.faces))
    if len(idx) > AXIS_FIT_POINTS:
        idx = np.sort(np.random.default_rng(0).choice(len(idx), AXIS_FIT_POINTS, replace=False))
    c = mesh.vertices[mesh.faces[idx]].mean(axis=1)
    n = mesh.face_normals[idx]
    w = mesh.face_areas[idx]
    good = np.isfinite(n).all(axis=1) & (w > 0)
    c, n, w = c[good], n[good], w[good]
    if len(w) < 6:
        raise MeshError(f'no axis found{where}: fewer than 6 faces with an area')
    c0 = np.average(c, axis=0, weights=w)
    s0 = float(np.sqrt(np.average(np.sum((c - c0) ** 2, axis=1), weights=w)))
    pxn = np.cross((c - c0) / s0, n)
    # robust iterations on a subset, then the last two on every face (a subset breaks the
    # pairing of a facet's two triangles, whose centroid offsets cancel)
    sub = np.arange(len(w))
    if len(sub) > AXIS_SUBSET:
        sub = np.sort(np.random.default_rng(1).choice(len(w), AXIS_SUBSET, replace=False))
    ps, ns, ws = pxn[sub], n[sub], w[sub]
    vals, vecs, mmap, _ = _line_complex(ps, ns, ws)
    candidates = [k for k in range(3) if vals[k] <= 4.0 * vals[0] + 1e-9 * max(vals[2], 1e-30)]
    fits = []
    for k in candidates:
        a = vecs[:, k]
        m = mmap @ a
        for it in range(10):
            a, m, change = _irls_step(ps, ns, ws, a, m, hard=it >= 3)
            if it >= 3 and change < 1e-10:
                break
        if len(sub) < len(w):
            for _ in range(2):
                a, m, _ = _irls_step(pxn, n, w, a, m, hard=True)
        e = _miss(pxn, n, a, m)
        sigma = max(1.4826 * float(np.median(np.abs(e))), 1e-9)
        fits.append((a, m, np.abs(e) <= 3.0 * sigma, e))
    if len(fits) == 1:
        best = fits[0]
    else:
        spreads = [radius_spread(mesh, f[0], c0 + s0 * np.cross(f[1], f[0]))[0]
                   for f in fits]
        order = np.argsort(spreads)
        size = mesh.extent
        if spreads[order[1]] <= 5e-3 * size:
            raise MeshError(
                f'no axis found{where}: the surface normals meet several axes equally well and '
                f'the radius spreads no more about one than about another '
                f'({spreads[order[0]] * 1000:.3f} and {spreads[order[1]] * 1000:.3f} mm RMS: a '
                'sphere has no single axis); a casing needs walls around one axis')
        best = fits[int(order[0])]
    a, m, inl, e = best
    sin_na = np.linalg.norm(np.cross(n, a), axis=1)
    ok = inl & (sin_na > 0.2)
    miss = np.abs(e[ok]) / sin_na[ok] * s0
    rms_miss = float(np.sqrt(np.average(miss ** 2, weights=w[ok]))) if ok.any() else 0.0
    share = float(w[inl].sum() / w.sum())
    point = c0 + s0 * np.cross(m, a)                                # on the axis, metres
    a, rule = _orient(mesh, a, point, up, where)
    return _frame(mesh, a, point, scale, rms_miss, share, rule)


def radius_spread(mesh: 'trimesh.Trimesh | MeshArrays', a: np.ndarray, point: np.ndarray,
                  samples: int = 20_000) -> Tuple[float, float]:
    """RMS spread of the outer radius about an axis, over azimuth, per height.

    Area-sampled surface points (fixed seed) are binned by axial height (40 bins) and
    azimuth (24 sectors); the largest radius per cell is compared with its bin's mean over
    the sectors. Zero for a surface of revolution about that axis.

    :param mesh: the mesh (metres).
    :param a: unit axis direction.
    :param point: a point on the axis.
    :param samples: surface samples.
    :returns: ``(RMS spread, mean outer radius)``, m.
    """
    pts, _ = MeshArrays.of(mesh).sample(samples, seed=0)
    d = pts - point
    t = d @ a
    perp = d - np.outer(t, a)
    rad = np.linalg.norm(perp, axis=1)
    ex = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    ex /= np.linalg.norm(ex)
    ey = np.cross(a, ex)
    phi = np.arctan2(perp @ ey, perp @ ex)
    tb = np.clip(((t - t.min()) / max(float(np.ptp(t)), 1e-12) * 40).astype(int), 0, 39)
    pb = np.clip(((phi + np.pi) / (2 * np.pi) * 24).astype(int), 0, 23)
    cell = np.full((40, 24), np.nan)
    np.fmax.at(cell, (tb, pb), rad)
    full = np.all(np.isfinite(cell), axis=1)
    if not full.any():
        return float('inf'), float(rad.mean())
    c = cell[full]
    return float(np.sqrt(np.mean((c - c.mean(axis=1, keepdims=True)) ** 2))), float(c.mean())


def _end_radii(mesh: MeshArrays, a: np.ndarray, point: np.ndarray
               ) -> Tuple[float, float]:
    """Largest radius about the axis near the low and the high end (5 % of the length)."""
    d = mesh.vertices - point
    t = d @ a
    rad = np.linalg.norm(d - np.outer(t, a), axis=1)
    lo, hi = float(t.min()), float(t.max())
    band = 0.05 * (hi - lo)
    return float(rad[t <= lo + band].max()), float(rad[t >= hi - band].max())


def _orient(mesh: MeshArrays, a: np.ndarray, point: np.ndarray, up: UpRule,
            where: str) -> Tuple[np.ndarray, str]:
    """Choose the sign of the axis (the bottom end), see the module docstring.

    :returns: ``(axis pointing up, rule text)``.
    :raises MeshError: on a bad ``up``.
    """
    if isinstance(up, str):
        if up not in ('auto', 'widening', 'narrowing'):
            raise MeshError(f"up must be 'auto', 'widening', 'narrowing' or a 3-vector, "
                            f'got {up!r}')
        r_lo, r_hi = _end_radii(mesh, a, point)
        tilt_from_xy = math.degrees(math.asin(min(1.0, abs(float(a[2])))))
        if up == 'auto' and tilt_from_xy >= HORIZONTAL_AXIS_DEG:
            s = 1.0 if a[2] > 0 else -1.0
            return s * a, ("the end toward the file's -z (file up direction kept; axis "
                           f'{90.0 - tilt_from_xy:.2f} deg from file z)')
        if abs(r_hi - r_lo) <= 0.005 * max(r_hi, r_lo):
            s = 1.0 if (a[2], a[1], a[0]) >= (0.0, 0.0, 0.0) else -1.0
            return s * a, (f'both ends equally wide ({r_lo:.4f} m): the end toward the '
                           "file's -z (then -y, -x)")
        widen = up != 'narrowing'
        s = 1.0 if (r_hi > r_lo) == widen else -1.0
        why = ('axis across the file z axis: ' if up == 'auto' else f'up={up!r}: ')
        return s * a, why + ('the narrow end' if widen else 'the wide end')
    v = np.asarray(up, dtype=float).ravel()
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0.0:
        raise MeshError(f'up must be a finite non-zero 3-vector, got {up!r}')
    if abs(float(v @ a)) < 1e-3 * np.linalg.norm(v):
        raise MeshError(f'up vector {v.tolist()} is perpendicular to the fitted axis '
                        f'{a.round(6).tolist()}{where}: it cannot choose the bottom')
    return (a if v @ a > 0 else -a), f'the end opposite the given up vector {v.tolist()}'


def _frame(mesh: MeshArrays, a: np.ndarray, point: np.ndarray, scale: float,
           rms_miss: float, share: float, rule: str) -> AxisFit:
    """Workpiece frame of a fitted axis (see the module docstring, step 4)."""
    v = mesh.vertices
    z_low = float(((v - point) @ a).min())
    origin = point + z_low * a
    angle = math.acos(float(np.clip(a[2], -1.0, 1.0)))
    keep = angle < SNAP_ANGLE and float(np.hypot(origin[0], origin[1])) < SNAP_OFFSET
    if keep:
        R = np.eye(3)
        origin = np.array([0.0, 0.0, float(v[:, 2].min())])
        a = np.array([0.0, 0.0, 1.0])
    else:
        ex = np.array([1.0, 0.0, 0.0]) - a[0] * a
        if np.linalg.norm(ex) < 0.3:
            ex = np.array([0.0, 1.0, 0.0]) - a[1] * a
        ex /= np.linalg.norm(ex)
        R = np.vstack([ex, np.cross(a, ex), a])
    M = np.eye(4)
    M[:3, :3] = R * scale
    M[:3, 3] = -R @ origin
    keep = keep and abs(origin[2]) < SNAP_OFFSET
    return AxisFit(direction=a, origin=origin / scale, matrix=M, rms_miss=rms_miss,
                   inlier_share=share, bottom_rule=rule, kept_file_frame=bool(keep))


# ------------------------------------------------------------------------------ profile
def _face_azimuth_spans(V: np.ndarray, F: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Azimuth interval ``[lo, lo + span]`` of every face, lo in [0, pi) (mod pi)."""
    phi = np.arctan2(V[:, 1], V[:, 0])
    p0 = phi[F[:, 0]]
    d1 = (phi[F[:, 1]] - p0 + np.pi) % (2 * np.pi) - np.pi
    d2 = (phi[F[:, 2]] - p0 + np.pi) % (2 * np.pi) - np.pi
    lo = p0 + np.minimum(0.0, np.minimum(d1, d2))
    span = np.maximum(0.0, np.maximum(d1, d2)) - np.minimum(0.0, np.minimum(d1, d2))
    rmin = np.min(np.hypot(V[F, 0], V[F, 1]), axis=1)
    span[rmin < 1e-9] = np.pi                       # faces touching the axis: always cut
    return lo % np.pi, span


def _cut_segments(V: np.ndarray, F: np.ndarray, thetas: np.ndarray
                  ) -> Tuple[np.ndarray, np.ndarray]:
    """Intersect the mesh with full meridian planes.

    :param V: vertices, workpiece frame.
    :param F: faces.
    :param thetas: ``(K,)`` plane azimuths in [0, pi).
    :returns: ``(cut index (S,), segments (S, 4) = e0, z0, e1, z1)`` with ``e`` the signed
        distance from the axis along the plane's direction ``(cos t, sin t, 0)``.
    """
    lo, span = _face_azimuth_spans(V, F)
    order = np.argsort(lo)
    lo_s, span_s = lo[order], span[order]
    smax = float(span_s.max()) if len(span_s) else 0.0
    cuts, segs = [], []
    for k, th in enumerate(thetas):
        idx = []
        for t in (th, th + np.pi):
            a = int(np.searchsorted(lo_s, t - smax, side='left'))
            b = int(np.searchsorted(lo_s, t, side='right'))
            sel = np.arange(a, b)
            sel = sel[lo_s[sel] + span_s[sel] >= t]
            idx.append(order[sel])
        cand = np.concatenate(idx)
        if smax >= 0.5 * np.pi:       # a face may be met at both t and t + pi
            cand = np.unique(cand)
        if cand.size == 0:
            continue
        fv = F[cand]                                            # (C, 3)
        P = V[fv]                                               # (C, 3, 3)
        ct, st = math.cos(th), math.sin(th)
        d = -st * P[..., 0] + ct * P[..., 1]                    # (C, 3)
        s = d >= 0.0
        pts = []
        valid = []
        for i, j in ((0, 1), (1, 2), (2, 0)):
            cross = s[:, i] != s[:, j]
            den = d[:, i] - d[:, j]
            t = np.where(cross, d[:, i] / np.where(den == 0, 1.0, den), 0.0)
            q = P[:, i] + t[:, None] * (P[:, j] - P[:, i])
            pts.append(np.column_stack([ct * q[:, 0] + st * q[:, 1], q[:, 2]]))
            valid.append(cross)
        valid_a = np.stack(valid, axis=1)                       # (C, 3)
        two = valid_a.sum(axis=1) == 2
        if not two.any():
            continue
        pts_a = np.stack(pts, axis=1)[two]                      # (C', 3, 2)
        va = valid_a[two]
        first = np.argmax(va, axis=1)
        second = 2 - np.argmax(va[:, ::-1], axis=1)
        rows = np.arange(len(first))
        seg = np.hstack([pts_a[rows, first], pts_a[rows, second]])
        segs.append(seg)
        cuts.append(np.full(len(seg), k))
    if not segs:
        return np.zeros(0, dtype=int), np.zeros((0, 4))
    return np.concatenate(cuts), np.vstack(segs)


def _share_field(cut: np.ndarray, seg: np.ndarray, n_cuts: int, r_edges: Tuple[float, int],
                 z_edges: Tuple[float, int], h: float) -> np.ndarray:
    """Count, per grid point, the half-plane cuts whose wall section contains it.

    :param cut: ``(S,)`` full-plane cut index per segment.
    :param seg: ``(S, 4)`` segments ``e0, z0, e1, z1``.
    :param n_cuts: number of full-plane cuts.
    :param r_edges: ``(r of the first column centre, column count)``.
    :param z_edges: ``(z of the first row centre, row count)``.
    :param h: cell size, m.
    :returns: ``(rows, cols)`` counts (0 .. 2 n_cuts).
    """
    r0, nr = r_edges
    z0, nz = z_edges
    za, zb = np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])
    j0 = np.ceil((za - z0) / h).astype(np.int64)
    j1 = np.ceil((zb - z0) / h).astype(np.int64)             # rows j0 .. j1-1 cross
    j0, j1 = np.clip(j0, 0, nz), np.clip(j1, 0, nz)
    cnt = j1 - j0
    keep = cnt > 0
    seg, cut, j0, cnt = seg[keep], cut[keep], j0[keep], cnt[keep]
    rep = np.repeat(np.arange(len(seg)), cnt)
    rows = j0[rep] + (np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt, cnt))
    zr = z0 + rows * h
    e0, zz0, e1, zz1 = seg[rep, 0], seg[rep, 1], seg[rep, 2], seg[rep, 3]
    e = e0 + (zr - zz0) * (e1 - e0) / (zz1 - zz0)
    key_cut = cut[rep]
    group = key_cut * (nz + 1) + rows
    span = 4.0 * (float(np.abs(e).max()) + 1.0)
    order = np.argsort(group * span + e, kind='stable')
    e, rows, group = e[order], rows[order], group[order]
    starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
    sizes = np.diff(np.r_[starts, len(group)])
    even = np.repeat(sizes % 2 == 0, sizes)
    rank = np.arange(len(group)) - np.repeat(starts, sizes)
    a_idx = np.flatnonzero(even & (rank % 2 == 0))
    ea, eb, rr = e[a_idx], e[a_idx + 1], rows[a_idx]
    width = nr + 2
    D = np.zeros(nz * width, dtype=np.int64)

    def add(lo: np.ndarray, hi: np.ndarray, r: np.ndarray) -> None:
        c0 = np.clip(np.ceil((lo - r0) / h), 0, nr + 1).astype(np.int64)
        c1 = np.clip(np.ceil((hi - r0) / h), 0, nr + 1).astype(np.int64)
        ok = c1 > c0
        D[:] += np.bincount(r[ok] * width + c0[ok], minlength=D.size)
        D[:] -= np.bincount(r[ok] * width + c1[ok], minlength=D.size)

    pos = eb > 0.0
    add(np.maximum(ea[pos], 0.0), eb[pos], rr[pos])
    neg = ea < 0.0
    add(np.maximum(-eb[neg], 0.0), -ea[neg], rr[neg])
    D = D.reshape(nz, width)
    return np.cumsum(D, axis=1)[:, :nr]


def _douglas_peucker(pts: np.ndarray, tol: float) -> np.ndarray:
    """Simplify an open polyline (keeps both ends).

    :param pts: ``(N, 2)`` points.
    :param tol: largest distance of a dropped point from the simplified line.
    :returns: indices of the kept points.
    """
    keep = np.zeros(len(pts), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = pts[i], pts[j]
        e = b - a
        length = float(np.hypot(*e))
        q = pts[i + 1:j] - a
        if length == 0.0:
            d = np.hypot(q[:, 0], q[:, 1])
        else:
            d = np.abs(q[:, 0] * e[1] - q[:, 1] * e[0]) / length
        k = int(np.argmax(d))
        if d[k] > tol:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


def _simplify_loop(loop: np.ndarray, tol: float) -> np.ndarray:
    """Douglas-Peucker of a closed loop split at its two most distant points."""
    if np.allclose(loop[0], loop[-1]):
        loop = loop[:-1]
    i0 = 0
    i1 = int(np.argmax(np.hypot(*(loop - loop[i0]).T)))
    i0 = int(np.argmax(np.hypot(*(loop - loop[i1]).T)))
    loop = np.roll(loop, -i0, axis=0)
    i1 = (i1 - i0) % len(loop)
    first = _douglas_peucker(loop[:i1 + 1], tol)
    second = _douglas_peucker(np.vstack([loop[i1:], loop[:1]]), tol) + i1
    idx = np.concatenate([first, second[1:-1]])
    return loop[idx]


def _fit_edge(pts: np.ndarray, a: np.ndarray, b: np.ndarray, band: float, reach: float
              ) -> Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Robust total-least-squares line of the mesh vertices along the coarse edge ``ab``.

    Candidates: points within ``band`` of the edge, up to ``reach`` beyond its ends. The
    line through the pair of candidates (all pairs, or 800 seeded random ones) that has the
    most candidates within ``band / 30`` and runs within 30 deg of the edge wins; its inliers
    are fitted by total least squares, the band tightened to five robust sigmas twice.

    :param pts: candidate ``(r, z)`` points.
    :param a: start of the coarse edge.
    :param b: end of the coarse edge.
    :param band: distance band around the edge, m.
    :param reach: how far beyond its ends the edge may extend (the contour cuts corners), m.
    :returns: ``(point on the line, unit direction, the supporting points)`` or None if too
        few points support it (fewer than two, or spanning less than a fifth of the edge).
    """
    e = b - a
    length = float(np.hypot(*e))
    u = e / length
    t = ((pts - a) @ u) / length
    off = np.abs((pts - a) @ np.array([-u[1], u[0]]))
    s = pts[(t >= -reach / length) & (t <= 1.0 + reach / length) & (off <= band)]
    if len(s) < 2:
        return None
    rng = np.random.default_rng(0)
    sub = s if len(s) <= 2000 else s[rng.choice(len(s), 2000, replace=False)]
    n = len(sub)
    if n <= 60:
        i, j = np.triu_indices(n, 1)
    else:
        i, j = rng.integers(0, n, 800), rng.integers(0, n, 800)
        keep = i != j
        i, j = i[keep], j[keep]
    d = sub[j] - sub[i]
    dl = np.hypot(d[:, 0], d[:, 1])
    ok = (dl > 0) & (np.abs(d @ u) >= math.cos(math.radians(30.0)) * np.maximum(dl, 1e-300))
    if not ok.any():
        return None
    i, j, d, dl = i[ok], j[ok], d[ok], dl[ok]
    nrm = np.column_stack([-d[:, 1], d[:, 0]]) / dl[:, None]
    res = np.abs(sub @ nrm.T - np.einsum('pk,pk->p', sub[i], nrm)[None, :]).T
    tol = band / 30.0
    score = (res <= tol).sum(axis=1) - np.minimum(res, tol).sum(axis=1) / tol * 1e-3
    best = int(np.argmax(score))
    c, dd = sub[i[best]], d[best] / dl[best]
    lim = tol
    for _ in range(3):
        sel = np.abs((s - c) @ np.array([-dd[1], dd[0]])) <= lim
        if sel.sum() < 2:
            return None
        inl = s[sel]
        c = inl.mean(axis=0)
        _, _, vt = np.linalg.svd(inl - c, full_matrices=False)
        dd = vt[0] * (1.0 if vt[0] @ u >= 0 else -1.0)
        r = np.abs((inl - c) @ np.array([-dd[1], dd[0]]))
        lim = min(lim, max(5.0 * 1.4826 * float(np.median(r)), 1e-7))
    along = (inl - a) @ u
    if float(along.max() - along.min()) < 0.2 * length:
        return None
    return c, dd, inl


def _intersect(c1: np.ndarray, d1: np.ndarray, c2: np.ndarray, d2: np.ndarray
               ) -> Optional[np.ndarray]:
    """Intersection of two lines, None if (nearly) parallel."""
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-4:
        return None
    w = c2 - c1
    t = (w[0] * d2[1] - w[1] * d2[0]) / den
    return c1 + t * d1


def extract_profile(mesh: 'trimesh.Trimesh | MeshArrays', options: FitOptions = FitOptions(),
                    where: str = '') -> Tuple[WallProfile, float, int, List[str]]:
    """Extract the nominal wall section of a mesh in the workpiece frame.

    :param mesh: the mesh, workpiece frame, m.
    :param options: fit options.
    :param where: source for messages.
    :returns: ``(profile, grid cell m, number of half-plane cuts, notes)``.
    :raises MeshError: if no wall section is found, the section falls apart into several
        pieces, or the profile is degenerate.
    """
    mesh = MeshArrays.of(mesh)
    V, F = mesh.vertices, mesh.faces
    r_v = np.hypot(V[:, 0], V[:, 1])
    r_max = float(r_v.max())
    z_lo, z_hi = float(V[:, 2].min()), float(V[:, 2].max())
    notes: List[str] = []
    t_est = 2.0 * abs(mesh.volume()) / max(mesh.area, 1e-300)
    h = options.grid if options.grid is not None else min(max(t_est / 6.0, 5e-5), 2e-3)
    r_lo = max(0.0, float(r_v.min()) - 4 * h)
    while ((r_max - r_lo) / h + 8) * ((z_hi - z_lo) / h + 8) > MAX_GRID_CELLS:
        h *= 1.25
    if h > t_est / 4.0:
        notes.append(f'profile grid {h * 1000:.3f} mm is coarse for the wall (about '
                     f'{t_est * 1000:.2f} mm): fine features of the section may be lost')
    n_full = int(min(1440, max(90, math.ceil(math.pi * r_max / options.cut_spacing))))
    thetas = (np.arange(n_full) + 0.5) * (math.pi / n_full)
    cut, seg = _cut_segments(V, F, thetas)
    r_first = r_lo - 3 * h
    nr = int(math.ceil((r_max + 3 * h - r_first) / h)) + 1
    z_first = z_lo - 3 * h
    nz = int(math.ceil((z_hi + 3 * h - z_first) / h)) + 1
    count = _share_field(cut, seg, n_full, (r_first, nr), (z_first, nz), h)
    share = count / (2.0 * n_full)
    r_cols = r_first + h * np.arange(nr)
    z_rows = z_first + h * np.arange(nz)
    gen = contourpy.contour_generator(x=r_cols, y=z_rows, z=share,
                                      line_type=contourpy.LineType.Separate)
    loops = [ln for ln in gen.lines(options.min_share) if len(ln) >= 4]
    if not loops:
        raise MeshError(f'no wall section found{where}: no region of the (r, z) plane has '
                        f'material on {options.min_share * 100:.0f} % of the circumference')
    areas = [abs(_loop_area(ln)) for ln in loops]
    main = int(np.argmax(areas))
    others = [a for k, a in enumerate(areas) if k != main and a > 0.01 * areas[main]]
    if others:
        sizes = ', '.join(f'{a * 1e6:.0f}' for a in [areas[main]] + others)
        raise MeshError(f'the wall section falls apart{where}: {len(others) + 1} separate '
                        f'pieces in (r, z) (areas {sizes} mm^2); casescan models one closed '
                        'wall around one axis')
    coarse = _simplify_loop(np.asarray(loops[main]), 1.5 * h)
    key = np.unique(np.round(r_v, 12) + 1j * np.round(V[:, 2], 12))
    pts = np.column_stack([key.real, key.imag])
    lines: List[Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]] = []
    for k in range(len(coarse)):
        a, b = coarse[k], coarse[(k + 1) % len(coarse)]
        band, reach = 3.0 * h, 12.0 * h
        lo = np.minimum(a, b) - reach
        hi = np.maximum(a, b) + reach
        box = pts[(pts[:, 0] >= lo[0]) & (pts[:, 0] <= hi[0]) & (pts[:, 1] >= lo[1])
                  & (pts[:, 1] <= hi[1])]
        fit = _fit_edge(box, a, b, band, reach) if len(box) >= 2 else None
        if fit is None:
            e = (b - a) / float(np.hypot(*(b - a)))
            lines.append((0.5 * (a + b), e, None))
        else:
            lines.append(fit)
    coarse, lines = _drop_grid_edges(coarse, lines, pts, h)
    for c, d, own in lines:
        if own is None:
            notes.append(f'profile edge near r {c[0]:.4f} m, z {c[1]:.4f} m has no mesh '
                         'vertices along it: kept at the grid precision')
    corners = []
    for k in range(len(coarse)):
        c1, d1, _ = lines[k - 1]
        c2, d2, _ = lines[k]
        p = _intersect(c1, d1, c2, d2)
        if p is None or float(np.hypot(*(p - coarse[k]))) > 10.0 * h:
            q = coarse[k]
            p = 0.5 * (c1 + ((q - c1) @ d1) * d1 + c2 + ((q - c2) @ d2) * d2)
        corners.append(p)
    try:
        profile = WallProfile.from_polygon(np.asarray(corners), angle_tol=options.angle_tol,
                                           what=f'wall section of the mesh{where}')
    except CasingError as exc:
        raise MeshError(str(exc)) from exc
    return profile, h, 2 * n_full, notes


def _same_line(l1: Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]],
               l2: Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]], tol: float) -> bool:
    """Whether two fitted lines coincide (parallel within 1e-6 rad, offset within ``tol``)."""
    (c1, d1, _), (c2, d2, _) = l1, l2
    if abs(d1[0] * d2[1] - d1[1] * d2[0]) > 1e-6:
        return False
    return abs((c2 - c1) @ np.array([-d1[1], d1[0]])) <= tol


def _drop_grid_edges(coarse: np.ndarray,
                     lines: List[Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]],
                     pts: np.ndarray, h: float
                     ) -> Tuple[np.ndarray, List[Tuple[np.ndarray, np.ndarray,
                                                       Optional[np.ndarray]]]]:
    """Remove the edges the grid adds at corners (the contour cuts corners).

    1. Consecutive edges fitted to the same line are one edge.
    2. An edge without mesh vertices of its own, or whose vertices all lie on its
       neighbours' lines while those meet at a mesh vertex, is dropped (shortest first; a
       chamfer's neighbours meet where the mesh has no vertex, so chamfers stay).

    :param coarse: ``(N, 2)`` simplified contour corners (edge ``k`` from corner ``k``).
    :param lines: fitted line per edge ``(point, direction, supporting points or None)``.
    :param pts: unique ``(r, z)`` of the mesh vertices.
    :param h: grid cell, m.
    :returns: the remaining corners and lines.
    """
    lines = list(lines)
    changed = True
    while changed and len(lines) > 3:
        changed = False
        for k in range(len(lines)):
            j = (k + 1) % len(lines)
            if _same_line(lines[k], lines[j], 1e-6):
                own = [x for x in (lines[k][2], lines[j][2]) if x is not None]
                keep = lines[k] if lines[k][2] is not None else lines[j]
                lines[k] = (keep[0], keep[1], np.vstack(own) if own else None)
                del lines[j]
                coarse = np.delete(coarse, j, axis=0)
                changed = True
                break
    changed = True
    while changed and len(lines) > 3:
        changed = False
        n = len(lines)
        lengths = np.hypot(*(np.roll(coarse, -1, axis=0) - coarse).T)
        for k in np.argsort(lengths):
            own = lines[k][2]
            prev, nxt = lines[k - 1], lines[(k + 1) % n]
            corner = _intersect(prev[0], prev[1], nxt[0], nxt[1])
            if corner is None:
                continue
            if own is None:
                mid = 0.5 * (coarse[(k + 1) % n] + coarse[k])
                spurious = float(np.hypot(*(corner - mid))) < 10.0 * h
            else:
                near = np.zeros(len(own), dtype=bool)
                for c, d, _ in (prev, nxt):
                    near |= np.abs((own - c) @ np.array([-d[1], d[0]])) <= 1e-6
                at_vertex = float(np.min(np.hypot(*(pts - corner).T))) <= 1e-6
                spurious = bool(near.all()) and at_vertex and \
                    lengths[k] < min(lengths[k - 1], lengths[(k + 1) % n])
            if spurious:
                del lines[k]
                coarse = np.delete(coarse, k, axis=0)
                changed = True
                break
    return coarse, lines


def _loop_area(loop: np.ndarray) -> float:
    """Signed shoelace area of a closed contour line."""
    x, y = loop[:, 0], loop[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# ---------------------------------------------------------------------------- residuals
def profile_residuals(mesh: 'trimesh.Trimesh | MeshArrays', profile: WallProfile
                      ) -> Tuple[Tuple[Residual, ...], Dict[str, Residual], Residual]:
    """Deviation of the mesh surface from the profile (see the module docstring, step 6).

    :param mesh: the mesh, workpiece frame.
    :param profile: its profile.
    :returns: ``(per segment, per section name, all walls)``.
    """
    mesh = MeshArrays.of(mesh)
    count = int(min(MAX_SAMPLES, max(20_000, mesh.area / 0.002 ** 2)))
    pts, fidx = mesh.sample(count, seed=0)
    nrm = mesh.face_normals[fidx]
    r = np.hypot(pts[:, 0], pts[:, 1])
    safe = np.maximum(r, 1e-12)
    ur = np.column_stack([pts[:, 0] / safe, pts[:, 1] / safe])
    n_r = nrm[:, 0] * ur[:, 0] + nrm[:, 1] * ur[:, 1]
    n_t = -nrm[:, 0] * ur[:, 1] + nrm[:, 1] * ur[:, 0]
    n_z = nrm[:, 2]
    q = np.column_stack([r, pts[:, 2]])
    segs = profile.segments
    A = np.array([s.start for s in segs])
    B = np.array([s.end for s in segs])
    E = B - A
    L2 = np.einsum('ij,ij->i', E, E)
    t = np.clip(((q[:, None, :] - A[None]) * E[None]).sum(-1) / L2[None], 0.0, 1.0)
    near = A[None] + t[..., None] * E[None]
    dist = np.hypot(*(q[:, None, :] - near).transpose(2, 0, 1))
    k = np.argmin(dist, axis=1)
    N = np.array([s.normal for s in segs])
    facing = n_r * N[k, 0] + n_z * N[k, 1]
    assigned = (np.abs(n_t) <= 0.5) & (facing >= 0.7)
    dev_n = ((q - A[k]) * N[k]).sum(axis=1)
    comp = np.where(np.array([s.kind == 'face' for s in segs])[k], np.abs(N[k, 1]),
                    np.abs(N[k, 0]))
    dev = dev_n / np.maximum(comp, 0.2)
    w_area = float(mesh.area) / count

    def stats(mask: np.ndarray) -> Residual:
        m = mask & assigned
        if not m.any():
            return Residual(0.0, 0.0, 0.0, 0.0)
        d = dev[m]
        return Residual(float(np.sqrt(np.mean(d * d))), float(np.abs(d).max()),
                        float(np.mean(np.abs(d) <= NOMINAL_TOL)), float(m.sum() * w_area))

    per_seg = tuple(stats(k == i) for i in range(len(segs)))
    per_sec = {sec.name: stats(np.isin(k, sec.segments)) for sec in profile.sections}
    walls = np.array([s.kind != 'face' for s in segs])[k]
    return per_seg, per_sec, stats(walls)


# ------------------------------------------------------------------------------ the fit
def fit_axisymmetric(mesh: trimesh.Trimesh, *, units: str = 'auto', up: UpRule = 'auto',
                     options: FitOptions = FitOptions(), where: str = '') -> AxisymmetricFit:
    """Fit an axisymmetric casing to a mesh (see the module docstring for every step).

    :param mesh: the mesh as loaded (file frame, file units).
    :param units: ``'auto'``, ``'m'`` or ``'mm'``.
    :param up: bottom rule (see :func:`fit_axis`).
    :param options: fit options.
    :param where: source for messages (`` (file)``).
    :returns: the fit; its mesh is ``mesh`` itself when that is already in the workpiece
        frame and in metres, else a moved (scaled) copy.
    :raises MeshError: with the problem and the fix: not watertight, unknown units, no axis
        found, not axisymmetric (with the residual), degenerate profile.
    """
    check_mesh(mesh, where)
    arrays = MeshArrays.of(mesh)
    choice = detect_units(arrays.extent, units, where)
    work = arrays
    if choice.scale != 1.0:
        work = MeshArrays(arrays.vertices * choice.scale, arrays.faces, arrays.face_normals,
                          arrays.face_areas * choice.scale ** 2)
    axis = fit_axis(work, up=up, scale=choice.scale, where=where)
    spread, r_mean = radius_spread(work, axis.direction, axis.origin * choice.scale)
    if not spread <= options.max_asymmetry * r_mean:
        raise MeshError(
            f'mesh is not axisymmetric{where}: about the best axis its outer radius varies '
            f'around the circumference by {spread * 1000:.2f} mm RMS = '
            f'{spread / r_mean * 100:.2f} % of the mean radius {r_mean:.4f} m, more than '
            f'{options.max_asymmetry * 100:.1f} %; casescan plans casings (surfaces of '
            'revolution with local features): check that this is the right part')
    notes: List[str] = []
    if choice.units == 'mm':
        notes.append(f'mesh units: {choice.reason}')
    if axis.kept_file_frame:
        wp_arrays = work
    else:
        wp_arrays = arrays.transformed(axis.matrix)
        notes.append('mesh moved to the workpiece frame: ' + axis.describe(choice.units))
    profile, h, cuts, extra = extract_profile(wp_arrays, options, where)
    notes += extra
    seg_res, sec_res, total = profile_residuals(wp_arrays, profile)
    wp = wp_arrays.trimesh() if wp_arrays is not arrays else mesh
    return AxisymmetricFit(mesh=wp, profile=profile, axis=axis, units=choice,
                           segment_residuals=seg_res, section_residuals=sec_res,
                           asymmetry=total, grid=h, cuts=cuts, notes=tuple(notes))
