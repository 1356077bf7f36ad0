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

import collections
import functools
import math
import os
import threading
from dataclasses import dataclass, field
from typing import Any, List, Optional, Tuple

import numpy as np
import trimesh

from casescan_planner.core.kinds import SURFACES
from casescan_planner.core.axisym import AxisymmetricFit, FitOptions, UpRule, \
    fit_axisymmetric
from casescan_planner.core.identity import CasingIdentity, hash_definition, hash_file, \
    hash_mesh_arrays
from casescan_planner.core.profile import Section, WallProfile, cone_profile
from casescan_planner.core.wallthickness import MeshThickness, wall_points
from casescan_planner.errors import CasingError, MeshError

FEATURE_KINDS = ('pocket', 'boss')

#: File suffixes :func:`casing_from_parameters` reads as a YAML section list, not a mesh.
SECTION_LIST_SUFFIXES = ('.yaml', '.yml')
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

    @functools.cached_property
    def profile(self) -> WallProfile:
        """Wall section of the nominal cone (features are not part of the profile)."""
        return cone_profile(self.bottom_radius, self.height, self.cone_angle,
                            self.wall_thickness)

    @property
    def sections(self) -> Tuple[Section, ...]:
        """Sections of the wall: ``section 1`` (the cone) and the two end faces."""
        return self.profile.sections

    @functools.cached_property
    def identity(self) -> CasingIdentity:
        """Name and hash of the parameters (features included)."""
        definition = {'type': 'cone', 'bottom_radius': self.bottom_radius,
                      'height': self.height, 'cone_angle': self.cone_angle,
                      'wall_thickness': self.wall_thickness,
                      'features': [[f.kind, f.theta_center, f.z_center, f.width, f.height,
                                    f.thickness] for f in self.features]}
        name = (f'cone R0 {self.bottom_radius:.4f} m, H {self.height:.4f} m, beta '
                f'{math.degrees(self.cone_angle):.3f} deg, wall '
                f'{self.wall_thickness * 1000:.2f} mm'
                + (f', {len(self.features)} features' if self.features else ''))
        return CasingIdentity(name, hash_definition(definition), 'parameters')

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
        """Build a closed watertight triangle mesh of the wall solid true to the design.

        Feature outlines are edges of the mesh (pocket edges exactly, boss circles as
        polygons within ``spacing**2 / (8 r_top)``), every step of the design thickness has
        a radial side wall, and outer and inner walls are flat strips between the same
        generatrices (chord error at most ``spacing**2 / (8 r)``, identical on both walls);
        see :mod:`casescan_planner.core.cone_mesh`. Orientation: normals point out of the
        material.

        :param spacing: largest column gap along the circumference and row gap along z, m,
            in :data:`MESH_SPACING_RANGE` (None: :data:`DEFAULT_MESH_SPACING`).
        :returns: watertight ``trimesh.Trimesh`` in the workpiece frame, m.
        :raises CasingError: on a spacing out of range or a feature layout that is not a
            closed manifold solid.
        """
        spacing = mesh_spacing(spacing)
        from casescan_planner.core.cone_mesh import cone_mesh
        return cone_mesh(self, spacing)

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
    """How well one cone fits a casing's wall profile (the single-cone compatibility view).

    The cone is the area-weighted least-squares line ``r = a + b z`` of the outer-wall
    segments and of the inner-wall segments of the profile (flange rims included), with the
    common slope of the two.

    :param bottom_radius: fitted nominal outer radius at z = 0, m.
    :param height: axial extent, m.
    :param cone_angle: fitted half-angle, rad (negative: the part narrows upward).
    :param wall_thickness: fitted nominal wall thickness normal to the wall, m.
    :param outer_rms: RMS radial deviation of the outer-wall profile from the cone, m.
    :param inner_rms: RMS radial deviation of the inner-wall profile from the cone, m.
    """

    bottom_radius: float
    height: float
    cone_angle: float
    wall_thickness: float
    outer_rms: float
    inner_rms: float


#: A single cone fitting the profile worse than this (RMS, m) is reported in the notes.
CONE_VIEW_RMS = 5e-4


