"""``casescan-plan``: plan a scan from the command line, without a ROS graph.

Plans one casing (a named one, a mesh of the real part, or a section list) for a cell (a cell
file, default the default cell) with a registered planning method, writes the robot program
(RAPID ``.mod``), the poses (``.csv``) and the plan (``.json``), and prints the plan's
summary. Only the planner's core is imported (never rclpy or a message package), so it runs
where ROS 2 is not installed::

    casescan-plan --casing paper --method model --out /tmp/plan
    casescan-plan --mesh part.stl --cell cell.yaml --surfaces both --out /tmp/plan
    casescan-plan --sections casing.yaml --method optimized --option iterations=2

Exit status 0 on success, 2 on bad arguments or input files, 1 when the casing cannot be
planned (the message says why).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any, Dict, List, Optional, Sequence

import yaml

from casescan_planner.core.casing import casing_summary, load_mesh_casing, paper_casing
from casescan_planner.core.cell import cell_or_default
from casescan_planner.core.export import write_plan
from casescan_planner.core.kinds import SURFACE_CHOICES
from casescan_planner.core.methods import get_method, make_cell_check, method_names
from casescan_planner.core.methods import method_options
from casescan_planner.core.plan import PlanOptions, plan_scan
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.core.sections import ProfileCasing
from casescan_planner.core.testparts import DEFINITIONS
from casescan_planner.errors import PlannerError

#: Output formats and their file extensions.
FORMATS = {'mod': '.mod', 'csv': '.csv', 'json': '.json'}


def named_casings() -> Dict[str, str]:
    """Names ``--casing`` accepts, with a one-line description each."""
    names = {'paper': "the paper's casing (Fig. 6-7) with its 40 milled features",
             'paper-plain': "the paper's casing without features"}
    for key, definition in DEFINITIONS.items():
        names[key] = f"generated test part: {definition['name']} (section list)"
    return names


def named_casing(name: str) -> Any:
    """Return the casing of a name of :func:`named_casings`.

    :raises PlannerError: on an unknown name (the message lists the known ones).
    """
    if name == 'paper':
        return paper_casing(True)
    if name == 'paper-plain':
        return paper_casing(False)
    if name in DEFINITIONS:
        return ProfileCasing.from_definition(DEFINITIONS[name], path=name)
    raise PlannerError(f'unknown casing {name!r}; named casings: {sorted(named_casings())} '
                       '(or give --mesh FILE or --sections FILE)')


def _option_value(text: str) -> Any:
    """Read a ``--option`` value as YAML (numbers, true/false, [lists]); plain text otherwise."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_options(items: Sequence[str]) -> Dict[str, Any]:
    """``NAME=VALUE`` items of ``--option`` as a mapping.

    :raises PlannerError: on an item without ``=``.
    """
    out: Dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition('=')
        if not sep or not name.strip():
            raise PlannerError(f'--option {item!r}: write NAME=VALUE (e.g. iterations=2)')
        out[name.strip()] = _option_value(value.strip())
    return out


