"""Casing geometry: the parametric truncated cone of the paper and mesh-backed real parts.

Workpiece frame: origin at the centre of the bottom rim, z up along the casing axis. The
cone widens upward: the nominal outer radius is ``r(z) = bottom_radius + z tan(cone_angle)``.
Cylindrical coordinates ``(theta, z)``: ``theta = atan2(y, x)`` in ``(-pi, pi]``.

Wall model of :class:`ConeCasing`: the *inner* wall is a smooth cone at the nominal wall
thickness ``wall_thickness`` (measured normal to the wall) inside the nominal outer cone.
Chemically milled features live on the *outer* wall: inside a feature the wall thickness
(normal to the wall) is the feature's ``thickness``, so pockets (thinner than nominal) are
recessed into the outer surface and bosses (thicker) stand proud of it. Because the offset
of a cone along its normal is again a cone, the outer surface point at ``(theta, z)`` has the
radius ``inner_radius(z) + design_thickness(theta, z) / cos(cone_angle)``.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import List, Optional, Tuple

import numpy as np
import trimesh

from casescan_planner.core.kinds import SURFACES
from casescan_planner.errors import CasingError, MeshError

FEATURE_KINDS = ('pocket', 'boss')

#: Largest mesh accepted by :meth:`MeshCasing.from_file` (faces).
MAX_MESH_FACES = 5_000_000
#: Largest mesh file accepted by :meth:`MeshCasing.from_file`, bytes.
MAX_MESH_BYTES = 1_000_000_000
#: Default and allowed range of the ``spacing`` argument of the casings' ``mesh()``, m.
DEFAULT_MESH_SPACING = 0.005
MESH_SPACING_RANGE = (0.0005, 0.1)


def mesh_spacing(spacing: Optional[float]) -> float:
    """Return the ``spacing`` argument of a casing's ``mesh()``, checked.

    :param spacing: grid spacing, m, in :data:`MESH_SPACING_RANGE`; None: the default
        :data:`DEFAULT_MESH_SPACING`.
    :returns: the spacing, m.
    :raises CasingError: on a spacing out of range.
    """
    if spacing is None:
        return DEFAULT_MESH_SPACING
    lo, hi = MESH_SPACING_RANGE
    if not (isinstance(spacing, (int, float)) and math.isfinite(spacing)
            and lo <= spacing <= hi):
        raise CasingError(f'mesh spacing must be in [{lo}, {hi}] m, got {spacing!r}')
    return float(spacing)


@dataclass(frozen=True)
class Feature:
    """A chemically milled feature of the outer wall.

    :param kind: ``'pocket'`` (rectangular in (theta, z): side edges at constant azimuth,
        thinner than nominal) or ``'boss'`` (round, usually thicker than nominal).
    :param theta_center: azimuth of the feature centre, rad.
    :param z_center: axial height of the feature centre, m (workpiece frame).
    :param width: pocket: arc length along the circumference, m, measured at the nominal
        outer radius of ``z_center`` (the side edges are radial lines at
        ``theta_center +/- width / 2 / r(z_center)``, the grid lines of :meth:`ConeCasing.mesh`);
        boss: diameter, m.
    :param height: pocket: axial extent, m; boss: ignored (round).
    :param thickness: wall thickness inside the feature, normal to the wall, m.
    """

    kind: str
    theta_center: float
    z_center: float
    width: float
    height: float
    thickness: float

    def __post_init__(self) -> None:
        """Validate the feature."""
        if self.kind not in FEATURE_KINDS:
            raise CasingError(f'feature kind must be one of {FEATURE_KINDS}, got {self.kind!r}')
        for name in ('theta_center', 'z_center', 'width', 'height', 'thickness'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise CasingError(f'feature {name} must be finite, got {value}')
        if self.width <= 0.0 or self.thickness <= 0.0 or (self.kind == 'pocket'
                                                          and self.height <= 0.0):
            raise CasingError('feature width, height (pockets) and thickness must be > 0, got '
                              f'{self.width}, {self.height}, {self.thickness}')


@dataclass(frozen=True)
class SurfaceSamples:
    """Points sampled on a casing wall, workpiece frame.

    :param points: ``(N, 3)`` positions, m.
    :param normals: ``(N, 3)`` unit normals pointing out of the wall material (outer wall:
        outward and down; inner wall: toward the axis and up).
    :param theta: ``(N,)`` azimuth, rad.
    :param z: ``(N,)`` axial height, m.
    :param surface: ``'outer'`` or ``'inner'``.
    :param spacing: nominal sample spacing, m.
    """

    points: np.ndarray
    normals: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    surface: str
    spacing: float

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.points.shape[0])


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``.

    :param angle: angles, rad.
    :returns: wrapped angles, rad.
    """
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def _check_positive(name: str, value: float, *, allow_zero: bool = False) -> None:
    """Raise :class:`CasingError` unless ``value`` is a finite positive number.

    :param name: parameter name for the message.
    :param value: the value.
    :param allow_zero: accept 0.
    :raises CasingError: if the value is not finite or not positive.
    """
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CasingError(f'casing.{name} must be a finite number, got {value!r}')
    if value < 0.0 or (value == 0.0 and not allow_zero):
        raise CasingError(f'casing.{name} must be {">=" if allow_zero else ">"} 0, got {value}')


