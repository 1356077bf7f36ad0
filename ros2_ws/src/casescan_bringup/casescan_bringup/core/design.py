"""Design geometry the report compares measurements with: a casing as a truncated cone.

The report needs only this interface of a casing (workpiece frame, z up the axis, m, rad):
``height``, ``cone_angle``, ``outer_radius(z)``, ``inner_radius(z)``,
``design_thickness(theta, z)`` (wall thickness normal to the wall, features included) and
``sample_surface(surface, spacing)`` returning an object with ``points`` (N, 3), ``theta``
(N,) and ``z`` (N,). The planner's ``casescan_planner.core.casing.ConeCasing`` provides it;
:class:`AnalyticCone` is a plain cone of constant wall (no features) with the same interface.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import ReportError


class DesignCasing(Protocol):
    """What the report needs from a casing model."""

    height: float
    cone_angle: float

    def outer_radius(self, z: Any) -> Any:
        """Outer wall radius at height z, m."""

    def inner_radius(self, z: Any) -> Any:
        """Inner wall radius at height z, m."""

    def design_thickness(self, theta: Any, z: Any) -> Any:
        """Design wall thickness normal to the wall at (theta, z), m."""

    def sample_surface(self, surface: str, spacing: float = 0.001) -> Any:
        """Points of the design surface ``'outer'`` or ``'inner'`` about ``spacing`` apart."""


@dataclass
class SurfaceSampling:
    """Samples of a design surface.

    :ivar points: (N, 3) positions, workpiece frame, m.
    :ivar normals: (N, 3) unit normals pointing away from the material, into free space.
    :ivar theta: (N,) azimuth in [0, 2 pi), rad.
    :ivar z: (N,) height, m.
    """

    points: np.ndarray
    normals: np.ndarray
    theta: np.ndarray
    z: np.ndarray


@dataclass
class AnalyticCone:
    """A thin truncated cone with a constant wall, outer radius ``R0 + z tan(beta)``.

    :param bottom_radius: outer radius at z = 0, m.
    :param height: axial height, m.
    :param cone_angle: half-angle beta, rad, 0 <= beta < pi / 2.
    :param wall_thickness: wall thickness normal to the wall, m.
    :raises ReportError: for non-positive sizes or an angle out of range.
    """

    bottom_radius: float
    height: float
    cone_angle: float
    wall_thickness: float

    def __post_init__(self) -> None:
        """Validate the parameters."""
        values = (self.bottom_radius, self.height, self.cone_angle, self.wall_thickness)
        if not all(math.isfinite(v) for v in values):
            raise ReportError(f'casing parameters must be finite, got {values}')
        if self.bottom_radius <= 0 or self.height <= 0 or self.wall_thickness <= 0:
            raise ReportError('bottom_radius, height and wall_thickness must be > 0 m, got '
                              f'{self.bottom_radius}, {self.height}, {self.wall_thickness}')
        if not 0 <= self.cone_angle < math.pi / 2:
            raise ReportError(f'cone_angle must be in [0, pi/2) rad, got {self.cone_angle}')
        if self.wall_thickness / math.cos(self.cone_angle) >= self.bottom_radius:
            raise ReportError('wall_thickness must be smaller than the bottom radius')

    def outer_radius(self, z: Any) -> Any:
        """Outer radius at height ``z`` (m, scalar or array), m."""
        return self.bottom_radius + np.asarray(z, dtype=float) * math.tan(self.cone_angle)

    def inner_radius(self, z: Any) -> Any:
        """Inner radius at height ``z``: the outer one less the wall measured radially, m."""
        return self.outer_radius(z) - self.wall_thickness / math.cos(self.cone_angle)

    def design_thickness(self, theta: Any, z: Any) -> Any:
        """Constant wall thickness, broadcast to the shape of ``theta`` and ``z``, m."""
        return np.full(np.broadcast(np.asarray(theta), np.asarray(z)).shape,
                       float(self.wall_thickness))

    def sample_surface(self, surface: str, spacing: float = 0.001) -> SurfaceSampling:
        """Sample the outer or inner wall on rings ``spacing`` apart along the generatrix.

        Each ring holds ``ceil(2 pi r / spacing)`` equally spaced points, so the samples are
        close to uniform in area (each stands for about ``spacing**2`` of surface).

        :param surface: ``'outer'`` or ``'inner'``.
        :param spacing: sample spacing, m, > 0.
        :raises ReportError: for another surface name or a bad spacing.
        """
        if surface not in ('outer', 'inner'):
            raise ReportError(f"surface must be 'outer' or 'inner', got {surface!r}")
        if not (math.isfinite(spacing) and spacing > 0):
            raise ReportError(f'spacing must be > 0 m, got {spacing}')
        beta = self.cone_angle
        slant = self.height / math.cos(beta)
        rows = max(1, int(math.ceil(slant / spacing)))
        z_rows = (np.arange(rows) + 0.5) * (self.height / rows)
        radius_fn = self.outer_radius if surface == 'outer' else self.inner_radius
        r_rows = radius_fn(z_rows)
        counts = np.ceil(2 * math.pi * r_rows / spacing).astype(np.int64)
        row_of = np.repeat(np.arange(rows), counts)
        starts = np.cumsum(counts) - counts
        k = np.arange(counts.sum()) - starts[row_of]
        theta = (k + 0.5 * (row_of % 2)) * (2 * math.pi / counts[row_of])
        z = z_rows[row_of]
        r = r_rows[row_of]
        points = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
        sign = 1.0 if surface == 'outer' else -1.0
        normals = sign * np.column_stack([math.cos(beta) * np.cos(theta),
                                          math.cos(beta) * np.sin(theta),
                                          np.full_like(theta, -math.sin(beta))])
        return SurfaceSampling(points, normals, theta, z)


def casing_from_geometry(bottom_radius: float, height: float, cone_angle: float,
                         wall_thickness: float, with_features: bool = False,
                         mesh_file: str = '') -> DesignCasing:
    """Design casing of a plan's ``CasingGeometry``: the planner's model when installed.

    :param bottom_radius: R0, m.
    :param height: H, m.
    :param cone_angle: beta, rad.
    :param wall_thickness: nominal wall, m.
    :param with_features: whether the chemically milled features are part of the design.
    :param mesh_file: mesh of the real part ('' = the parametric cone).
    :returns: ``casescan_planner.core.casing.ConeCasing`` when that module is importable, else
        an :class:`AnalyticCone` (no features).
    :raises ReportError: for impossible geometry.
    """
    try:
        from casescan_planner.core import casing as planner_casing
    except ImportError:
        planner_casing = None
    if planner_casing is not None and hasattr(planner_casing, 'casing_from_parameters'):
        try:
            return planner_casing.casing_from_parameters(
                bottom_radius=bottom_radius, height=height, cone_angle=cone_angle,
                wall_thickness=wall_thickness, mesh_file=mesh_file,
                with_features=with_features)
        except Exception as exc:  # the planner's CasingError and mesh loading errors
            raise ReportError(f'cannot build the design casing: {exc}') from exc
    if mesh_file:
        raise ReportError('a mesh casing needs casescan_planner (not installed)')
    return AnalyticCone(float(bottom_radius), float(height), float(cone_angle),
                        float(wall_thickness))


def thickness_at(casing: DesignCasing, theta: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Vectorised ``design_thickness``, falling back to a loop for scalar-only models, m."""
    theta = np.asarray(theta, dtype=float)
    z = np.asarray(z, dtype=float)
    try:
        out = np.asarray(casing.design_thickness(theta, z), dtype=float)
        if out.shape == theta.shape:
            return out
    except (TypeError, ValueError):
        pass
    return np.array([float(casing.design_thickness(t, h)) for t, h in zip(theta, z)])