def build_parser() -> argparse.ArgumentParser:
    """Return the command-line parser (every option with its help)."""
    methods = method_names()
    parser = argparse.ArgumentParser(
        prog='casescan-plan',
        description='Plan the laser scan of a casing without a ROS graph: write the RAPID '
                    'module, the poses (CSV) and the plan (JSON), print the summary.',
        epilog='Named casings: ' + '; '.join(f'{k}: {v}' for k, v in named_casings().items())
               + '. Units: SI (m, rad, s). Exit status: 0 planned, 1 not plannable, 2 bad '
               'arguments or input.')
    src = parser.add_argument_group('casing (one of)')
    what = src.add_mutually_exclusive_group()
    what.add_argument('--casing', metavar='NAME',
                      help='a named casing (see below): ' + ', '.join(named_casings()))
    what.add_argument('--mesh', metavar='FILE',
                      help='mesh of the real part (STL, OBJ or PLY, m or mm, any placement): '
                           'its axis and wall profile are fitted')
    what.add_argument('--sections', metavar='FILE',
                      help='section list (YAML: wall thickness, sections, flanges; '
                           'docs/planning.md)')
    parser.add_argument('--cell', metavar='FILE', default='',
                        help='cell file (YAML, docs/cells.md); default: the default cell. '
                             'The RAPID module uses its tool, work object and signal names')
    parser.add_argument('--method', default='model', choices=methods,
                        help='planning method (a registered plug-in; default %(default)s)')
    parser.add_argument('--option', metavar='NAME=VALUE', action='append', default=[],
                        help="an option of the method (repeatable), e.g. iterations=2; "
                             'values are YAML (numbers, true/false, [a, b]); see '
                             '--list-options')
    parser.add_argument('--surfaces', default='outer', choices=list(SURFACE_CHOICES),
                        help='walls to scan (default %(default)s)')
    defaults = PlanOptions()
    parser.add_argument('--speed', type=float, default=defaults.speed,
                        help='scanning speed v along the path, m/s (default %(default)s)')
    parser.add_argument('--adjust-time', type=float, default=defaults.adjust_time,
                        help='posture adjustment time t per posture, s (default %(default)s)')
    parser.add_argument('--deflection-angles', metavar='G[,G...]', default='',
                        help='ring deflection angles gamma, rad, comma-separated (default: '
                             "the method's own)")
    parser.add_argument('--no-overlap-compensation', action='store_true',
                        help='do not compensate the repeated area of adjacent rings '
                             '(paper Eq. 16-17)')
    parser.add_argument('--out', metavar='DIR', default='.',
                        help='output folder, created if missing (default: the current one)')
    parser.add_argument('--name', default='scan_plan',
                        help='file name stem of the outputs (default %(default)s)')
    parser.add_argument('--formats', default='mod,csv,json',
                        help='outputs to write, comma-separated of mod, csv, json '
                             '(default %(default)s)')
    parser.add_argument('--json-summary', action='store_true',
                        help='print the summary as one JSON object instead of text')
    parser.add_argument('--list-options', action='store_true',
                        help="list the chosen method's options and exit")
    return parser


def _options_text(method_name: str) -> str:
    method = get_method(method_name)
    specs = method.options_type.specs()
    if not specs:
        return f'method {method_name!r} has no options'
    lines = [f'options of method {method_name!r} (--option NAME=VALUE):']
    for s in specs:
        rng = f' in [{s.range[0]:g}, {s.range[1]:g}]' if s.range else ''
        unit = f' {s.unit}' if s.unit else ''
        lines.append(f'  {s.name} ({s.type}{rng}{unit}, default {s.default!r}): '
                     f'{s.description}')
    return '\n'.join(lines)


def _casing(args: argparse.Namespace) -> Any:
    if args.casing:
        return named_casing(args.casing)
    if args.mesh:
        if not os.path.isfile(args.mesh):
            raise PlannerError(f'--mesh {args.mesh}: no such file')
        return load_mesh_casing(args.mesh)
    if not os.path.isfile(args.sections):
        raise PlannerError(f'--sections {args.sections}: no such file')
    return ProfileCasing.from_yaml(args.sections)


def _plan_options(args: argparse.Namespace) -> PlanOptions:
    angles: tuple = ()
    if args.deflection_angles.strip():
        try:
            angles = tuple(float(g) for g in args.deflection_angles.split(','))
        except ValueError:
            raise PlannerError(f'--deflection-angles {args.deflection_angles!r}: write '
                               'numbers in rad separated by commas') from None
    options = PlanOptions(method=args.method, surfaces=args.surfaces, speed=args.speed,
                          adjust_time=args.adjust_time, deflection_angles=angles,
                          compensate_overlap=not args.no_overlap_compensation)
    options.validate()
    return options