@dataclass(frozen=True)
class ConeCasing:
    """Thin-walled truncated cone (paper Fig. 6-7) with optional milled features.

    :param bottom_radius: nominal outer radius at z = 0 (R0), m.
    :param height: axial height H, m.
    :param cone_angle: cone half-angle beta, rad, ``0 <= beta < pi/2``; the radius grows
        with z.
    :param wall_thickness: nominal wall thickness normal to the wall, m.
    :param features: milled features of the outer wall (later entries win where they
        overlap, bosses always win over pockets).
    :param frame_id: frame of the geometry, normally ``'workpiece'``.
    :raises CasingError: on invalid values (non-positive sizes, ``beta >= pi/2``, a wall
        thicker than the part allows, a feature outside the wall).
    """

    bottom_radius: float
    height: float
    cone_angle: float
    wall_thickness: float
    features: Tuple[Feature, ...] = ()
    frame_id: str = 'workpiece'

    def __post_init__(self) -> None:
        """Validate the geometry."""
        _check_positive('bottom_radius', self.bottom_radius)
        _check_positive('height', self.height)
        _check_positive('wall_thickness', self.wall_thickness)
        if not isinstance(self.cone_angle, (int, float)) or not math.isfinite(self.cone_angle):
            raise CasingError(f'casing.cone_angle must be a finite number, got '
                              f'{self.cone_angle!r}')
        if not 0.0 <= self.cone_angle < math.radians(80.0):
            raise CasingError('casing.cone_angle must be in [0, 80 deg) = [0, 1.396) rad (a '
                              'cone half-angle >= 90 deg is not a truncated cone), got '
                              f'{self.cone_angle} rad')
        if self.bottom_radius > 20.0 or self.height > 20.0:
            raise CasingError('casing.bottom_radius and casing.height must be <= 20 m (SI '
                              'units: metres, not millimetres), got '
                              f'{self.bottom_radius}, {self.height}')
        if self.wall_thickness / math.cos(self.cone_angle) >= self.bottom_radius:
            raise CasingError(f'casing.wall_thickness {self.wall_thickness} m leaves no bore '
                              f'at the bottom radius {self.bottom_radius} m')
        if not isinstance(self.features, tuple):
            object.__setattr__(self, 'features', tuple(self.features))
        for feat in self.features:
            if not isinstance(feat, Feature):
                raise CasingError(f'casing features must be Feature objects, got {feat!r}')
            if not 0.0 <= feat.z_center <= self.height:
                raise CasingError(f'feature centre z = {feat.z_center} m lies outside the '
                                  f'casing height [0, {self.height}]')
            if feat.thickness > 10.0 * self.wall_thickness:
                raise CasingError(f'feature thickness {feat.thickness} m is more than ten '
                                  f'times the wall ({self.wall_thickness} m)')

    # ------------------------------------------------------------------ radii
    @property
    def top_radius(self) -> float:
        """Nominal outer radius at the top rim z = H, m."""
        return float(self.outer_radius(self.height))

    @property
    def slant_height(self) -> float:
        """Length of the generatrix, H / cos(beta), m."""
        return self.height / math.cos(self.cone_angle)

    @property
    def cone(self) -> 'ConeCasing':
        """The parametric cone of this casing (itself)."""
        return self

    def outer_radius(self, z: np.ndarray) -> np.ndarray:
        """Nominal (feature-free) outer radius at axial height ``z``.

        :param z: heights, m (any shape; values outside [0, H] extrapolate the cone).
        :returns: radii, m, same shape.
        """
        return self.bottom_radius + np.asarray(z, dtype=float) * math.tan(self.cone_angle)

    def inner_radius(self, z: np.ndarray) -> np.ndarray:
        """Inner (bore) radius at axial height ``z``: smooth cone, wall_thickness inside.

        :param z: heights, m (any shape).
        :returns: radii, m, same shape.
        """
        return self.outer_radius(z) - self.wall_thickness / math.cos(self.cone_angle)

    def surface_radius(self, surface: str, z: np.ndarray) -> np.ndarray:
        """Nominal radius of the ``'outer'`` or ``'inner'`` wall at height ``z``.

        :param surface: ``'outer'`` or ``'inner'``.
        :param z: heights, m.
        :returns: radii, m.
        :raises CasingError: on an unknown surface.
        """
        if surface == 'outer':
            return self.outer_radius(z)
        if surface == 'inner':
            return self.inner_radius(z)
        raise CasingError(f"surface must be 'outer' or 'inner', got {surface!r}")

    def surface_normal(self, surface: str, theta: np.ndarray) -> np.ndarray:
        """Return the unit normal of the nominal wall pointing out of the material.

        :param surface: ``'outer'`` (outward and down) or ``'inner'`` (toward the axis, up).
        :param theta: azimuths, rad, shape ``(N,)`` or scalar.
        :returns: ``(N, 3)`` (or ``(3,)`` for a scalar) normals, workpiece frame.
        :raises CasingError: on an unknown surface.
        """
        th = np.asarray(theta, dtype=float)
        cb, sb = math.cos(self.cone_angle), math.sin(self.cone_angle)
        sign = {'outer': 1.0, 'inner': -1.0}.get(surface)
        if sign is None:
            raise CasingError(f"surface must be 'outer' or 'inner', got {surface!r}")
        out = np.stack([sign * cb * np.cos(th), sign * cb * np.sin(th),
                        np.full_like(th, -sign * sb)], axis=-1)
        return out

    # ---------------------------------------------------------- thickness map
    def design_thickness(self, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Design wall thickness normal to the wall, including the milled features.

        :param theta: azimuths, rad (broadcast with ``z``).
        :param z: axial heights, m.
        :returns: thickness, m, broadcast shape; outside [0, H] the nominal thickness.
        """
        th, zz = np.broadcast_arrays(np.asarray(theta, dtype=float),
                                     np.asarray(z, dtype=float))
        shape = th.shape
        out = np.full(th.size, float(self.wall_thickness))
        if not self.features:
            return out.reshape(shape)
        th = th.ravel()
        zz = zz.ravel()
        # Sorted heights (the usual case for grids and samples) allow slicing per feature.
        is_sorted = zz.size < 2 or bool(np.all(zz[1:] >= zz[:-1]))
        tan_b = math.tan(self.cone_angle)
        for kind in ('pocket', 'boss'):
            for feat in self.features:
                if feat.kind != kind:
                    continue
                half_z = 0.5 * (feat.height if kind == 'pocket' else feat.width)
                if is_sorted:
                    lo = int(np.searchsorted(zz, feat.z_center - half_z, side='left'))
                    hi = int(np.searchsorted(zz, feat.z_center + half_z, side='right'))
                    idx = np.arange(lo, hi)
                else:
                    idx = np.flatnonzero(np.abs(zz - feat.z_center) <= half_z)
                if idx.size == 0:
                    continue
                zi = zz[idx]
                # pockets: radial side edges (arc at the radius of the centre height, the
                # mesh's grid lines); bosses: round on the local radius
                r_arc = self.bottom_radius + (feat.z_center if kind == 'pocket' else zi) * tan_b
                arc = _wrap(th[idx] - feat.theta_center) * r_arc
                dz = zi - feat.z_center
                if kind == 'pocket':
                    inside = (np.abs(arc) <= 0.5 * feat.width) & (np.abs(dz) <= half_z)
                else:
                    inside = arc * arc + dz * dz <= half_z * half_z
                out[idx[inside]] = feat.thickness
        return out.reshape(shape)

    def outer_surface_radius(self, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Radius of the real outer surface (features included) at ``(theta, z)``.

        :param theta: azimuths, rad.
        :param z: heights, m.
        :returns: radii, m.
        """
        return self.inner_radius(z) + self.design_thickness(theta, z) / math.cos(self.cone_angle)

    def feature_edges(self) -> Tuple[np.ndarray, np.ndarray]:
        """Azimuths and heights of the pocket edges (to align mesh grid lines with them).

        :returns: ``(theta_edges, z_edges)``, rad and m, sorted and unique.
        """
        thetas: List[float] = []
        zs: List[float] = []
        for feat in self.features:
            if feat.kind != 'pocket':
                continue
            r_mid = float(self.outer_radius(feat.z_center))
            half = 0.5 * feat.width / r_mid
            thetas += [feat.theta_center - half, feat.theta_center + half]
            zs += [feat.z_center - 0.5 * feat.height, feat.z_center + 0.5 * feat.height]
        th = np.unique(np.asarray(_wrap(np.asarray(thetas)), dtype=float)) if thetas else \
            np.zeros(0)
        zz = np.unique(np.clip(np.asarray(zs, dtype=float), 0.0, self.height)) if zs else \
            np.zeros(0)
        return th, zz

    # ------------------------------------------------------------------ mesh
    def mesh(self, spacing: Optional[float] = None) -> trimesh.Trimesh:
        """Build a closed watertight triangle mesh of the wall solid (outer, inner, rims).

        The outer wall is a height field on a ``(theta, z)`` grid of about ``spacing``
        (arc and axial), with extra grid lines just inside and outside every pocket edge so
        pockets have near-vertical walls; the inner wall is the smooth cone on the same
        azimuth grid (two rows suffice: the cone is ruled). Orientation: normals point out
        of the material.

        :param spacing: grid spacing of the outer wall, m, in :data:`MESH_SPACING_RANGE`
            (None: :data:`DEFAULT_MESH_SPACING`); finer grids follow the features closer.
        :returns: watertight ``trimesh.Trimesh`` in the workpiece frame, m.
        :raises CasingError: on a spacing out of range.
        """
        spacing = mesh_spacing(spacing)
        r_max = float(self.outer_radius(self.height))
        n_theta = max(24, int(math.ceil(2.0 * math.pi * r_max / spacing)))
        theta = np.linspace(-math.pi, math.pi, n_theta, endpoint=False)
        n_z = max(2, int(math.ceil(self.height / spacing)) + 1)
        zs = np.linspace(0.0, self.height, n_z)
        if self.features:
            th_e, z_e = self.feature_edges()
            eps_z = min(2e-4, 0.1 * spacing)
            extra_z = np.concatenate([z_e - eps_z, z_e + eps_z])
            zs = np.unique(np.concatenate([zs, extra_z[(extra_z > 0) & (extra_z < self.height)]]))
            eps_t = min(2e-4, 0.1 * spacing) / r_max
            extra_t = _wrap(np.concatenate([th_e - eps_t, th_e + eps_t]))
            theta = np.unique(np.concatenate([theta, extra_t]))
            # Drop near-duplicates so no degenerate triangles remain.
            keep = np.concatenate([[True], np.diff(theta) > 1e-7])
            theta = theta[keep]
            keep = np.concatenate([[True], np.diff(zs) > 1e-7])
            zs = zs[keep]
        nt, nz = theta.size, zs.size
        TH, ZZ = np.meshgrid(theta, zs, indexing='ij')          # (nt, nz)
        r_o = self.outer_surface_radius(TH, ZZ)
        outer = np.stack([r_o * np.cos(TH), r_o * np.sin(TH), ZZ], axis=-1).reshape(-1, 3)
        r_in = self.inner_radius(np.array([0.0, self.height]))
        inner = np.stack([
            np.concatenate([r_in[0] * np.cos(theta), r_in[1] * np.cos(theta)]),
            np.concatenate([r_in[0] * np.sin(theta), r_in[1] * np.sin(theta)]),
            np.concatenate([np.zeros(nt), np.full(nt, self.height)]),
        ], axis=1)
        vertices = np.vstack([outer, inner])
        base_in = outer.shape[0]

        def o_idx(i: np.ndarray, j: np.ndarray) -> np.ndarray:
            return (i % nt) * nz + j

        def i_idx(i: np.ndarray, top: int) -> np.ndarray:
            return base_in + top * nt + (i % nt)

        i, j = np.meshgrid(np.arange(nt), np.arange(nz - 1), indexing='ij')
        i, j = i.ravel(), j.ravel()
        a, b = o_idx(i, j), o_idx(i + 1, j)
        c, d = o_idx(i + 1, j + 1), o_idx(i, j + 1)
        # Outer wall, normals outward: (a, b, c), (a, c, d) with theta increasing CCW.
        faces = [np.column_stack([a, b, c]), np.column_stack([a, c, d])]
        k = np.arange(nt)
        ib, ib1 = i_idx(k, 0), i_idx(k + 1, 0)
        it, it1 = i_idx(k, 1), i_idx(k + 1, 1)
        # Inner wall, normals toward the axis.
        faces += [np.column_stack([ib, it1, ib1]), np.column_stack([ib, it, it1])]
        # Bottom rim (normal -z) joins the outer row j = 0 with the inner bottom ring.
        ob, ob1 = o_idx(k, 0), o_idx(k + 1, 0)
        faces += [np.column_stack([ob, ib1, ob1]), np.column_stack([ob, ib, ib1])]
        # Top rim (normal +z).
        ot, ot1 = o_idx(k, nz - 1), o_idx(k + 1, nz - 1)
        faces += [np.column_stack([ot, ot1, it1]), np.column_stack([ot, it1, it])]
        mesh = trimesh.Trimesh(vertices=vertices, faces=np.vstack(faces), process=False)
        return mesh

    # --------------------------------------------------------------- samples
    def sample_surface(self, surface: str = 'outer', spacing: float = 0.001) -> SurfaceSamples:
        """Sample a wall on a regular ``(arc, z)`` grid of about ``spacing``.

        Outer samples lie on the real outer surface (pockets recessed, bosses proud);
        normals are those of the cone (the feature floors are offsets of it; the pocket side
        walls are not sampled). The azimuth count per row follows the local circumference.

        :param surface: ``'outer'`` or ``'inner'``.
        :param spacing: sample spacing, m, in [0.0002, 0.1].
        :returns: :class:`SurfaceSamples`.
        :raises CasingError: on a bad surface or spacing, or more than 50 M samples.
        """
        if surface not in SURFACES:
            raise CasingError(f"surface must be 'outer' or 'inner', got {surface!r}")
        if not math.isfinite(spacing) or not 0.0002 <= spacing <= 0.1:
            raise CasingError(f'sample spacing must be in [0.0002, 0.1] m, got {spacing}')
        cb = math.cos(self.cone_angle)
        n_z = max(1, int(round(self.slant_height / spacing)))
        # Row centres along the generatrix, converted to axial heights.
        zs = (np.arange(n_z) + 0.5) * (self.height / n_z)
        radii = self.surface_radius(surface, zs)
        counts = np.maximum(8, np.round(2.0 * np.pi * radii / spacing).astype(np.int64))
        total = int(counts.sum())
        if total > 50_000_000:
            raise CasingError(f'sampling at {spacing} m gives {total} points (> 50 M); use a '
                              'larger spacing')
        row = np.repeat(np.arange(n_z), counts)
        starts = np.cumsum(counts) - counts
        k = np.arange(total) - np.repeat(starts, counts)
        theta = -np.pi + (k + 0.5) * (2.0 * np.pi / counts[row])
        z = zs[row]
        if surface == 'outer':
            r = self.outer_surface_radius(theta, z)
        else:
            r = radii[row]
        ct, st = np.cos(theta), np.sin(theta)
        points = np.column_stack([r * ct, r * st, z])
        sign = 1.0 if surface == 'outer' else -1.0
        normals = np.column_stack([sign * cb * ct, sign * cb * st,
                                   np.full(total, -sign * math.sin(self.cone_angle))])
        return SurfaceSamples(points=points, normals=normals, theta=theta, z=z,
                              surface=surface, spacing=float(spacing))


def paper_features(bottom_radius: float = 0.425, height: float = 0.60,
                   cone_angle: float = math.atan(1.0 / 8.0)) -> Tuple[Feature, ...]:
    """Chemically milled features of the paper's casing (Fig. 6), as casescan models them.

    The paper shows a casing with stiffeners and bosses but gives no drawing, so the layout
    is a realistic choice: a 4 mm wall milled down to 2 mm in pockets between 12
    longitudinal ribs (30 mm wide) and circumferential ribs (40 mm lands at both rims and two
    30 mm ribs at 1/3 and 2/3 of the height), and 4 round bosses (50 mm diameter, 8 mm thick,
    i.e. 4 mm proud of the nominal outer wall) on the rib crossings at 1/3 height.

    :param bottom_radius: R0, m.
    :param height: H, m.
    :param cone_angle: beta, rad.
    :returns: tuple of 36 pockets and 4 bosses.
    """
    n_long = 12
    rib_long = 0.030
    land = 0.040
    rib_circ = 0.030
    pocket_t = 0.002
    boss_t = 0.008
    boss_d = 0.050
    rib_z = [height / 3.0, 2.0 * height / 3.0]
    bands = [(land, rib_z[0] - 0.5 * rib_circ),
             (rib_z[0] + 0.5 * rib_circ, rib_z[1] - 0.5 * rib_circ),
             (rib_z[1] + 0.5 * rib_circ, height - land)]
    feats: List[Feature] = []
    for z0, z1 in bands:
        zc = 0.5 * (z0 + z1)
        r = bottom_radius + zc * math.tan(cone_angle)
        width = 2.0 * math.pi * r / n_long - rib_long
        for k in range(n_long):
            theta_c = (k + 0.5) * 2.0 * math.pi / n_long
            feats.append(Feature('pocket', float(_wrap(theta_c)), zc, width, z1 - z0, pocket_t))
    for k in range(4):
        feats.append(Feature('boss', float(_wrap(k * math.pi / 2.0)), rib_z[0], boss_d,
                             boss_d, boss_t))
    return tuple(feats)


def paper_casing(with_features: bool = True) -> ConeCasing:
    """Return the casing of the paper: R0 = 0.425 m, H = 0.60 m, tan(beta) = 1/8, 4 mm wall.

    :param with_features: add the milled pockets, ribs and bosses of :func:`paper_features`.
    :returns: the casing, workpiece frame.
    """
    beta = math.atan(1.0 / 8.0)
    feats = paper_features(0.425, 0.60, beta) if with_features else ()
    return ConeCasing(bottom_radius=0.425, height=0.60, cone_angle=beta, wall_thickness=0.004,
                      features=feats)


# ---------------------------------------------------------------------- mesh casing
@dataclass(frozen=True)
class ConeFit:
    """Result of fitting cone walls to a mesh.

    :param bottom_radius: fitted nominal outer radius at z = 0, m.
    :param height: axial extent, m.
    :param cone_angle: fitted half-angle, rad.
    :param wall_thickness: fitted nominal wall thickness normal to the wall, m.
    :param outer_rms: RMS radial residual of the outer-wall fit, m.
    :param inner_rms: RMS radial residual of the inner-wall fit, m.
    """

    bottom_radius: float
    height: float
    cone_angle: float
    wall_thickness: float
    outer_rms: float
    inner_rms: float


def _fit_line(z: np.ndarray, r: np.ndarray, w: np.ndarray) -> Tuple[float, float]:
    """Weighted least-squares line ``r = a + b z``.

    :param z: heights, m.
    :param r: radii, m.
    :param w: weights (areas).
    :returns: ``(a, b)``.
    """
    sw = np.sqrt(w)
    A = np.column_stack([np.ones_like(z), z]) * sw[:, None]
    sol, *_ = np.linalg.lstsq(A, r * sw, rcond=None)
    return float(sol[0]), float(sol[1])


def _nominal_level(resid: np.ndarray, w: np.ndarray, bin_width: float = 2.5e-4,
                   min_share: float = 0.15) -> float:
    """Find the nominal level of a wall with milled features.

    It is the highest residual level that holds at least ``min_share`` of the wall area
    (ribs and lands lie above pockets; bosses hold too little area to count).

    :param resid: radial residuals to a fitted line, m.
    :param w: area weights.
    :param bin_width: histogram bin, m.
    :param min_share: area share a level must hold.
    :returns: residual offset of the nominal level, m.
    """
    lo, hi = float(resid.min()), float(resid.max())
    if hi - lo < 2.0 * bin_width:
        return float(np.average(resid, weights=w))
    nb = int(math.ceil((hi - lo) / bin_width)) + 1
    hist, edges = np.histogram(resid, bins=nb, range=(lo, lo + nb * bin_width), weights=w)
    # Merge neighbouring bins so a level split across two bins still counts.
    smooth = hist + np.concatenate([[0.0], hist[:-1]]) + np.concatenate([hist[1:], [0.0]])
    share = smooth / max(float(w.sum()), 1e-300)
    idx = np.nonzero(share >= min_share)[0]
    k = int(idx.max()) if idx.size else int(np.argmax(hist))
    sel = (resid >= edges[max(k - 1, 0)]) & (resid < edges[min(k + 2, nb)])
    return float(np.average(resid[sel], weights=w[sel]))


@dataclass(frozen=True)
class MeshCasing:
    """A real casing given as a mesh, with the cone fitted to it.

    Planning uses the fitted cone (:attr:`cone`); the simulator uses :meth:`mesh`.

    :param wall_mesh: watertight triangle mesh in the workpiece frame, m (the design
        surface; :meth:`mesh` returns it).
    :param cone: fitted :class:`ConeCasing` (no features).
    :param fit: fit residuals.
    :param path: file it was loaded from ('' if built in memory).
    :param notes: remarks of the loader (units converted, ...).
    """

    wall_mesh: trimesh.Trimesh
    cone: ConeCasing
    fit: ConeFit
    path: str = ''
    notes: Tuple[str, ...] = field(default_factory=tuple)

    def mesh(self, spacing: Optional[float] = None) -> trimesh.Trimesh:
        """Return the wall mesh this casing was built from (the same object on every call).

        The design surface of a mesh casing is its mesh: it is never remeshed, so
        ``spacing`` is only checked (as for :meth:`ConeCasing.mesh`) and does not change the
        result.

        :param spacing: m, in :data:`MESH_SPACING_RANGE`, or None.
        :returns: :attr:`wall_mesh`, workpiece frame, m.
        :raises CasingError: on a spacing out of range.
        """
        mesh_spacing(spacing)
        return self.wall_mesh

    @property
    def bottom_radius(self) -> float:
        """Fitted nominal outer radius at z = 0, m."""
        return self.cone.bottom_radius

    @property
    def height(self) -> float:
        """Axial height, m."""
        return self.cone.height

    @property
    def cone_angle(self) -> float:
        """Fitted cone half-angle, rad."""
        return self.cone.cone_angle

    @property
    def wall_thickness(self) -> float:
        """Fitted nominal wall thickness, m."""
        return self.cone.wall_thickness

    @property
    def features(self) -> Tuple[Feature, ...]:
        """Mesh casings carry their features in the mesh, not as Feature objects."""
        return ()

    @property
    def frame_id(self) -> str:
        """Frame of the mesh."""
        return self.cone.frame_id

    def outer_radius(self, z: np.ndarray) -> np.ndarray:
        """Fitted nominal outer radius at ``z``, m (see :meth:`ConeCasing.outer_radius`)."""
        return self.cone.outer_radius(z)

    def inner_radius(self, z: np.ndarray) -> np.ndarray:
        """Fitted inner radius at ``z``, m (see :meth:`ConeCasing.inner_radius`)."""
        return self.cone.inner_radius(z)

    def surface_radius(self, surface: str, z: np.ndarray) -> np.ndarray:
        """Fitted radius of a wall at ``z``, m (see :meth:`ConeCasing.surface_radius`)."""
        return self.cone.surface_radius(surface, z)

    def surface_normal(self, surface: str, theta: np.ndarray) -> np.ndarray:
        """Fitted wall normal (see :meth:`ConeCasing.surface_normal`)."""
        return self.cone.surface_normal(surface, theta)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, *, path: str = '', units: str = 'auto',
                  frame_id: str = 'workpiece') -> 'MeshCasing':
        """Validate a mesh and fit the cone to it.

        :param mesh: triangle mesh in the workpiece frame.
        :param path: source file for messages.
        :param units: ``'m'``, ``'mm'`` or ``'auto'`` (an extent above 20 is taken as
            millimetres, converted to m and reported in :attr:`notes`).
        :param frame_id: frame id of the casing.
        :returns: the mesh casing.
        :raises MeshError: on an empty, non-watertight, huge or non-conical mesh.
        """
        where = f' ({path})' if path else ''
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
        if units not in ('auto', 'm', 'mm'):
            raise MeshError(f"units must be 'auto', 'm' or 'mm', got {units!r}")
        notes: List[str] = []
        extent = float(np.max(mesh.extents))
        if units == 'mm' or (units == 'auto' and extent > 20.0):
            mesh = mesh.copy()
            mesh.apply_scale(0.001)
            notes.append(f'mesh extent {extent:.1f} looks like millimetres: scaled by 0.001 '
                         f'to {extent * 0.001:.4f} m')
        extent = float(np.max(mesh.extents))
        if extent < 0.01:
            raise MeshError(f'mesh is too small{where}: largest extent {extent} m (< 0.01 m); '
                            'units must be metres or millimetres')
        if not mesh.is_watertight:
            raise MeshError(f'mesh is not watertight (not a closed manifold solid){where}: '
                            'the wall must be a closed surface with outer, inner and rim '
                            'faces')
        if not mesh.is_winding_consistent:
            raise MeshError(f'mesh faces are not consistently oriented{where}')
        fit = _fit_cone(mesh, where)
        cone = ConeCasing(bottom_radius=fit.bottom_radius, height=fit.height,
                          cone_angle=fit.cone_angle, wall_thickness=fit.wall_thickness,
                          frame_id=frame_id)
        return cls(wall_mesh=mesh, cone=cone, fit=fit, path=path, notes=tuple(notes))

    @classmethod
    def from_file(cls, path: str, *, units: str = 'auto',
                  frame_id: str = 'workpiece') -> 'MeshCasing':
        """Load a casing mesh (STL, OBJ, PLY, ... via trimesh) and fit the cone to it.

        :param path: mesh file, in the workpiece frame (origin bottom centre, z = axis).
        :param units: see :meth:`from_mesh`.
        :param frame_id: frame id of the casing.
        :returns: the mesh casing.
        :raises MeshError: if the file is missing, unreadable, too big, not a mesh or
            fails the checks of :meth:`from_mesh`.
        """
        if not isinstance(path, str) or not path:
            raise MeshError('mesh file path is empty')
        if not os.path.exists(path):
            raise MeshError(f'mesh file not found: {path}')
        if not os.path.isfile(path):
            raise MeshError(f'mesh file is not a regular file: {path}')
        size = os.path.getsize(path)
        if size == 0:
            raise MeshError(f'mesh file is empty (0 bytes): {path}')
        if size > MAX_MESH_BYTES:
            raise MeshError(f'mesh file too large: {size} bytes > {MAX_MESH_BYTES}: {path}')
        try:
            loaded = trimesh.load(path, force='mesh', process=True)
        except Exception as exc:  # trimesh raises many types on garbage input
            raise MeshError(f'cannot read mesh file {path}: {type(exc).__name__}: '
                            f'{exc}') from exc
        if isinstance(loaded, trimesh.Scene) or not isinstance(loaded, trimesh.Trimesh):
            raise MeshError(f'file is not a triangle mesh: {path}')
        return cls.from_mesh(loaded, path=path, units=units, frame_id=frame_id)