def single_cone_view(profile: WallProfile, frame_id: str = 'workpiece'
                     ) -> Tuple[ConeFit, Optional[ConeCasing], str]:
    """Fit one cone to a wall profile (see :class:`ConeFit`).

    :param profile: the wall section.
    :param frame_id: frame of the cone.
    :returns: ``(fit, cone or None, remark)``; the cone is None (and the remark says why)
        when no :class:`ConeCasing` represents it (the part narrows upward, no bore).
    """
    lines = {}
    for wall in ('outer', 'inner'):
        segs = profile.segments_of(wall)
        if not segs:
            return (ConeFit(0.0, profile.height, 0.0, 0.0, math.inf, math.inf), None,
                    f'the profile has no {wall} wall: no single cone')
        u = (np.arange(64) + 0.5) / 64.0
        rz = np.vstack([s.point_at(u) for s in segs])
        w = np.concatenate([np.full(64, s.length / 64.0) for s in segs]) * rz[:, 0]
        sw = np.sqrt(w)
        A = np.column_stack([np.ones(len(rz)), rz[:, 1]]) * sw[:, None]
        (a, b), *_ = np.linalg.lstsq(A, rz[:, 0] * sw, rcond=None)
        lines[wall] = (float(a), float(b), rz, w)
    (a_o, b_o, rz_o, w_o), (a_i, b_i, rz_i, w_i) = lines['outer'], lines['inner']
    b = float(np.average([b_o, b_i], weights=[w_o.sum(), w_i.sum()]))
    # intercepts for the common slope
    a_o = float(np.average(rz_o[:, 0] - b * rz_o[:, 1], weights=w_o))
    a_i = float(np.average(rz_i[:, 0] - b * rz_i[:, 1], weights=w_i))
    rms_o = float(np.sqrt(np.average((rz_o[:, 0] - a_o - b * rz_o[:, 1]) ** 2, weights=w_o)))
    rms_i = float(np.sqrt(np.average((rz_i[:, 0] - a_i - b * rz_i[:, 1]) ** 2, weights=w_i)))
    beta = math.atan(b)
    if abs(beta) < 1e-9:
        beta = 0.0
    thickness = (a_o - a_i) * math.cos(beta)
    fit = ConeFit(bottom_radius=a_o, height=profile.height, cone_angle=beta,
                  wall_thickness=thickness, outer_rms=rms_o, inner_rms=rms_i)
    remark = ''
    if rms_o > CONE_VIEW_RMS or rms_i > CONE_VIEW_RMS:
        walls = [f'{s.name} {s.thickness * 1000:.2f} mm' for s in profile.sections
                 if s.kind in ('cone', 'cylinder')]
        remark = (f'one cone fits this casing with {rms_o * 1000:.1f} mm (outer) and '
                  f'{rms_i * 1000:.1f} mm (inner) RMS: it has {len(profile.sections)} '
                  f'sections (walls: {", ".join(walls)}); the single-cone planner sees the '
                  f'cone R0 {a_o:.4f} m, beta {math.degrees(beta):.3f} deg, wall '
                  f'{thickness * 1000:.2f} mm until planning per section (issue 14.2)')
    if beta < 0.0:
        return fit, None, (
            f'the casing narrows upward (single-cone half-angle {math.degrees(beta):.3f} '
            'deg): the single-cone planner needs the wide end up; load the mesh with '
            "up='widening' (bottom = narrow end) to plan it")
    try:
        cone = ConeCasing(bottom_radius=a_o, height=profile.height, cone_angle=beta,
                          wall_thickness=thickness, frame_id=frame_id)
    except CasingError as exc:
        return fit, None, f'no single cone represents this casing: {exc}'
    return fit, cone, remark


