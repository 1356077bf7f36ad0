"""Wall section of an axisymmetric casing: profile segments, sections and the solid of revolution.

An axisymmetric casing is its wall section in the meridian half-plane ``(r, z)`` of the
workpiece frame (origin at the bottom centre, z up the axis, ``r >= 0`` the distance from the
axis): one closed polygon, stored counter-clockwise with ``r`` as abscissa and ``z`` as
ordinate, so the material lies to the left of every edge. Each edge is a :class:`ProfileSegment`:

* ``'cone'``: a conical wall, half-angle ``beta != 0`` (signed: ``beta > 0`` widens upward);
* ``'cylinder'``: ``beta == 0``;
* ``'face'``: a radial face perpendicular to the axis (end rims, flange faces, steps), an
  annulus seen along the axis; its material normal is ``+z`` or ``-z``.

Cones and cylinders bound the ``'outer'`` wall (material normal pointing away from the axis)
or the ``'inner'`` wall (toward the axis). Segments are grouped into :class:`Section` objects
the way a user describes the part: wall sections (``'section 1'``: one conical or
cylindrical piece of the outer wall with the inner wall behind it), flanges (a short run of
wall standing proud between two faces, with those faces) and the remaining faces (end faces,
steps).

The planner plans rings per cone/cylinder segment with that segment's ``beta``, its height
and bottom radius (the paper's ring model, Eq. 2-18), and face rings over each face segment
(``r_range`` at ``z``, looking along ``-face_normal``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
import trimesh

from casescan_planner.core.kinds import SURFACES
from casescan_planner.errors import CasingError

#: Kinds of profile segments (not the motion kinds of plans, :mod:`kinds`).
PROFILE_KINDS = ('cone', 'cylinder', 'face')
#: What a segment bounds: a wall of :data:`~casescan_planner.core.kinds.SURFACES` or a face.
WALLS = SURFACES + ('face',)
SECTION_KINDS = ('cone', 'cylinder', 'flange', 'face')

#: Edges within this angle of the radial (axial) direction become faces (cylinders), rad.
ANGLE_TOL = math.radians(0.02)
#: Edges shorter than this are dropped when a polygon is cleaned, m.
MIN_EDGE = 1e-6
#: A wall run between two faces is a flange when its axial length is at most this many
#: times the radial width of a bounding step face.
FLANGE_RATIO = 2.0
#: Largest mesh :meth:`WallProfile.mesh` builds, faces.
MAX_FACES = 6_000_000

Point = Tuple[float, float]


@dataclass(frozen=True)
class ProfileSegment:
    """One straight edge of the wall section, in the loop order of its profile.

    :param index: position in :attr:`WallProfile.segments`.
    :param start: ``(r, z)`` start point, m (material on the left when going to ``end``).
    :param end: ``(r, z)`` end point, m.
    """

    index: int
    start: Point
    end: Point

    @property
    def kind(self) -> str:
        """``'face'`` if the edge is radial (``dz == 0``), ``'cylinder'`` if axial, else cone."""
        if self.end[1] == self.start[1]:
            return 'face'
        if self.end[0] == self.start[0]:
            return 'cylinder'
        return 'cone'

    @property
    def normal(self) -> Tuple[float, float]:
        """Unit normal ``(n_r, n_z)`` out of the material (right of the edge direction)."""
        dr, dz = self.end[0] - self.start[0], self.end[1] - self.start[1]
        n = math.hypot(dr, dz)
        return (dz / n, -dr / n)

    @property
    def wall(self) -> str:
        """``'outer'`` (normal away from the axis), ``'inner'`` (toward it) or ``'face'``."""
        if self.kind == 'face':
            return 'face'
        return 'outer' if self.normal[0] > 0.0 else 'inner'

    @property
    def face_normal(self) -> int:
        """Faces: ``+1`` if the material normal is ``+z`` (material below), ``-1`` if ``-z``.

        Cones and cylinders: 0.
        """
        if self.kind != 'face':
            return 0
        return 1 if self.normal[1] > 0.0 else -1

    @property
    def bottom(self) -> Point:
        """End point with the smaller z (faces: the one nearer the axis), m."""
        a, b = self.start, self.end
        if a[1] != b[1]:
            return a if a[1] < b[1] else b
        return a if a[0] <= b[0] else b

    @property
    def top(self) -> Point:
        """End point with the larger z (faces: the one farther from the axis), m."""
        return self.end if self.bottom == self.start else self.start

    @property
    def beta(self) -> float:
        """Signed half-angle, rad: ``atan((r_top - r_bottom) / (z_top - z_bottom))``.

        Positive when the wall widens upward, negative when it narrows, 0 for cylinders;
        ``pi / 2`` for faces (the generatrix is perpendicular to the axis).
        """
        if self.kind == 'face':
            return math.pi / 2.0
        (r0, z0), (r1, z1) = self.bottom, self.top
        return math.atan((r1 - r0) / (z1 - z0))

    @property
    def length(self) -> float:
        """Length of the generatrix (slant length), m."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def height(self) -> float:
        """Axial extent ``z_top - z_bottom``, m (0 for faces)."""
        return abs(self.end[1] - self.start[1])

    @property
    def area(self) -> float:
        """Area of the surface of revolution swept by the segment, ``pi (r0 + r1) L``, m^2."""
        return math.pi * (self.start[0] + self.end[0]) * self.length

    @property
    def z_range(self) -> Tuple[float, float]:
        """``(z_min, z_max)``, m."""
        return (min(self.start[1], self.end[1]), max(self.start[1], self.end[1]))

    @property
    def r_range(self) -> Tuple[float, float]:
        """``(r_min, r_max)``, m."""
        return (min(self.start[0], self.end[0]), max(self.start[0], self.end[0]))

    def radius_at(self, z: np.ndarray) -> np.ndarray:
        """Radius of a cone or cylinder at height ``z`` (linear, extrapolated outside).

        :param z: heights, m.
        :returns: radii, m.
        :raises CasingError: for a face (its radius is not a function of z).
        """
        if self.kind == 'face':
            raise CasingError(f'segment {self.index} is a face: its radius is not a function '
                              'of z (use r_range)')
        (r0, z0), (r1, z1) = self.bottom, self.top
        return r0 + (np.asarray(z, dtype=float) - z0) * ((r1 - r0) / (z1 - z0))

    def point_at(self, u: np.ndarray) -> np.ndarray:
        """Points along the segment, ``start + u (end - start)``.

        :param u: parameters in [0, 1], any shape.
        :returns: ``(..., 2)`` array of ``(r, z)``, m.
        """
        uu = np.asarray(u, dtype=float)[..., None]
        return np.asarray(self.start) + uu * (np.asarray(self.end) - np.asarray(self.start))

    def normal_3d(self, theta: np.ndarray) -> np.ndarray:
        """Material normal in the workpiece frame at azimuths ``theta``.

        :param theta: azimuths, rad, shape ``(N,)`` or scalar.
        :returns: ``(N, 3)`` (or ``(3,)``) unit normals.
        """
        th = np.asarray(theta, dtype=float)
        n_r, n_z = self.normal
        return np.stack([n_r * np.cos(th), n_r * np.sin(th), np.full_like(th, n_z)], axis=-1)

    def describe(self) -> str:
        """Return a one-line description (kind, wall, ranges, beta)."""
        z0, z1 = self.z_range
        r0, r1 = self.r_range
        if self.kind == 'face':
            side = '+z' if self.face_normal > 0 else '-z'
            return (f'face ({side}) at z {z0:.4f} m, r {r0:.4f}-{r1:.4f} m')
        return (f'{self.wall} {self.kind} z {z0:.4f}-{z1:.4f} m, r {self.bottom[0]:.4f}->'
                f'{self.top[0]:.4f} m, beta {math.degrees(self.beta):.3f} deg')


