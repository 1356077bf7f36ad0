"""Test casings: generated axisymmetric parts with known profiles, written to mesh files.

Each part is a section list (:mod:`casescan_planner.core.sections`), so its parameters are
the oracle for the mesh fit, and a placement in its file (a rigid transform and the file
units), so one part can stand off-centre and tilted in millimetres. Parts:

* ``flanged_two_section``: cone (R 0.40 m, 10 deg, 0.30 m) then cylinder (0.25 m), outward
  flanges at both ends (12 mm thick, R 0.45 and 0.50 m), 5 mm wall (issue 14).
* ``shallow_cone``: a 1.2 m diameter shallow cone, R 0.45 -> 0.60 m over 0.20 m, 4 mm wall.
* ``cone_20deg``: a 20 deg cone of 0.18-0.34 m outer radius, 4 mm wall.
* ``narrowing``: narrows upward (R 0.45 -> 0.35 m over 0.45 m), an outward flange at the
  bottom and an inward flange at the top, 5 mm wall.
* ``tilted``: ``flanged_two_section`` turned by roll 17, pitch -11, yaw 40 deg and moved to
  (0.31, -0.17, 0.42) m in its file, written in millimetres.

Command line: ``python -m casescan_planner.core.testparts OUT_DIR [--spacing M]
[--format stl|ply|obj] [PART ...]`` writes the meshes and one YAML section list per part.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import trimesh
import yaml

from casescan_planner.core.sections import ProfileCasing
from casescan_planner.core.transforms import matrix_from_rpy
from casescan_planner.errors import CasingError

_T20 = math.tan(math.radians(20.0))

DEFINITIONS: Dict[str, Dict[str, Any]] = {
    'flanged_two_section': {
        'name': 'flanged two-section casing',
        'wall_thickness': 0.005,
        'sections': [
            {'name': 'cone', 'kind': 'cone', 'height': 0.30, 'outer_radius': 0.40,
             'half_angle_deg': 10.0},
            {'name': 'cylinder', 'kind': 'cylinder', 'height': 0.25},
        ],
        'flanges': [
            {'name': 'bottom flange', 'at': 'bottom', 'thickness': 0.012, 'outer_radius': 0.45},
            {'name': 'top flange', 'at': 'top', 'thickness': 0.012, 'outer_radius': 0.50},
        ],
    },
    'shallow_cone': {
        'name': 'shallow cone 1.2 m',
        'wall_thickness': 0.004,
        'sections': [{'name': 'cone', 'kind': 'cone', 'height': 0.20,
                      'outer_radius': [0.45, 0.60]}],
    },
    'cone_20deg': {
        'name': '20 deg cone',
        'wall_thickness': 0.004,
        'sections': [{'name': 'cone', 'kind': 'cone', 'height': 0.16 / _T20,
                      'outer_radius': [0.18, 0.34]}],
    },
    'narrowing': {
        'name': 'cone narrowing upward',
        'wall_thickness': 0.005,
        'sections': [{'name': 'cone', 'kind': 'cone', 'height': 0.45,
                      'outer_radius': [0.45, 0.35]}],
        'flanges': [
            {'name': 'bottom flange', 'at': 'bottom', 'thickness': 0.015, 'outer_radius': 0.50},
            {'name': 'top inner flange', 'at': 'top', 'thickness': 0.010, 'inner_radius': 0.30},
        ],
    },
}

#: Placements in the file: (base part, roll pitch yaw deg, translation m, file units).
PLACEMENTS: Dict[str, Dict[str, Any]] = {
    'tilted': {'base': 'flanged_two_section', 'rpy_deg': (17.0, -11.0, 40.0),
               'translation': (0.31, -0.17, 0.42), 'units': 'mm'},
}

PART_NAMES = tuple(DEFINITIONS) + tuple(PLACEMENTS)


@dataclass(frozen=True, eq=False)
class GeneratedPart:
    """A generated test casing and where it lies in its file.

    :param key: part name (an entry of :data:`PART_NAMES`).
    :param casing: the design: section list, profile and solid (workpiece frame).
    :param placement: ``(4, 4)`` workpiece frame -> file frame, m (identity for most).
    :param units: file units, ``'m'`` or ``'mm'``.
    """

    key: str
    casing: ProfileCasing
    placement: np.ndarray
    units: str

    @property
    def axis(self) -> np.ndarray:
        """True axis direction in the file frame (unit)."""
        return self.placement[:3, 2].copy()

    @property
    def bottom_centre(self) -> np.ndarray:
        """True bottom centre in the file frame, m."""
        return self.placement[:3, 3].copy()

    def mesh(self, spacing: Optional[float] = None) -> trimesh.Trimesh:
        """Mesh in the file frame and file units.

        :param spacing: mesh spacing, m (see :meth:`WallProfile.mesh`).
        :returns: the mesh.
        """
        m = self.casing.mesh(spacing)
        m.apply_transform(self.placement)
        if self.units == 'mm':
            m.apply_scale(1000.0)
        return m


def generated_part(key: str) -> GeneratedPart:
    """Return a test part by name.

    :param key: one of :data:`PART_NAMES`.
    :returns: the part.
    :raises CasingError: on an unknown name (the message lists them).
    """
    if key in DEFINITIONS:
        return GeneratedPart(key, ProfileCasing.from_definition(DEFINITIONS[key]), np.eye(4), 'm')
    if key in PLACEMENTS:
        p = PLACEMENTS[key]
        T = np.eye(4)
        T[:3, :3] = matrix_from_rpy(*np.radians(p['rpy_deg']))
        T[:3, 3] = p['translation']
        base = ProfileCasing.from_definition(DEFINITIONS[p['base']])
        return GeneratedPart(key, base, T, p['units'])
    raise CasingError(f'unknown test part {key!r}; parts: {", ".join(PART_NAMES)}')


def write_test_parts(out_dir: str, keys: Optional[Sequence[str]] = None, *,
                     spacing: Optional[float] = None, fmt: str = 'stl') -> Dict[str, str]:
    """Write test parts as mesh files plus their section lists (``<part>.yaml``).

    :param out_dir: directory (created).
    :param keys: parts (default all).
    :param spacing: mesh spacing, m.
    :param fmt: ``'stl'``, ``'ply'`` or ``'obj'``.
    :returns: ``{part: mesh path}``.
    :raises CasingError: on an unknown part or format.
    """
    if fmt not in ('stl', 'ply', 'obj'):
        raise CasingError(f"format must be 'stl', 'ply' or 'obj', got {fmt!r}")
    os.makedirs(out_dir, exist_ok=True)
    out: Dict[str, str] = {}
    for key in keys or PART_NAMES:
        part = generated_part(key)
        path = os.path.join(out_dir, f'{key}.{fmt}')
        part.mesh(spacing).export(path)
        base = PLACEMENTS[key]['base'] if key in PLACEMENTS else key
        with open(os.path.join(out_dir, f'{key}.yaml'), 'w', encoding='utf-8') as fh:
            yaml.safe_dump(DEFINITIONS[base], fh, sort_keys=False)
        out[key] = path
    return out


def main(argv: Optional[List[str]] = None) -> int:
    """Command line entry (see the module docstring).

    :param argv: arguments (default ``sys.argv[1:]``).
    :returns: exit code.
    """
    ap = argparse.ArgumentParser(prog='python -m casescan_planner.core.testparts',
                                 description='Write casescan test casings as mesh files.')
    ap.add_argument('out_dir')
    ap.add_argument('parts', nargs='*', help=f'parts (default all): {", ".join(PART_NAMES)}')
    ap.add_argument('--spacing', type=float, default=None, help='mesh spacing, m (0.005)')
    ap.add_argument('--format', default='stl', choices=('stl', 'ply', 'obj'))
    args = ap.parse_args(argv)
    try:
        paths = write_test_parts(args.out_dir, args.parts or None, spacing=args.spacing,
                                 fmt=args.format)
    except CasingError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    for key, path in paths.items():
        print(f'{key}: {path}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