def _formats(text: str) -> List[str]:
    names = [f.strip() for f in text.split(',') if f.strip()]
    bad = [f for f in names if f not in FORMATS]
    if bad or not names:
        raise PlannerError(f'--formats {text!r}: choose from {", ".join(FORMATS)}')
    return names


def casing_text(casing: Any) -> str:
    """One line on the casing planned for (a section list: its name, sections and cone)."""
    if isinstance(casing, ProfileCasing):
        names = ', '.join(str(s.name) for s in casing.sections)
        return (f'{casing.name} (section list: {names}); planned on its single-cone view: '
                f'{casing_summary(casing.cone)}')
    return casing_summary(casing)


def summary_dict(plan: Any, casing: Any, cell: Any, files: Dict[str, str]) -> Dict[str, Any]:
    """Return the printed summary as a JSON-ready mapping."""
    ident = cell.identity
    return {'summary': plan.summary(), 'casing': casing_text(casing),
            'method': plan.method, 'rings': len(plan.rings),
            'poses': int(len(plan.positions)), 'postures': plan.posture_count,
            'scan_length_m': plan.scan_length, 'rise_length_m': plan.rise_length,
            'path_length_m': plan.path_length, 'estimated_duration_s': plan.estimated_duration,
            'cell': {'name': ident.name, 'sha256': ident.sha256,
                     'file': getattr(cell, 'source', '') or ''},
            'plan_cell': None if plan.cell is None else plan.cell.name,
            'files': files}


class UsageError(PlannerError):
    """Bad arguments or input files (exit status 2)."""


def run(args: argparse.Namespace) -> Dict[str, Any]:
    """Plan and write the files for parsed arguments; return the summary.

    :returns: see :func:`summary_dict`.
    :raises UsageError: on bad input (casing, cell, method option, plan option, format,
        output folder).
    :raises PlannerError: when the casing cannot be planned (the message says why).
    """
    try:
        formats = _formats(args.formats)
        method = get_method(args.method)
        mopts = method_options(method, parse_options(args.option))
        casing = _casing(args)
        cell = cell_or_default(args.cell)
        options = _plan_options(args)
        os.makedirs(args.out, exist_ok=True)
    except (PlannerError, OSError) as exc:
        raise UsageError(str(exc)) from exc
    check = make_cell_check(casing, cell) if method.needs_cell else None
    try:
        plan = plan_scan(casing, ScannerModel(), options, mopts, check)
    finally:
        if check is not None:
            check.close()
    files = {}
    try:
        for fmt in formats:
            path = os.path.join(args.out, args.name + FORMATS[fmt])
            files[fmt] = write_plan(plan, path, cell=cell)
    except PlannerError as exc:
        raise UsageError(str(exc)) from exc
    return summary_dict(plan, casing, cell, files)


def _text(summary: Dict[str, Any]) -> str:
    lines = [f"plan: {summary['summary']}", f"casing: {summary['casing']}",
             f"cell: {summary['cell']['name']} ({summary['cell']['sha256'][:12]})",
             f"time (Eq. 18): {summary['estimated_duration_s']:.1f} s, path "
             f"{summary['path_length_m']:.3f} m, {summary['poses']} poses"]
    lines += [f'wrote {path}' for path in summary['files'].values()]
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of ``casescan-plan``; returns the exit status (0, 1 or 2)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.list_options:
            print(_options_text(args.method))
            return 0
        if not (args.casing or args.mesh or args.sections):
            parser.error('give the casing: --casing NAME, --mesh FILE or --sections FILE')
        summary = run(args)
    except UsageError as exc:
        print(f'casescan-plan: error: {exc}', file=sys.stderr)
        return 2
    except PlannerError as exc:
        print(f'casescan-plan: cannot plan: {exc}', file=sys.stderr)
        return 1
    if args.json_summary:
        print(json.dumps(summary, indent=1, default=float))
    else:
        print(_text(summary))
    return 0


if __name__ == '__main__':
    sys.exit(main())
