"""Parametric multi-section casings from a list of sections (YAML), and the casing built on them.

Format (``casescan_bringup/config/casing_sections.yaml`` is a commented example)::

    name: flanged two-section casing     # required, the casing's name in plans and reports
    units: m                             # m (default) or mm: every length below
    wall_thickness: 0.005                # default wall thickness normal to the wall
    flip: false                          # true: turn the finished part upside down
    sections:                            # bottom to top, each starts where the last ended
      - name: cone                       # optional (default 'section <k>')
        kind: cone                       # cone or cylinder
        height: 0.30                     # axial length, > 0
        outer_radius: [0.40, 0.4529]     # outer radius at its bottom and top
        # or: outer_radius: 0.40 plus half_angle_deg: 10 (signed: < 0 narrows upward);
        # a later section may omit outer_radius and continue from the last top radius
        wall_thickness: 0.005            # optional, overrides the default
      - {name: cylinder, kind: cylinder, height: 0.25}
    flanges:                             # optional
      - name: bottom flange
        at: bottom                       # bottom, top, or the z of its lower face, m
        thickness: 0.012                 # axial, > 0
        outer_radius: 0.45               # outward flange (or inner_radius: inward flange)

Geometry: section ``k`` spans ``z`` from the sum of the heights below it; its outer wall is
the straight line between its two outer radii; its inner wall is that line offset by its
wall thickness normal to the wall. Where two sections meet with the same outer radius, the
inner walls meet at the intersection of their offset lines (so the wall is the given
thickness normal to either section); a change of outer radius between sections is a step
(radial faces on the outer and inner wall). A flange lies within one section and replaces
the wall's outer (inner) radius over its axial thickness by its own radius; it must stand
proud of the wall. Every error names the field (``sections[1].height``) and what is allowed.
"""
from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import trimesh
import yaml

from casescan_planner.core.casing import ConeCasing, ConeFit, mesh_spacing, single_cone_view
from casescan_planner.core.identity import CasingIdentity, hash_definition
from casescan_planner.core.profile import Section, WallProfile
from casescan_planner.errors import CasingError

TOP_KEYS = ('name', 'units', 'wall_thickness', 'flip', 'sections', 'flanges')
SECTION_KEYS = ('name', 'kind', 'height', 'outer_radius', 'half_angle_deg', 'wall_thickness')
FLANGE_KEYS = ('name', 'at', 'thickness', 'outer_radius', 'inner_radius')
UNITS = {'m': 1.0, 'mm': 0.001}
#: Largest section or flange count of a list.
MAX_ITEMS = 200