@dataclass(frozen=True)
class MeshCasing:
    """A real casing given as a mesh: the mesh itself and its axisymmetric model.

    The design surface is :meth:`mesh` (in the workpiece frame: the loader fits the axis and
    moves the mesh there, see :mod:`casescan_planner.core.axisym`); the nominal wall is the
    fitted :attr:`profile` with its sections. The single-cone planner uses :attr:`cone`, the
    cone that best fits the profile (:func:`single_cone_view`).

    :param wall_mesh: watertight triangle mesh in the workpiece frame, m (the design
        surface; :meth:`mesh` returns it).
    :param fit: how well one cone fits the profile.
    :param model: the axisymmetric fit: axis, transform, units, profile, residuals.
    :param identity: name and content hash (of the file's bytes, or of the mesh arrays).
    :param cone_view: the single cone, None if none represents the part.
    :param cone_reason: why there is no single cone (or how badly it fits).
    :param path: file it was loaded from ('' if built in memory).
    :param notes: remarks of the loader (units converted, frame moved, single cone poor).
    """

    wall_mesh: trimesh.Trimesh
    fit: ConeFit
    model: AxisymmetricFit
    identity: CasingIdentity
    cone_view: Optional[ConeCasing]
    cone_reason: str = ''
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
    def cone(self) -> ConeCasing:
        """The single cone fitted to the profile (the planner's model until issue 14.2).

        :raises CasingError: when no cone represents the part (it narrows upward, ...).
        """
        if self.cone_view is None:
            where = f' ({self.path})' if self.path else ''
            raise CasingError(f'mesh casing{where}: {self.cone_reason}')
        return self.cone_view

    @property
    def profile(self) -> WallProfile:
        """The nominal wall section (workpiece frame)."""
        return self.model.profile

    @property
    def sections(self) -> Tuple[Section, ...]:
        """Sections of the wall (see :class:`~casescan_planner.core.profile.Section`)."""
        return self.model.profile.sections

    @property
    def name(self) -> str:
        """Casing name: the file's stem."""
        return self.identity.name

    @property
    def bottom_radius(self) -> float:
        """Fitted nominal outer radius at z = 0, m (single cone)."""
        return self.cone.bottom_radius

    @property
    def height(self) -> float:
        """Axial height, m."""
        return self.model.profile.height

    @property
    def cone_angle(self) -> float:
        """Fitted cone half-angle, rad (single cone)."""
        return self.cone.cone_angle

    @property
    def wall_thickness(self) -> float:
        """Fitted nominal wall thickness, m (single cone)."""
        return self.cone.wall_thickness

    @property
    def features(self) -> Tuple[Feature, ...]:
        """Mesh casings carry their features in the mesh, not as Feature objects."""
        return ()

    @property
    def frame_id(self) -> str:
        """Frame of the mesh."""
        return self.cone_view.frame_id if self.cone_view is not None else 'workpiece'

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

    @functools.cached_property
    def thickness_tool(self) -> MeshThickness:
        """Ray scene of the mesh for wall-thickness measurements (built once)."""
        return MeshThickness(self.wall_mesh)

    def design_thickness(self, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Design wall thickness measured on the mesh, normal to the outer wall.

        At each ``(theta, z)`` a ray goes through the material along the inward normal of
        the profile's outer-wall segment at height ``z`` (flange rims included), from the
        nominal outer surface; see :mod:`casescan_planner.core.wallthickness`.

        :param theta: azimuths, rad (broadcast with ``z``).
        :param z: heights, m (clipped to the part).
        :returns: thickness, m, broadcast shape; where a ray meets no material, the
            profile's nominal thickness there.
        """
        th, zz = np.broadcast_arrays(np.asarray(theta, dtype=float),
                                     np.asarray(z, dtype=float))
        shape = th.shape
        th, zz = th.ravel(), np.clip(zz.ravel(), self.profile.z_min, self.profile.z_max)
        out = np.full(th.size, np.nan)
        nominal = np.full(th.size, np.nan)
        for seg in self.profile.segments_of('outer'):
            z0, z1 = seg.z_range
            sel = (zz >= z0) & (zz <= z1) & np.isnan(nominal)
            if not sel.any():
                continue
            u = (zz[sel] - seg.start[1]) / (seg.end[1] - seg.start[1])
            pts, into = wall_points(self.profile, seg.index, u, th[sel])
            thick, _ = self.thickness_tool.through(pts, into)
            out[sel] = thick
            nominal[sel] = self.profile.thickness_at(seg.index, np.clip(u, 1e-6, 1 - 1e-6))
        out = np.where(np.isfinite(out), out, nominal)
        return out.reshape(shape)

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh, *, path: str = '', units: str = 'auto',
                  up: UpRule = 'auto', frame_id: str = 'workpiece',
                  identity: Optional[CasingIdentity] = None,
                  options: FitOptions = FitOptions()) -> 'MeshCasing':
        """Fit the axisymmetric model to a mesh (see :func:`axisym.fit_axisymmetric`).

        :param mesh: triangle mesh in any placement (file frame).
        :param path: source file for messages.
        :param units: ``'m'``, ``'mm'`` or ``'auto'`` (decided from the extent and reported
            in :attr:`notes` when converted).
        :param up: which end is the bottom: ``'auto'``, ``'widening'``, ``'narrowing'`` or
            a file-frame vector (see :func:`axisym.fit_axis`).
        :param frame_id: frame id of the casing.
        :param identity: name and hash (default: hash of the mesh arrays, name from the
            path).
        :param options: fit options.
        :returns: the mesh casing (its mesh moved to the workpiece frame).
        :raises MeshError: on an empty, non-watertight, huge, non-axisymmetric mesh, unknown
            units, no axis or a degenerate profile, with the fix in the message.
        """
        where = f' ({path})' if path else ''
        model = fit_axisymmetric(mesh, units=units, up=up, options=options, where=where)
        fit, cone, remark = single_cone_view(model.profile, frame_id)
        if identity is None:
            name = os.path.splitext(os.path.basename(path))[0] if path else 'mesh casing'
            identity = CasingIdentity(name, hash_mesh_arrays(mesh.vertices, mesh.faces),
                                      'mesh')
        notes = model.notes + ((remark,) if remark and cone is not None else ())
        return cls(wall_mesh=model.mesh, fit=fit, model=model, identity=identity, cone_view=cone,
                   cone_reason=remark, path=path, notes=tuple(notes))

    @classmethod
    def from_file(cls, path: str, *, units: str = 'auto', up: UpRule = 'auto',
                  frame_id: str = 'workpiece',
                  options: FitOptions = FitOptions()) -> 'MeshCasing':
        """Load a casing mesh (STL, OBJ, PLY, ... via trimesh) and fit its model.

        :param path: mesh file, any placement; units m or mm (see :meth:`from_mesh`).
        :param units: see :meth:`from_mesh`.
        :param up: see :meth:`from_mesh`.
        :param frame_id: frame id of the casing.
        :param options: fit options.
        :returns: the mesh casing; its identity hashes the file's bytes.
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
        ident = CasingIdentity(os.path.splitext(os.path.basename(path))[0], hash_file(path),
                               'mesh file')
        return cls.from_mesh(loaded, path=path, units=units, up=up, frame_id=frame_id,
                             identity=ident, options=options)


#: Mesh casings kept by :func:`load_mesh_casing` (most recently used last).
MESH_CACHE_SIZE = 4
_mesh_cache: 'collections.OrderedDict[tuple, MeshCasing]' = collections.OrderedDict()
_mesh_cache_lock = threading.Lock()


def load_mesh_casing(path: str, frame_id: str = 'workpiece') -> 'MeshCasing':
    """:meth:`MeshCasing.from_file`, kept for the same file content (path and SHA-256).

    Loading and fitting a large mesh takes seconds (3 s for 209k faces); a simulator or a
    report decodes the same plan's casing many times, hashing the file costs milliseconds.
    The :data:`MESH_CACHE_SIZE` most recently used casings are kept; a file changed on disk
    is loaded again.

    :param path: mesh file.
    :param frame_id: frame id of the casing.
    :returns: the casing (shared: do not change it).
    :raises MeshError: see :meth:`MeshCasing.from_file`.
    """
    try:
        key = (os.path.realpath(path), hash_file(path), frame_id)
    except (OSError, TypeError):
        return MeshCasing.from_file(path, frame_id=frame_id)     # raises the clear error
    with _mesh_cache_lock:
        hit = _mesh_cache.get(key)
        if hit is not None:
            _mesh_cache.move_to_end(key)
            return hit
    casing = MeshCasing.from_file(path, frame_id=frame_id)
    with _mesh_cache_lock:
        _mesh_cache[key] = casing
        while len(_mesh_cache) > MESH_CACHE_SIZE:
            _mesh_cache.popitem(last=False)
    return casing


def casing_from_parameters(bottom_radius: float, height: float, cone_angle: float,
                           wall_thickness: float, *, mesh_file: str = '',
                           with_features: bool = False,
                           frame_id: str = 'workpiece') -> Any:
    """Build a casing from the fields of ``casescan_msgs/CasingGeometry``.

    :param bottom_radius: R0, m (ignored when ``mesh_file`` is given).
    :param height: H, m (ignored with a mesh).
    :param cone_angle: beta, rad (ignored with a mesh).
    :param wall_thickness: nominal wall, m (ignored with a mesh).
    :param mesh_file: mesh of the real part, or a YAML section list (``.yaml`` / ``.yml``,
        :class:`~casescan_planner.core.sections.ProfileCasing`); '' = parametric cone.
    :param with_features: parametric cone: add the paper's milled features scaled to it
        (see :func:`paper_features`).
    :param frame_id: frame id.
    :returns: the casing.
    :raises CasingError: on invalid parameters or a bad mesh.
    """
    if mesh_file:
        if os.path.splitext(mesh_file)[1].lower() in SECTION_LIST_SUFFIXES:
            from casescan_planner.core.sections import ProfileCasing
            return ProfileCasing.from_yaml(mesh_file, frame_id=frame_id)
        return load_mesh_casing(mesh_file, frame_id=frame_id)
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


def casing_summary(casing: Any) -> str:
    """One-line description of a casing for logs.

    :param casing: the casing (cone, mesh or section list).
    :returns: text with R0, H, beta (deg), wall (mm) and the number of features (the single
        cone of a mesh casing or section list), plus its sections and identity.
    """
    src: Optional[str] = getattr(casing, 'path', None)
    try:
        cone = casing.cone
        text = (f'R0 {cone.bottom_radius:.4f} m, H {cone.height:.4f} m, beta '
                f'{math.degrees(cone.cone_angle):.3f} deg, wall '
                f'{cone.wall_thickness * 1000:.2f} mm, '
                f'{len(getattr(casing, "features", ()))} features')
    except CasingError as exc:
        text = f'H {casing.height:.4f} m, no single cone ({exc})'
    if not isinstance(casing, ConeCasing):
        text += (f', {len(casing.sections)} sections ('
                 f'{", ".join(s.name for s in casing.sections)}), {casing.identity}')
    return text + (f', mesh {src}' if src else '')