@dataclass(frozen=True)
class Section:
    """A named group of segments: how a user talks about the part.

    :param name: e.g. ``'section 1'``, ``'bottom flange'``, ``'top end face'`` (or the name
        given in a section list).
    :param kind: ``'cone'`` or ``'cylinder'`` (a wall section: one outer-wall segment and the
        inner wall behind it), ``'flange'`` (a short run of wall standing proud between two
        faces, with those faces) or ``'face'`` (an end face or a step).
    :param main: index of the segment that defines the section (the outer-wall segment of a
        wall section, the rim of a flange, the face of a face section).
    :param segments: indices of all its segments in :attr:`WallProfile.segments`.
    :param z_range: ``(z_min, z_max)`` of its segments, m.
    :param thickness: nominal wall thickness normal to the main segment at its middle,
        measured in the section polygon, m (NaN for face sections).
    """

    name: str
    kind: str
    main: int
    segments: Tuple[int, ...]
    z_range: Tuple[float, float]
    thickness: float

    def describe(self, profile: 'WallProfile') -> str:
        """Return a one-line description of the section.

        :param profile: the profile the section belongs to.
        :returns: text with kind, z range, radii, beta and wall thickness.
        """
        seg = profile.segments[self.main]
        text = f'{self.name}: {self.kind}, z {self.z_range[0]:.4f}-{self.z_range[1]:.4f} m'
        if self.kind in ('cone', 'cylinder'):
            text += (f', outer r {seg.bottom[0]:.4f}->{seg.top[0]:.4f} m, beta '
                     f'{math.degrees(seg.beta):.3f} deg')
        elif self.kind == 'face':
            text += f', r {seg.r_range[0]:.4f}-{seg.r_range[1]:.4f} m'
        else:
            text += f', rim r {seg.r_range[1]:.4f} m'
        if math.isfinite(self.thickness):
            text += f', wall {self.thickness * 1000:.3f} mm'
        return text