def _number(where: str, value: Any, *, positive: bool = True, scale: float = 1.0,
            limit: float = 20.0) -> float:
    """Validate one length or angle of a section list.

    :param where: field path for the message (``sections[0].height``).
    :param value: the YAML value.
    :param positive: require > 0.
    :param scale: unit factor to metres (1 for angles).
    :param limit: largest allowed magnitude after scaling.
    :returns: the value as float, scaled.
    :raises CasingError: naming the field.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise CasingError(f'{where} must be a number, got {value!r}')
    if not math.isfinite(float(value)):
        raise CasingError(f'{where} must be finite, got {value!r}')
    out = float(value) * scale
    if positive and out <= 0.0:
        raise CasingError(f'{where} must be > 0, got {value!r}')
    if abs(out) > limit:
        raise CasingError(f'{where} = {value!r} is beyond {limit:g} '
                          f'{"m (check units: m or mm)" if scale != 1.0 or limit == 20.0 else ""}'
                          .rstrip())
    return out


def _keys(where: str, item: Any, allowed: Tuple[str, ...]) -> Dict[str, Any]:
    """Check that an item is a mapping with known keys only.

    :param where: field path for the message.
    :param item: the YAML value.
    :param allowed: allowed keys.
    :returns: the mapping.
    :raises CasingError: on a non-mapping or an unknown key.
    """
    if not isinstance(item, dict):
        raise CasingError(f'{where} must be a mapping with keys {", ".join(allowed)}; got '
                          f'{type(item).__name__}')
    unknown = [k for k in item if k not in allowed]
    if unknown:
        raise CasingError(f'{where}: unknown key(s) {", ".join(map(str, unknown))}; allowed: '
                          f'{", ".join(allowed)}')
    return item


@dataclass(frozen=True)
class _Wall:
    """One validated wall section, SI units."""

    name: str
    kind: str
    z0: float
    z1: float
    r0: float
    r1: float
    thickness: float

    @property
    def slope(self) -> float:
        """``dr/dz`` of the outer line."""
        return (self.r1 - self.r0) / (self.z1 - self.z0)

    @property
    def offset(self) -> float:
        """Horizontal distance of the inner line inside the outer line, m."""
        return self.thickness * math.sqrt(1.0 + self.slope ** 2)

    def outer(self, z: float) -> float:
        """Outer radius at z."""
        return self.r0 + (z - self.z0) * self.slope

    def inner(self, z: float) -> float:
        """Inner radius at z (the offset line, extended)."""
        return self.outer(z) - self.offset


def validate_definition(raw: Any, *, where: str = 'casing') -> Dict[str, Any]:
    """Validate a section list and return it canonical: SI units, every default filled in.

    :param raw: the parsed YAML (a mapping).
    :param where: source for messages (file name).
    :returns: ``{'name', 'flip', 'sections': [...], 'flanges': [...]}``, lengths in m, each
        section with ``kind, height, outer_radius: [r0, r1], wall_thickness``, each flange
        with ``at_z, thickness`` and ``outer_radius`` or ``inner_radius``.
    :raises CasingError: naming the first bad field.
    """
    top = _keys(where, raw, TOP_KEYS)
    name = top.get('name')
    if not isinstance(name, str) or not name.strip():
        raise CasingError(f'{where}.name must be a non-empty string (the casing name in plans '
                          f'and reports), got {name!r}')
    units = top.get('units', 'm')
    if units not in UNITS:
        raise CasingError(f"{where}.units must be 'm' or 'mm', got {units!r}")
    s = UNITS[units]
    flip = top.get('flip', False)
    if not isinstance(flip, bool):
        raise CasingError(f'{where}.flip must be true or false, got {flip!r}')
    default_t = None
    if 'wall_thickness' in top:
        default_t = _number(f'{where}.wall_thickness', top['wall_thickness'], scale=s, limit=1.0)
    items = top.get('sections')
    if not isinstance(items, list) or not items:
        raise CasingError(f'{where}.sections must be a non-empty list of sections (bottom to '
                          f'top), got {items!r}')
    if len(items) > MAX_ITEMS:
        raise CasingError(f'{where}.sections has {len(items)} entries (> {MAX_ITEMS})')
    sections: List[Dict[str, Any]] = []
    z = 0.0
    r_prev: Optional[float] = None
    for k, item in enumerate(items):
        w = f'{where}.sections[{k}]'
        sec = _keys(w, item, SECTION_KEYS)
        kind = sec.get('kind')
        if kind not in ('cone', 'cylinder'):
            raise CasingError(f"{w}.kind must be 'cone' or 'cylinder', got {kind!r}")
        sname = sec.get('name', f'section {k + 1}')
        if not isinstance(sname, str) or not sname.strip():
            raise CasingError(f'{w}.name must be a non-empty string, got {sname!r}')
        h = _number(f'{w}.height', sec.get('height'), scale=s)
        rad = sec.get('outer_radius')
        angle = sec.get('half_angle_deg')
        if kind == 'cylinder' and angle is not None:
            raise CasingError(f'{w}.half_angle_deg is for cones; a cylinder has none')
        if isinstance(rad, list):
            if len(rad) != 2:
                raise CasingError(f'{w}.outer_radius must be [bottom, top], got {rad!r}')
            r0 = _number(f'{w}.outer_radius[0]', rad[0], scale=s)
            r1 = _number(f'{w}.outer_radius[1]', rad[1], scale=s)
            if angle is not None:
                raise CasingError(f'{w}: give outer_radius [bottom, top] or half_angle_deg, '
                                  'not both')
        else:
            if rad is None:
                if r_prev is None:
                    raise CasingError(f'{w}.outer_radius is required for the first section')
                r0 = r_prev
            else:
                r0 = _number(f'{w}.outer_radius', rad, scale=s)
            if kind == 'cylinder':
                r1 = r0
            else:
                if angle is None:
                    raise CasingError(f'{w}: a cone needs outer_radius [bottom, top] or '
                                      'half_angle_deg')
                a = _number(f'{w}.half_angle_deg', angle, positive=False, limit=80.0)
                if a == 0.0:
                    raise CasingError(f'{w}.half_angle_deg is 0: use kind: cylinder')
                r1 = r0 + h * math.tan(math.radians(a))
                if r1 <= 0.0:
                    raise CasingError(f'{w}: the cone narrows to r = {r1:.4f} m <= 0 over its '
                                      f'height {h} m')
        if kind == 'cylinder' and r1 != r0:
            raise CasingError(f'{w}: a cylinder has one outer_radius, got {rad!r}')
        if kind == 'cone' and r1 == r0:
            raise CasingError(f'{w}: the outer radius is the same at both ends: use kind: '
                              'cylinder')
        if 'wall_thickness' in sec:
            t = _number(f'{w}.wall_thickness', sec['wall_thickness'], scale=s, limit=1.0)
        elif default_t is not None:
            t = default_t
        else:
            raise CasingError(f'{w}.wall_thickness is missing and {where}.wall_thickness (the '
                              'default) is not given')
        sections.append({'name': sname, 'kind': kind, 'z': [z, z + h],
                         'outer_radius': [r0, r1], 'wall_thickness': t})
        z += h
        r_prev = r1
    flanges: List[Dict[str, Any]] = []
    raw_fl = top.get('flanges', [])
    if not isinstance(raw_fl, list):
        raise CasingError(f'{where}.flanges must be a list, got {raw_fl!r}')
    if len(raw_fl) > MAX_ITEMS:
        raise CasingError(f'{where}.flanges has {len(raw_fl)} entries (> {MAX_ITEMS})')
    for k, item in enumerate(raw_fl):
        w = f'{where}.flanges[{k}]'
        fl = _keys(w, item, FLANGE_KEYS)
        fname = fl.get('name', f'flange {k + 1}')
        if not isinstance(fname, str) or not fname.strip():
            raise CasingError(f'{w}.name must be a non-empty string, got {fname!r}')
        t = _number(f'{w}.thickness', fl.get('thickness'), scale=s)
        at = fl.get('at')
        if at == 'bottom':
            z0 = 0.0
        elif at == 'top':
            z0 = z - t
        elif isinstance(at, (int, float)) and not isinstance(at, bool):
            z0 = _number(f'{w}.at', at, positive=False, scale=s)
        else:
            raise CasingError(f"{w}.at must be 'bottom', 'top' or the z of the flange's lower "
                              f'face, got {at!r}')
        if z0 < -1e-12 or z0 + t > z + 1e-12:
            raise CasingError(f'{w}: z {z0:.4f}-{z0 + t:.4f} m lies outside the part '
                              f'(0-{z:.4f} m)')
        has_o, has_i = 'outer_radius' in fl, 'inner_radius' in fl
        if has_o == has_i:
            raise CasingError(f'{w}: give outer_radius (outward flange) or inner_radius '
                              '(inward flange), exactly one')
        key = 'outer_radius' if has_o else 'inner_radius'
        flanges.append({'name': fname, 'z': [max(z0, 0.0), min(z0 + t, z)],
                        key: _number(f'{w}.{key}', fl[key], scale=s)})
    return {'name': name.strip(), 'flip': flip, 'sections': sections, 'flanges': flanges}


def _walls(definition: Dict[str, Any]) -> List[_Wall]:
    """Wall sections of a validated definition."""
    return [_Wall(s['name'], s['kind'], s['z'][0], s['z'][1], s['outer_radius'][0],
                  s['outer_radius'][1], s['wall_thickness']) for s in definition['sections']]


def _inner_polyline(walls: List[_Wall], where: str) -> List[Tuple[float, float]]:
    """Inner wall bottom to top: offset lines, mitred where the outer wall bends.

    :param walls: wall sections.
    :param where: source for messages.
    :returns: ``[(r, z), ...]``.
    :raises CasingError: if a bend is too sharp for the wall thickness.
    """
    pts = [(walls[0].inner(walls[0].z0), walls[0].z0)]
    for k in range(len(walls) - 1):
        a, b = walls[k], walls[k + 1]
        zj = a.z1
        continuous = a.r1 == b.r0
        if continuous and a.slope != b.slope:
            # a.inner(z) = b.inner(z)
            ca = a.r0 - a.offset - a.z0 * a.slope
            cb = b.r0 - b.offset - b.z0 * b.slope
            zm = (cb - ca) / (a.slope - b.slope)
            if not a.z0 < zm < b.z1:
                raise CasingError(
                    f'{where}.sections[{k}]/[{k + 1}]: the inner walls of {a.name!r} and '
                    f'{b.name!r} meet at z = {zm:.4f} m, outside the two sections '
                    f'({a.z0:.4f}-{b.z1:.4f} m): the bend is too sharp for the wall thickness')
            pts.append((a.inner(zm), zm))
        else:
            pts.append((a.inner(zj), zj))
            pts.append((b.inner(zj), zj))
    last = walls[-1]
    pts.append((last.inner(last.z1), last.z1))
    return pts


def _insert_flange(line: List[Tuple[float, float]], z0: float, z1: float, radius: float,
                   outward: bool, where: str) -> List[Tuple[float, float]]:
    """Replace a polyline's radius over ``[z0, z1]`` by a flange radius.

    :param line: wall polyline bottom to top (z non-decreasing).
    :param z0: flange lower face, m.
    :param z1: flange upper face, m.
    :param radius: flange radius, m.
    :param outward: outer-wall flange (must exceed the wall) or inner (must be below it).
    :param where: field path for messages.
    :returns: the new polyline.
    :raises CasingError: if the flange crosses a bend or does not stand proud of the wall.
    """
    inside = [p for p in line if z0 < p[1] < z1]
    if inside:
        raise CasingError(f'{where}: z {z0:.4f}-{z1:.4f} m spans a bend or step of the wall '
                          f'at z = {inside[0][1]:.4f} m: a flange must lie within one section')
    r_lo, r_hi = _radius(line, z0, above=True), _radius(line, z1, above=False)
    wall_r = max(r_lo, r_hi) if outward else min(r_lo, r_hi)
    if outward and radius <= wall_r:
        raise CasingError(f'{where}.outer_radius {radius:.4f} m must be larger than the '
                          f"wall's outer radius ({wall_r:.4f} m) over z {z0:.4f}-{z1:.4f} m")
    if not outward and radius >= wall_r:
        raise CasingError(f'{where}.inner_radius {radius:.4f} m must be smaller than the '
                          f"wall's inner radius ({wall_r:.4f} m) over z {z0:.4f}-{z1:.4f} m")
    before = [p for p in line if p[1] <= z0]
    after = [p for p in line if p[1] >= z1]
    return before + [(r_lo, z0), (radius, z0), (radius, z1), (r_hi, z1)] + after


def _radius(line: List[Tuple[float, float]], z: float, above: bool) -> float:
    """Radius of a wall polyline at ``z`` on the piece just above (or below) ``z``.

    :param line: polyline bottom to top.
    :param z: height, m.
    :param above: take the piece above ``z`` (where the polyline jumps at ``z``).
    :returns: radius, m.
    """
    for (ra, za), (rb, zb) in zip(line[:-1], line[1:]):
        if zb > za and ((above and za <= z < zb) or (not above and za < z <= zb)):
            return ra + (z - za) * (rb - ra) / (zb - za)
    return line[0][0] if above else line[-1][0]


def profile_from_definition(definition: Dict[str, Any], *,
                            where: str = 'casing') -> WallProfile:
    """Build the wall section of a validated section list (see the module docstring).

    :param definition: output of :func:`validate_definition`.
    :param where: source for messages.
    :returns: the profile, sections named after the list.
    :raises CasingError: on geometry that does not close into one wall (no bore, crossing
        walls, a flange not proud of the wall, too sharp a bend).
    """
    walls = _walls(definition)
    outer: List[Tuple[float, float]] = [(walls[0].r0, walls[0].z0)]
    for k, wall in enumerate(walls):
        if k > 0 and wall.r0 != walls[k - 1].r1:
            outer.append((wall.r0, wall.z0))
        outer.append((wall.r1, wall.z1))
    inner = _inner_polyline(walls, where)
    names: Dict[Tuple[float, float], str] = {}
    flange_spans = []
    for k, fl in enumerate(definition['flanges']):
        z0, z1 = fl['z']
        w = f'{where}.flanges[{k}]'
        for other in flange_spans:
            if z0 < other[1] and other[0] < z1 and other[2] == ('outer_radius' in fl):
                raise CasingError(f'{w}: overlaps another flange on the same wall '
                                  f'(z {other[0]:.4f}-{other[1]:.4f} m)')
        flange_spans.append((z0, z1, 'outer_radius' in fl))
        if 'outer_radius' in fl:
            outer = _insert_flange(outer, z0, z1, fl['outer_radius'], True, w)
            names[(0.5 * (z0 + z1), fl['outer_radius'])] = fl['name']
        else:
            inner = _insert_flange(inner, z0, z1, fl['inner_radius'], False, w)
            names[(0.5 * (z0 + z1), fl['inner_radius'])] = fl['name']
    for wall in walls:
        # name the wall at the middle of its longest stretch not covered by an outer flange
        cuts = sorted([wall.z0, wall.z1] + [z for s in flange_spans if s[2] for z in s[:2]
                                            if wall.z0 < z < wall.z1])
        gaps = [(b - a, a, b) for a, b in zip(cuts[:-1], cuts[1:])
                if not any(s[2] and s[0] <= a and b <= s[1] for s in flange_spans)]
        if gaps:
            _, a, b = max(gaps)
            zm = 0.5 * (a + b)
            names[(zm, wall.outer(zm))] = wall.name
    poly = outer + inner[::-1]
    if definition['flip']:
        height = walls[-1].z1
        poly = [(r, height - z) for r, z in poly]
        names = {(height - z, r): n for (z, r), n in names.items()}
    return WallProfile.from_polygon(poly, names=names, what=f'{where} wall section')


def load_definition(path: str) -> Dict[str, Any]:
    """Read a section-list YAML file.

    :param path: the file.
    :returns: the parsed mapping (not yet validated).
    :raises CasingError: if the file is missing or not YAML.
    """
    if not isinstance(path, str) or not path:
        raise CasingError('section list path is empty')
    if not os.path.isfile(path):
        raise CasingError(f'section list file not found: {path}')
    try:
        with open(path, 'r', encoding='utf-8') as fh:
            data = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:
        raise CasingError(f'cannot read section list {path}: {type(exc).__name__}: '
                          f'{exc}') from exc
    if isinstance(data, dict) and set(data) == {'casing'} and isinstance(data['casing'], dict):
        data = data['casing']
    return data


@dataclass(frozen=True, eq=False)
class ProfileCasing:
    """A parametric axisymmetric casing: its wall section and the solid of revolution.

    :param profile: the wall section.
    :param identity: name and hash of the validated definition.
    :param definition: the validated definition (SI units), see :func:`validate_definition`.
    :param path: file it was read from ('' if built in memory).
    :param frame_id: frame of the geometry.
    """

    profile: WallProfile
    identity: CasingIdentity
    definition: Dict[str, Any]
    path: str = ''
    frame_id: str = 'workpiece'
    notes: Tuple[str, ...] = field(default_factory=tuple)

    @classmethod
    def from_definition(cls, raw: Any, *, path: str = '',
                        frame_id: str = 'workpiece') -> 'ProfileCasing':
        """Validate a section list (a parsed YAML mapping) and build the casing.

        :param raw: the mapping.
        :param path: source file for messages.
        :param frame_id: frame id.
        :returns: the casing.
        :raises CasingError: naming the bad field.
        """
        where = os.path.basename(path) if path else 'casing'
        definition = validate_definition(raw, where=where)
        profile = profile_from_definition(definition, where=where)
        ident = CasingIdentity(definition['name'], hash_definition(definition), 'section list')
        return cls(profile=profile, identity=ident, definition=definition, path=path,
                   frame_id=frame_id)

    @classmethod
    def from_yaml(cls, path: str, *, frame_id: str = 'workpiece') -> 'ProfileCasing':
        """Read a section-list YAML file (see the module docstring).

        :param path: the file.
        :param frame_id: frame id.
        :returns: the casing.
        :raises CasingError: on a missing file, bad YAML or a bad field.
        """
        return cls.from_definition(load_definition(path), path=path, frame_id=frame_id)

    @property
    def name(self) -> str:
        """Casing name, from the section list."""
        return self.identity.name

    @property
    def sections(self) -> Tuple[Section, ...]:
        """Sections of the wall (see :class:`~casescan_planner.core.profile.Section`)."""
        return self.profile.sections

    @property
    def height(self) -> float:
        """Axial height, m."""
        return self.profile.height

    @functools.cached_property
    def _cone_view(self) -> Tuple[ConeFit, Optional[ConeCasing], str]:
        """The single cone fitted to the profile (see :func:`single_cone_view`)."""
        return single_cone_view(self.profile, self.frame_id)

    @property
    def fit(self) -> ConeFit:
        """How well one cone fits the profile."""
        return self._cone_view[0]

    @property
    def cone(self) -> ConeCasing:
        """The single cone of the profile (what the single-cone planner plans).

        :raises CasingError: when no cone represents the part (it narrows upward, ...).
        """
        _, cone, reason = self._cone_view
        if cone is None:
            raise CasingError(f'casing {self.name!r}: {reason}')
        return cone

    def mesh(self, spacing: Optional[float] = None) -> trimesh.Trimesh:
        """Mesh of the solid of revolution (see :meth:`WallProfile.mesh`).

        :param spacing: target edge length, m, in
            :data:`~casescan_planner.core.casing.MESH_SPACING_RANGE`; None: the default.
        :returns: watertight mesh, workpiece frame, normals out of the material.
        :raises CasingError: on a spacing out of range.
        """
        return self.profile.mesh(mesh_spacing(spacing))

    def outer_radius(self, z: np.ndarray) -> np.ndarray:
        """Largest radius of the wall at ``z`` (flanges included), m."""
        return self.profile.outer_radius(z)

    def inner_radius(self, z: np.ndarray) -> np.ndarray:
        """Bore radius at ``z``, m."""
        return self.profile.inner_radius(z)