def _fit_cone(mesh: trimesh.Trimesh, where: str = '') -> ConeFit:
    """Fit the nominal outer and inner cones of a wall mesh about the z axis.

    Faces whose normal points outward (radial component > 0.5) belong to the outer wall,
    inward (< -0.5) to the inner wall. Each wall: area-weighted least-squares line
    ``r = a + b z`` for the slope; the outer intercept is moved to the nominal level of
    :func:`_nominal_level` (ribs, not pockets), the inner to its mean.

    :param mesh: watertight wall mesh, m, workpiece frame.
    :param where: source for messages.
    :returns: the fit.
    :raises MeshError: if the mesh is not a conical wall about z starting at z = 0.
    """
    v = mesh.vertices
    zmin, zmax = float(v[:, 2].min()), float(v[:, 2].max())
    height = zmax - zmin
    if abs(zmin) > 0.005:
        raise MeshError(f'mesh bottom is at z = {zmin:.4f} m{where}: the mesh must be in the '
                        'workpiece frame (origin at the bottom centre, z up the axis)')
    if height <= 0.01:
        raise MeshError(f'mesh is flat along z (height {height} m){where}')
    c = mesh.triangles_center
    n = mesh.face_normals
    area = mesh.area_faces
    r = np.hypot(c[:, 0], c[:, 1])
    rmax = float(r.max())
    centre_xy = np.average(c[:, :2], axis=0, weights=area)
    if np.linalg.norm(centre_xy) > 0.02 * rmax:
        raise MeshError(f'mesh is not centred on the z axis{where}: area centroid at '
                        f'({centre_xy[0]:.4f}, {centre_xy[1]:.4f}) m')
    with np.errstate(invalid='ignore', divide='ignore'):
        radial = (n[:, 0] * c[:, 0] + n[:, 1] * c[:, 1]) / np.maximum(r, 1e-12)
    outer = radial > 0.5
    inner = radial < -0.5
    if outer.sum() < 3 or inner.sum() < 3:
        raise MeshError(f'mesh has no outer and inner conical wall about z{where} (a casing '
                        'wall is a hollow cone: outward and inward facing faces)')
    a_o, b_o = _fit_line(c[outer, 2], r[outer], area[outer])
    a_i, b_i = _fit_line(c[inner, 2], r[inner], area[inner])
    res_o = r[outer] - (a_o + b_o * c[outer, 2])
    res_i = r[inner] - (a_i + b_i * c[inner, 2])
    a_o += _nominal_level(res_o, area[outer])
    a_i += float(np.average(res_i, weights=area[inner]))
    b = float(np.average([b_o, b_i], weights=[area[outer].sum(), area[inner].sum()]))
    beta = math.atan(max(b, 0.0))
    rms_o = float(np.sqrt(np.average((r[outer] - a_o - b_o * c[outer, 2]) ** 2,
                                     weights=area[outer])))
    rms_i = float(np.sqrt(np.average(res_i ** 2, weights=area[inner])))
    if b < -1e-3:
        raise MeshError(f'mesh narrows upward (cone slope {b:.4f}){where}: casescan expects '
                        'the wide end up; flip the part so z runs toward the larger radius')
    if rms_i > 0.02 * a_i or rms_o > 0.05 * a_o:
        raise MeshError(f'mesh walls are not cones about the z axis{where}: RMS residuals '
                        f'{rms_o * 1000:.1f} mm (outer), {rms_i * 1000:.1f} mm (inner)')
    thickness = (a_o - a_i) * math.cos(beta)
    if thickness <= 0.0:
        raise MeshError(f'fitted wall thickness is not positive ({thickness} m){where}')
    return ConeFit(bottom_radius=a_o, height=height, cone_angle=beta,
                   wall_thickness=thickness, outer_rms=rms_o, inner_rms=rms_i)


