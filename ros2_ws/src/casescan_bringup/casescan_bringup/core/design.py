"""Design geometry the report compares measurements with: a casing as a truncated cone.

The report needs only this interface of a casing (workpiece frame, z up the axis, m, rad):
``height``, ``cone_angle``, ``outer_radius(z)``, ``inner_radius(z)``,
``design_thickness(theta, z)`` (wall thickness normal to the wall, features included) and
``sample_surface(surface, spacing)`` returning an object with ``points`` (N, 3), ``theta``
(N,) and ``z`` (N,). The planner's casings (``casescan_planner.core.casing``) provide it: the
report's casing is the one the plan was made for.
"""
from __future__ import annotations

from typing import Any, Protocol

import numpy as np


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
