"""Configuration of the session runner: ``config/session.yaml`` merged with command-line options.

ROS-free: plain YAML and validation. See ``config/session.yaml`` for the keys.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any, Optional

import yaml

from casescan_planner.core.kinds import PLAN_SURFACE_CHOICES
from casescan_planner.core.methods import method_names
from casescan_planner.core.scanner import paper_scanner

from ..errors import SessionError

NODE_KEYS = ('planner', 'io', 'sim')

#: Name of the casing entry that ``--casing-mesh FILE`` adds (:func:`load_config`).
MESH_CASING = 'mesh'

#: Numbers of a parametric casing entry (a cone); an entry with a ``mesh_file`` needs none.
CONE_KEYS = ('bottom_radius', 'height', 'cone_angle', 'wall_thickness')


def load_config(path: Path, overrides: Optional[dict[str, Any]] = None,
                casing_mesh: Optional[Path] = None) -> dict[str, Any]:
    """Read and validate the runner's YAML; apply ``overrides`` to its ``session`` section.

    :param path: the YAML file.
    :param overrides: session keys to replace (None values are ignored).
    :param casing_mesh: a mesh (STL/OBJ/PLY) or YAML section list: added as the casing
        entry :data:`MESH_CASING` with only its ``mesh_file`` and selected (the command
        line's ``--casing-mesh``; it wins over ``overrides['casing']``).
    :returns: the whole configuration with a validated ``session`` section.
    :raises SessionError: when the file is missing, not YAML, or a value is out of range.
    """
    try:
        config = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise SessionError(f'cannot read session config {path}: {exc}') from exc
    except yaml.YAMLError as exc:
        raise SessionError(f'session config {path} is not valid YAML: {exc}') from exc
    if not isinstance(config, dict) or not isinstance(config.get('session'), dict):
        raise SessionError(f'session config {path} needs a top-level "session" mapping')
    config = copy.deepcopy(config)
    session = config['session']
    for key, value in (overrides or {}).items():
        if value is not None:
            session[key] = value
    if casing_mesh is not None:
        casings = config.get('casings')
        config['casings'] = dict(casings) if isinstance(casings, dict) else {}
        config['casings'][MESH_CASING] = {'mesh_file': str(Path(casing_mesh).resolve())}
        session['casing'] = MESH_CASING
    validate(config)
    return config


def _number(session: dict, key: str, lo: float, hi: float) -> float:
    value = session.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or not lo <= value <= hi:
        raise SessionError(f'session.{key} must be a number in [{lo}, {hi}], got {value!r}')
    return float(value)


def validate(config: dict[str, Any]) -> None:
    """Check every session value the runner uses.

    :raises SessionError: naming the key, the value and what is allowed.
    """
    s = config['session']
    casings = config.get('casings') or {}
    if s.get('casing') not in casings:
        raise SessionError(f"casing must be one of {sorted(casings)}, got {s.get('casing')!r}")
    casing = casings[s['casing']]
    where = f'casings.{s["casing"]}'
    if not isinstance(casing, dict):
        raise SessionError(f'{where} must be a mapping (the cone numbers or a mesh_file), got '
                           f'{casing!r}')
    mesh = casing.get('mesh_file', '')
    if not isinstance(mesh, str):
        raise SessionError(f'{where}.mesh_file must be a file name, got {mesh!r}')
    if mesh and not Path(mesh).is_file():
        raise SessionError(f'{where}.mesh_file {mesh!r} is not a file: give the path of a mesh '
                           '(STL, OBJ or PLY, m or mm) or of a YAML section list')
    for key in CONE_KEYS:
        if mesh and key not in casing:
            continue                    # a mesh or section list needs no cone numbers
        v = casing.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SessionError(f'{where}.{key} must be a number, got {v!r} (or give only a '
                               'mesh_file)')
    if s.get('method') not in method_names():
        raise SessionError(f"method must be one of the registered planning methods "
                           f"{list(method_names())}, got {s.get('method')!r}")
    if s.get('surfaces') not in PLAN_SURFACE_CHOICES:
        raise SessionError(f"surfaces must be one of {PLAN_SURFACE_CHOICES}, got "
                           f"{s.get('surfaces')!r}")
    _number(s, 'point_rate', 1.0, paper_scanner().point_rate)
    _number(s, 'time_scale', 0.0, 1000.0)
    _number(s, 'start_index', 0, 2**32 - 1)
    if 'max_restarts' in s:
        _number(s, 'max_restarts', 0, 100)
    if 'fault_timeout' in s:
        _number(s, 'fault_timeout', 0.0, 86400.0)
    for key in ('startup_timeout', 'plan_timeout', 'stop_timeout', 'drain_timeout'):
        _number(s, key, 0.1, 86400.0)
    _number(s, 'speed', 1e-4, 2.0)
    _number(s, 'adjust_time', 0.0, 60.0)
    nodes = s.get('nodes') or {}
    missing = [k for k in NODE_KEYS if k not in nodes]
    if missing:
        raise SessionError(f'session.nodes lacks {missing}')
    for key in NODE_KEYS:
        for field in ('package', 'executable', 'name'):
            if not isinstance(nodes[key].get(field), str) or not nodes[key][field]:
                raise SessionError(f'session.nodes.{key}.{field} must be a non-empty string')
    cell_file = s.get('cell_file', '')
    if not isinstance(cell_file, str):
        raise SessionError(f'session.cell_file must be a path (a string), got {cell_file!r}')
    if cell_file:
        from casescan_planner.core.cell import load_cell
        from casescan_planner.errors import CellError
        try:
            load_cell(cell_file)
        except CellError as exc:
            raise SessionError(f'session.cell_file: {exc}') from exc
        s['cell_file'] = str(Path(cell_file).resolve())
    ns = s.get('namespace')
    if not isinstance(ns, str) or not ns.startswith('/'):
        raise SessionError(f'session.namespace must be an absolute name, got {ns!r}')


def casing_parameters(config: dict[str, Any]) -> dict[str, Any]:
    """Return the selected casing's CasingGeometry fields.

    A casing entry with a ``mesh_file`` and no cone numbers gives zeros for them: the planner
    builds the casing from the file alone.
    """
    c = config['casings'][config['session']['casing']]
    out: dict[str, Any] = {key: float(c.get(key, 0.0)) for key in CONE_KEYS}
    out['with_features'] = bool(c.get('with_features', False))
    out['mesh_file'] = str(c.get('mesh_file', ''))
    return out


def progress_line(fraction: float, ring: int, rings: int, pose: int, poses: int, points: int,
                  tracking: bool, width: int = 30) -> str:
    """One line of the text progress bar.

    :param fraction: progress 0..1 (clipped).
    :returns: e.g. ``[######....]  40.0 % ring 2/6 pose 120/300 points 1.2 M tracked``.
    """
    f = min(1.0, max(0.0, float(fraction))) if math.isfinite(fraction) else 0.0
    done = int(round(f * width))
    pts = f'{points / 1e6:.2f} M' if points >= 1e6 else f'{points / 1e3:.1f} k'
    return (f'[{"#" * done}{"." * (width - done)}] {100 * f:5.1f} % ring {ring}/{rings} '
            f'pose {pose}/{poses} points {pts} {"tracked" if tracking else "NOT TRACKED"}')