def casing_from_parameters(bottom_radius: float, height: float, cone_angle: float,
                           wall_thickness: float, *, mesh_file: str = '',
                           with_features: bool = False,
                           frame_id: str = 'workpiece') -> 'ConeCasing | MeshCasing':
    """Build a casing from the fields of ``casescan_msgs/CasingGeometry``.

    :param bottom_radius: R0, m (ignored when ``mesh_file`` is given).
    :param height: H, m (ignored with a mesh).
    :param cone_angle: beta, rad (ignored with a mesh).
    :param wall_thickness: nominal wall, m (ignored with a mesh).
    :param mesh_file: mesh of the real part, '' = parametric cone.
    :param with_features: parametric cone: add the paper's milled features scaled to it
        (see :func:`paper_features`).
    :param frame_id: frame id.
    :returns: the casing.
    :raises CasingError: on invalid parameters or a bad mesh.
    """
    if mesh_file:
        return MeshCasing.from_file(mesh_file, frame_id=frame_id)
    plain = ConeCasing(bottom_radius=bottom_radius, height=height, cone_angle=cone_angle,
                       wall_thickness=wall_thickness, frame_id=frame_id)
    if not with_features:
        return plain
    feats = scaled_paper_features(plain)
    return ConeCasing(bottom_radius=bottom_radius, height=height, cone_angle=cone_angle,
                      wall_thickness=wall_thickness, features=feats, frame_id=frame_id)