def _signed_area(v: np.ndarray) -> float:
    """Shoelace area of a closed polygon (positive when counter-clockwise in (r, z)).

    :param v: ``(N, 2)`` vertices.
    :returns: signed area, m^2.
    """
    r, z = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(r * np.roll(z, -1) - np.roll(r, -1) * z))


def _segments_intersect(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Return whether the closed segments ``pq`` and ``ab`` properly cross or overlap.

    :param p: start of the first segment.
    :param q: end of the first segment.
    :param a: start of the second segment.
    :param b: end of the second segment.
    :returns: True if they share a point.
    """
    def orient(o: np.ndarray, s: np.ndarray, t: np.ndarray) -> float:
        return float((s[0] - o[0]) * (t[1] - o[1]) - (s[1] - o[1]) * (t[0] - o[0]))

    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 != 0 and d2 != 0 \
            and d3 != 0 and d4 != 0:
        return True

    def on(o: np.ndarray, s: np.ndarray, t: np.ndarray, d: float) -> bool:
        return d == 0 and min(o[0], s[0]) <= t[0] <= max(o[0], s[0]) \
            and min(o[1], s[1]) <= t[1] <= max(o[1], s[1])

    return on(a, b, p, d1) or on(a, b, q, d2) or on(p, q, a, d3) or on(p, q, b, d4)


def _clean_loop(v: np.ndarray, angle_tol: float) -> np.ndarray:
    """Drop repeated points and merge consecutive edges that are collinear within a tolerance.

    :param v: ``(N, 2)`` closed loop.
    :param angle_tol: merge angle, rad.
    :returns: cleaned loop.
    """
    changed = True
    while changed and len(v) >= 3:
        changed = False
        nxt = np.roll(v, -1, axis=0)
        keep = np.hypot(*(nxt - v).T) > MIN_EDGE
        if not keep.all():
            v = v[keep]
            changed = True
            continue
        prev = np.roll(v, 1, axis=0)
        nxt = np.roll(v, -1, axis=0)
        d0, d1 = v - prev, nxt - v
        cross = d0[:, 0] * d1[:, 1] - d0[:, 1] * d1[:, 0]
        dot = np.einsum('ij,ij->i', d0, d1)
        ang = np.abs(np.arctan2(cross, dot))
        i = int(np.argmin(ang))
        if ang[i] <= angle_tol:
            v = np.delete(v, i, axis=0)
            changed = True
    return v


def _snap(v: np.ndarray, angle_tol: float) -> np.ndarray:
    """Make edges within ``angle_tol`` of radial exactly radial and of axial exactly axial.

    :param v: ``(N, 2)`` closed loop.
    :param angle_tol: snap angle, rad.
    :returns: snapped copy.
    """
    v = v.copy()
    n = len(v)
    s = math.sin(angle_tol)
    for i in range(n):
        j = (i + 1) % n
        dr, dz = v[j] - v[i]
        length = math.hypot(dr, dz)
        if abs(dz) <= length * s:
            v[i, 1] = v[j, 1] = 0.5 * (v[i, 1] + v[j, 1])
        elif abs(dr) <= length * s:
            v[i, 0] = v[j, 0] = 0.5 * (v[i, 0] + v[j, 0])
    return v


@dataclass(frozen=True, eq=False)
class WallProfile:
    """The wall section of an axisymmetric casing (see the module docstring).

    Build it with :meth:`from_polygon`; the constructor takes already consistent parts.

    :param vertices: ``(N, 2)`` polygon ``(r, z)`` counter-clockwise, m, workpiece frame.
    :param segments: its edges, ``segments[i]`` from ``vertices[i]`` to ``vertices[i + 1]``.
    :param sections: the segment groups.
    """

    vertices: np.ndarray
    segments: Tuple[ProfileSegment, ...]
    sections: Tuple[Section, ...]

    # ----------------------------------------------------------------- building
    @classmethod
    def from_polygon(cls, points: Sequence[Sequence[float]], *,
                     names: Optional[Dict[Tuple[float, float], str]] = None,
                     angle_tol: float = ANGLE_TOL, what: str = 'profile') -> 'WallProfile':
        """Clean, classify and group a wall-section polygon.

        Repeated points and collinear edges are merged, edges within ``angle_tol`` of radial
        (axial) become exact faces (cylinders), the loop is turned counter-clockwise.

        :param points: ``(N, 2)`` closed polygon ``(r, z)``, m, either orientation.
        :param names: optional section names keyed by a ``(z, r)`` point of the section's
            main segment's middle (see :func:`name_sections`).
        :param angle_tol: snapping angle, rad.
        :param what: what the polygon is, for error messages.
        :returns: the profile.
        :raises CasingError: on a degenerate profile (fewer than 3 corners, zero area, a
            point on or across the axis, self-intersecting edges, non-finite values).
        """
        v = np.asarray(points, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2:
            raise CasingError(f'{what}: polygon must be an (N, 2) array of (r, z), got shape '
                              f'{v.shape}')
        if not np.all(np.isfinite(v)):
            raise CasingError(f'{what}: polygon has non-finite coordinates')
        if len(v) >= 2 and np.allclose(v[0], v[-1]):
            v = v[:-1]
        v = _clean_loop(v, 0.0)
        if len(v) < 3:
            raise CasingError(f'degenerate {what}: {len(v)} distinct corners (a wall section '
                              'needs at least 3)')
        area = _signed_area(v)
        extent = float(np.max(np.ptp(v, axis=0)))
        if abs(area) <= 1e-9 * extent * extent:
            raise CasingError(f'degenerate {what}: the wall section has no area ({area:.3g} '
                              'm^2): outer and inner profile coincide')
        if area < 0.0:
            v = v[::-1].copy()
        v = _clean_loop(_snap(_clean_loop(v, angle_tol), angle_tol), angle_tol)
        if len(v) < 3 or _signed_area(v) <= 0.0:
            raise CasingError(f'degenerate {what}: nothing left after merging collinear edges')
        # canonical start: the lowest corner nearest the axis (segment 0 starts the bottom)
        start = int(np.lexsort((v[:, 0], v[:, 1]))[0])
        v = np.roll(v, -start, axis=0)
        if float(v[:, 0].min()) <= 0.0:
            i = int(np.argmin(v[:, 0]))
            raise CasingError(
                f'degenerate {what}: the wall section reaches the axis (r = {v[i, 0]:.4g} m '
                f'at z = {v[i, 1]:.4f} m): a casing is a hollow wall around a bore; give an '
                'inner profile with r > 0')
        n = len(v)
        for i in range(n):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue
                if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                    raise CasingError(
                        f'degenerate {what}: edges {i} and {j} of the wall section cross '
                        f'(near r {v[i, 0]:.4f} m, z {v[i, 1]:.4f} m): outer and inner '
                        'profile must not intersect')
        segs = tuple(ProfileSegment(i, (float(v[i, 0]), float(v[i, 1])),
                                    (float(v[(i + 1) % n, 0]), float(v[(i + 1) % n, 1])))
                     for i in range(n))
        draft = cls(vertices=v, segments=segs, sections=())
        sections = _group_sections(draft)
        if names:
            sections = name_sections(draft, sections, names)
        return cls(vertices=v, segments=segs, sections=sections)

    # ----------------------------------------------------------------- queries
    @property
    def z_min(self) -> float:
        """Lowest point, m (0 in the workpiece frame)."""
        return float(self.vertices[:, 1].min())

    @property
    def z_max(self) -> float:
        """Highest point, m."""
        return float(self.vertices[:, 1].max())

    @property
    def height(self) -> float:
        """Axial extent, m."""
        return self.z_max - self.z_min

    @property
    def r_max(self) -> float:
        """Largest radius, m."""
        return float(self.vertices[:, 0].max())

    @property
    def r_min(self) -> float:
        """Smallest radius (the narrowest bore), m."""
        return float(self.vertices[:, 0].min())

    @property
    def section_area(self) -> float:
        """Area of the wall section, m^2."""
        return _signed_area(self.vertices)

    @property
    def volume(self) -> float:
        """Volume of the solid of revolution (Pappus), m^3."""
        v = self.vertices
        r, z = v[:, 0], v[:, 1]
        r1, z1 = np.roll(r, -1), np.roll(z, -1)
        cross = r * z1 - r1 * z
        # centroid r times area for a polygon: sum (r + r1) cross / 6
        return float(2.0 * math.pi * np.sum((r + r1) * cross) / 6.0)

    def segments_of(self, wall: str) -> Tuple[ProfileSegment, ...]:
        """Segments bounding one wall.

        :param wall: ``'outer'``, ``'inner'`` or ``'face'``.
        :returns: the segments in loop order.
        :raises CasingError: on an unknown wall.
        """
        if wall not in WALLS:
            raise CasingError(f'wall must be one of {WALLS}, got {wall!r}')
        return tuple(s for s in self.segments if s.wall == wall)

    def section(self, name: str) -> Section:
        """Return the section called ``name``.

        :param name: section name.
        :returns: the section.
        :raises CasingError: if there is none (the message lists the names).
        """
        for sec in self.sections:
            if sec.name == name:
                return sec
        raise CasingError(f'no section {name!r}; sections: '
                          f'{", ".join(s.name for s in self.sections)}')

    def section_of(self, index: int) -> Section:
        """Return the section a segment belongs to.

        :param index: segment index.
        :returns: the section.
        :raises CasingError: on a bad index.
        """
        for sec in self.sections:
            if index in sec.segments:
                return sec
        raise CasingError(f'segment index {index} out of range 0..{len(self.segments) - 1}')

    def _crossings(self, z: np.ndarray) -> np.ndarray:
        """Radii where horizontal lines at ``z`` cross the section boundary.

        :param z: ``(M,)`` heights, m.
        :returns: ``(M, N)`` radii (NaN where segment ``j`` does not cross height ``z_i``).
        """
        v = self.vertices
        r0, z0 = v[:, 0], v[:, 1]
        r1, z1 = np.roll(r0, -1), np.roll(z0, -1)
        zz = np.asarray(z, dtype=float)[:, None]
        lo, hi = np.minimum(z0, z1), np.maximum(z0, z1)
        inside = (zz >= lo) & (zz <= hi) & (hi > lo)
        with np.errstate(invalid='ignore', divide='ignore'):
            t = (zz - z0) / (z1 - z0)
        r = r0 + t * (r1 - r0)
        return np.where(inside, r, np.nan)

    def outer_radius(self, z: np.ndarray) -> np.ndarray:
        """Largest radius of the wall section at height ``z`` (heights clipped to the part).

        :param z: heights, m (any shape).
        :returns: radii, m, same shape.
        """
        zz = np.clip(np.asarray(z, dtype=float), self.z_min, self.z_max)
        out = np.nanmax(self._crossings(zz.ravel()), axis=1)
        return out.reshape(zz.shape)

    def inner_radius(self, z: np.ndarray) -> np.ndarray:
        """Smallest radius of the wall section at height ``z`` (the bore).

        :param z: heights, m (any shape).
        :returns: radii, m, same shape.
        """
        zz = np.clip(np.asarray(z, dtype=float), self.z_min, self.z_max)
        out = np.nanmin(self._crossings(zz.ravel()), axis=1)
        return out.reshape(zz.shape)

    def thickness_at(self, index: int, u: np.ndarray) -> np.ndarray:
        """Wall thickness normal to a segment, measured in the section polygon.

        A ray from the point at parameter ``u`` of segment ``index`` into the material
        (against its normal) stays in the meridian plane; the thickness is the distance to the
        first other edge it meets.

        :param index: segment index.
        :param u: parameters along the segment in (0, 1), any shape.
        :returns: thicknesses, m, same shape (NaN if the ray leaves through no edge).
        :raises CasingError: on a bad index.
        """
        if not 0 <= index < len(self.segments):
            raise CasingError(f'segment index {index} out of range 0..{len(self.segments) - 1}')
        seg = self.segments[index]
        uu = np.asarray(u, dtype=float)
        p = seg.point_at(uu.ravel())                                    # (M, 2)
        d = -np.asarray(seg.normal)                                     # into the material
        a = self.vertices
        b = np.roll(a, -1, axis=0)
        e = b - a                                                       # (N, 2)
        # p + t d = a + s e  ->  solve for t, s per (point, edge)
        den = d[0] * e[:, 1] - d[1] * e[:, 0]                           # (N,)
        ap = a[None, :, :] - p[:, None, :]                              # (M, N, 2)
        with np.errstate(invalid='ignore', divide='ignore'):
            t = (ap[..., 0] * e[:, 1] - ap[..., 1] * e[:, 0]) / den
            s = (ap[..., 0] * d[1] - ap[..., 1] * d[0]) / den
        ok = (np.abs(den) > 1e-15) & (s >= -1e-12) & (s <= 1.0 + 1e-12) & (t > 1e-9)
        ok[:, index] = False
        t = np.where(ok, t, np.inf)
        out = t.min(axis=1)
        out[~np.isfinite(out)] = np.nan
        return out.reshape(uu.shape)

    def describe(self) -> List[str]:
        """Return one line per section and per segment (for logs and reports)."""
        lines = [f'wall section: {len(self.segments)} segments, height {self.height:.4f} m, '
                 f'r {self.r_min:.4f}-{self.r_max:.4f} m']
        for sec in self.sections:
            lines.append('  ' + sec.describe(self))
        for seg in self.segments:
            lines.append(f'    [{seg.index}] {seg.describe()}')
        return lines

    def flipped(self) -> 'WallProfile':
        """Return the part turned upside down (``z -> z_max + z_min - z``), sections renamed.

        :returns: the flipped profile (names of automatic sections follow the new geometry).
        """
        v = self.vertices.copy()
        v[:, 1] = self.z_max + self.z_min - v[:, 1]
        return WallProfile.from_polygon(v[::-1], what='flipped profile')

    def to_definition(self) -> Dict[str, object]:
        """Canonical plain-data form (for hashing and JSON): the polygon and section names."""
        return {'vertices': [[float(r), float(z)] for r, z in self.vertices],
                'sections': [{'name': s.name, 'kind': s.kind, 'segments': list(s.segments)}
                             for s in self.sections]}

    # ------------------------------------------------------------------- mesh
    def mesh(self, spacing: float) -> trimesh.Trimesh:
        """Mesh the solid of revolution: closed, watertight, normals out of the material.

        Every profile vertex is a ring of the mesh (edges of faces and corners are exact);
        edges longer than ``spacing`` are subdivided; the azimuth step is about ``spacing`` at
        the largest radius (at least 32 steps). (Casings check ``spacing`` with
        :func:`casescan_planner.core.casing.mesh_spacing` before they call this.)

        :param spacing: target edge length, m, > 0.
        :returns: the mesh, workpiece frame, m.
        :raises CasingError: on a bad spacing or a mesh above :data:`MAX_FACES`.
        """
        h = spacing
        if not isinstance(h, (int, float)) or not math.isfinite(h) or h <= 0.0:
            raise CasingError(f'mesh spacing must be a number > 0 m, got {spacing!r}')
        rings: List[np.ndarray] = []
        n = len(self.vertices)
        for i in range(n):
            a, b = self.vertices[i], self.vertices[(i + 1) % n]
            k = max(1, int(math.ceil(float(np.hypot(*(b - a))) / h - 1e-9)))
            t = np.arange(k)[:, None] / k
            rings.append(a + t * (b - a))
        prof = np.vstack(rings)                                         # (M, 2)
        m = len(prof)
        nt = max(32, int(math.ceil(2.0 * math.pi * self.r_max / h)))
        if 2 * m * nt > MAX_FACES:
            raise CasingError(f'mesh at spacing {h} m would have {2 * m * nt} faces (> '
                              f'{MAX_FACES}); use a larger spacing')
        theta = np.arange(nt) * (2.0 * math.pi / nt)
        ct, st = np.cos(theta), np.sin(theta)
        verts = np.stack([prof[:, 0:1] * ct[None, :], prof[:, 0:1] * st[None, :],
                          np.repeat(prof[:, 1:2], nt, axis=1)], axis=-1).reshape(-1, 3)
        j, i = np.meshgrid(np.arange(m), np.arange(nt), indexing='ij')
        j, i = j.ravel(), i.ravel()
        a = j * nt + i
        b = j * nt + (i + 1) % nt
        c = ((j + 1) % m) * nt + (i + 1) % nt
        d = ((j + 1) % m) * nt + i
        # Profile counter-clockwise in (r, z) and theta counter-clockwise about +z: the quad
        # (a, b, c, d) faces out of the material.
        faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


# --------------------------------------------------------------------- sections
def _runs(profile: WallProfile) -> List[List[int]]:
    """Maximal cyclic runs of consecutive non-face segments of the same wall.

    :param profile: the profile (sections not needed).
    :returns: lists of segment indices in loop order.
    """
    segs = profile.segments
    n = len(segs)
    starts = [i for i in range(n) if segs[i].wall != 'face'
              and segs[i - 1].wall != segs[i].wall]
    if not starts:      # every edge of one wall and no face: impossible for a closed loop
        return [[i for i in range(n) if segs[i].wall != 'face']]
    runs = []
    for s in starts:
        run = [s]
        k = (s + 1) % n
        while segs[k].wall == segs[s].wall and k != s:
            run.append(k)
            k = (k + 1) % n
        runs.append(run)
    return runs


def _group_sections(profile: WallProfile) -> Tuple[Section, ...]:
    """Group the segments of a profile into sections (see :class:`Section`).

    Rules: a run of outer-wall segments preceded (in loop order) by a ``-z`` face and
    followed by a ``+z`` face stands proud of the wall (for the inner wall: ``+z`` then
    ``-z``); it is a flange when at least one of those faces is not an end face (at the
    lowest or highest z of the part) and the run's axial length is at most
    :data:`FLANGE_RATIO` times that face's radial width. The flange takes the run and both
    faces. Every other outer-wall segment is a wall section; every other inner-wall segment
    joins the section of the segment its material ray meets (the wall across), or forms an
    inner section if it meets none; every other face is a face section. Names: wall sections
    ``'section 1'``.. bottom to top; ``'bottom flange'``, ``'top flange'``,
    ``'flange at z = ...'``; ``'bottom end face'``, ``'top end face'``,
    ``'step at z = ...'``.

    :param profile: the profile (its ``sections`` are ignored).
    :returns: the sections, sorted by z.
    """
    segs = profile.segments
    n = len(segs)
    z_lo, z_hi = profile.z_min, profile.z_max
    owner: Dict[int, int] = {}
    groups: List[Dict[str, object]] = []

    def is_end_face(s: ProfileSegment) -> bool:
        return s.kind == 'face' and (s.start[1] == z_lo or s.start[1] == z_hi)

    for run in _runs(profile):
        wall = segs[run[0]].wall
        prev, nxt = segs[(run[0] - 1) % n], segs[(run[-1] + 1) % n]
        want = (-1, 1) if wall == 'outer' else (1, -1)
        if (prev.face_normal, nxt.face_normal) != want:
            continue
        zs = [segs[i].z_range for i in run]
        length = max(z[1] for z in zs) - min(z[0] for z in zs)
        widths = [f.r_range[1] - f.r_range[0] for f in (prev, nxt) if not is_end_face(f)]
        if not widths or length > FLANGE_RATIO * max(widths):
            continue
        if any(i in owner for i in run + [prev.index, nxt.index]):
            continue
        members = [prev.index] + run + [nxt.index]
        main = max(run, key=lambda i: segs[i].length)
        groups.append({'kind': 'flange', 'main': main, 'members': members})
        for i in members:
            owner[i] = len(groups) - 1
    for s in segs:
        if s.wall == 'outer' and s.index not in owner:
            groups.append({'kind': s.kind, 'main': s.index, 'members': [s.index]})
            owner[s.index] = len(groups) - 1
    for s in segs:
        if s.wall != 'inner' or s.index in owner:
            continue
        hit = _ray_hit(profile, s.index)
        if hit is not None and hit in owner and groups[owner[hit]]['kind'] != 'face':
            g = owner[hit]
            groups[g]['members'].append(s.index)              # type: ignore[attr-defined]
            owner[s.index] = g
        else:
            groups.append({'kind': s.kind, 'main': s.index, 'members': [s.index]})
            owner[s.index] = len(groups) - 1
    for s in segs:
        if s.index not in owner:
            groups.append({'kind': 'face', 'main': s.index, 'members': [s.index]})
            owner[s.index] = len(groups) - 1

    def zr(members: Iterable[int]) -> Tuple[float, float]:
        ranges = [segs[i].z_range for i in members]
        return (min(r[0] for r in ranges), max(r[1] for r in ranges))

    out: List[Tuple[Tuple[float, float], Section]] = []
    wall_count = 0
    walls = sorted((g for g in groups if g['kind'] in ('cone', 'cylinder')),
                   key=lambda g: (segs[g['main']].wall != 'outer',   # type: ignore[index]
                                  segs[g['main']].z_range))          # type: ignore[index]
    names: Dict[int, str] = {}
    for g in walls:
        wall_count += 1
        names[id(g)] = f'section {wall_count}'
    for g in groups:
        members = tuple(g['members'])                                # type: ignore[arg-type]
        main = int(g['main'])                                        # type: ignore[arg-type]
        kind = str(g['kind'])
        z0, z1 = zr(members) if kind != 'cone' and kind != 'cylinder' else \
            segs[main].z_range
        if kind == 'flange':
            name = ('bottom flange' if z0 == z_lo else 'top flange' if z1 == z_hi
                    else f'flange at z = {z0:.3f} m')
        elif kind == 'face':
            name = ('bottom end face' if z0 == z_lo else 'top end face' if z0 == z_hi
                    else f'step at z = {z0:.3f} m')
        else:
            name = names[id(g)]
        thick = float('nan')
        if kind != 'face':
            thick = float(np.nanmedian(profile.thickness_at(main, np.array([0.25, 0.5, 0.75]))))
        order = tuple(sorted(members, key=lambda i: (WALLS.index(segs[i].wall), i)))
        out.append(((z0, z1), Section(name=name, kind=kind, main=main, segments=order,
                                      z_range=(z0, z1), thickness=thick)))
    out.sort(key=lambda item: (item[0][0], item[0][1]))
    return _unique_names(tuple(sec for _, sec in out))


def _unique_names(sections: Tuple[Section, ...]) -> Tuple[Section, ...]:
    """Append `` (2)``, `` (3)``.. to repeated section names.

    :param sections: sections.
    :returns: sections with unique names.
    """
    seen: Dict[str, int] = {}
    out = []
    for sec in sections:
        k = seen.get(sec.name, 0) + 1
        seen[sec.name] = k
        out.append(sec if k == 1 else Section(f'{sec.name} ({k})', sec.kind, sec.main,
                                              sec.segments, sec.z_range, sec.thickness))
    return tuple(out)


def _ray_hit(profile: WallProfile, index: int) -> Optional[int]:
    """Index of the edge met by the material ray from the middle of a segment.

    :param profile: the profile.
    :param index: segment index.
    :returns: the edge index, or None.
    """
    seg = profile.segments[index]
    p = seg.point_at(0.5)
    d = -np.asarray(seg.normal)
    best, hit = math.inf, None
    n = len(profile.vertices)
    for j in range(n):
        if j == index:
            continue
        a, b = profile.vertices[j], profile.vertices[(j + 1) % n]
        e = b - a
        den = d[0] * e[1] - d[1] * e[0]
        if abs(den) < 1e-15:
            continue
        ap = a - p
        t = (ap[0] * e[1] - ap[1] * e[0]) / den
        s = (ap[0] * d[1] - ap[1] * d[0]) / den
        if t > 1e-9 and -1e-12 <= s <= 1.0 + 1e-12 and t < best:
            best, hit = t, j
    return hit


def name_sections(profile: WallProfile, sections: Tuple[Section, ...],
                  names: Dict[Tuple[float, float], str]) -> Tuple[Section, ...]:
    """Give sections the names of a section list.

    Each ``(z, r)`` key names the section whose main segment passes nearest to that point
    (the middle of the outer wall of a listed section, a point on a flange rim).

    :param profile: the profile.
    :param sections: the automatic sections.
    :param names: ``{(z, r): name}``.
    :returns: the renamed sections (names made unique).
    """
    renamed = {id(s): s.name for s in sections}
    for (z, r), name in names.items():
        best, pick = math.inf, None
        for sec in sections:
            seg = profile.segments[sec.main]
            a, b = np.asarray(seg.start), np.asarray(seg.end)
            e = b - a
            t = float(np.clip(np.dot(np.array([r, z]) - a, e) / np.dot(e, e), 0.0, 1.0))
            dist = float(np.hypot(*(a + t * e - np.array([r, z]))))
            if dist < best:
                best, pick = dist, sec
        if pick is not None:
            renamed[id(pick)] = name
    return _unique_names(tuple(Section(renamed[id(s)], s.kind, s.main, s.segments, s.z_range,
                                       s.thickness) for s in sections))


def cone_profile(bottom_radius: float, height: float, cone_angle: float,
                 wall_thickness: float) -> WallProfile:
    """Wall section of the paper's truncated cone (outer cone, inner cone, two end faces).

    :param bottom_radius: outer radius at z = 0, m.
    :param height: H, m.
    :param cone_angle: signed half-angle, rad (``|beta| < pi/2``).
    :param wall_thickness: normal to the wall, m.
    :returns: the profile (4 segments, sections ``section 1``, end faces).
    :raises CasingError: if the wall leaves no bore.
    """
    tb = math.tan(cone_angle)
    off = wall_thickness / math.cos(cone_angle)
    r_top = bottom_radius + height * tb
    return WallProfile.from_polygon(
        [(bottom_radius - off, 0.0), (bottom_radius, 0.0), (r_top, height),
         (r_top - off, height)], what='cone profile')