def scaled_paper_features(casing: ConeCasing) -> Tuple[Feature, ...]:
    """Fit the paper's feature layout to another cone (pockets to half the wall).

    :param casing: a feature-free cone.
    :returns: features; empty if the casing is too short for the 40 mm lands and ribs.
    """
    if casing.height < 0.25:
        return ()
    feats = paper_features(casing.bottom_radius, casing.height, casing.cone_angle)
    t = casing.wall_thickness
    out: List[Feature] = []
    for f in feats:
        thick = 0.5 * t if f.kind == 'pocket' else 2.0 * t
        out.append(Feature(f.kind, f.theta_center, f.z_center, f.width, f.height, thick))
    return tuple(out)


def casing_summary(casing: 'ConeCasing | MeshCasing') -> str:
    """One-line description of a casing for logs.

    :param casing: the casing.
    :returns: text with R0, H, beta (deg), wall (mm) and the number of features.
    """
    src: Optional[str] = getattr(casing, 'path', None)
    return (f'R0 {casing.bottom_radius:.4f} m, H {casing.height:.4f} m, beta '
            f'{math.degrees(casing.cone_angle):.3f} deg, wall {casing.wall_thickness * 1000:.2f}'
            f' mm, {len(casing.features)} features' + (f', mesh {src}' if src else ''))
