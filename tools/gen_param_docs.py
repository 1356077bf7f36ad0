#!/usr/bin/env python3
"""Write the parameter reference pages ``docs/parameters/<executable>.md`` from the nodes' tables.

Every node declares its parameters from one table of
:class:`casescan_common.core.params.ParamSpec` (``PARAMETERS`` in the node module); this tool
renders each table, with the values the shipped params file in
``casescan_bringup/config/`` sets beside the defaults. No ROS graph is started.
``tests/test_docs.py`` fails when a page is not current.

Usage (after ``source setup.sh``)::

    python tools/gen_param_docs.py            # write the pages
    python tools/gen_param_docs.py --check    # exit 1 and name the stale pages
"""
from __future__ import annotations

import argparse
import importlib
import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from casescan_common.core.params import flatten_params_file, reference_page

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / 'docs' / 'parameters'
CONFIG = ROOT / 'ros2_ws' / 'src' / 'casescan_bringup' / 'config'
COMMAND = 'python tools/gen_param_docs.py'


@dataclass(frozen=True)
class NodePage:
    """One node's reference page.

    :ivar package: ROS package.
    :ivar executable: executable name (``ros2 run <package> <executable>``; the page name).
    :ivar node: node name.
    :ivar module: module with the ``PARAMETERS`` table (and ``declared_parameters()`` when
        the node declares more).
    :ivar params_file: the shipped params file in ``casescan_bringup/config/``, or ''.
    :ivar intro: what to know about the parameters beyond the table.
    """

    package: str
    executable: str
    node: str
    module: str
    params_file: str
    intro: str


VALIDATION = ('Every change is validated (the descriptor ranges and the node\'s set-parameters '
              'callback); a bad value is rejected with the reason and the last good value '
              'stays. Read-only parameters are set at start-up only (`-p name:=value` or a '
              'params file).')

PAGES = (
    NodePage('casescan_planner', 'planner_node', 'casescan_planner',
             'casescan_planner.planner_node', 'planner.yaml',
             'Every accepted parameter set is planned at once and the plan published '
             '(`scan_plan`, `scan_path`, `scan_path_markers`); a set that cannot be planned is '
             'rejected with the planner\'s message. `plan_scan` requests do not change these '
             'parameters. ' + VALIDATION),
    NodePage('casescan_scanner_sim', 'scanner_sim_node', 'casescan_scanner_sim',
             'casescan_scanner_sim.scanner_sim_node', 'scanner_sim.yaml',
             '`casing.*`, `cell.*`, `scanner.*` and `tracker.*` rebuild the simulated cell and '
             'cannot change while a goal runs; `points_qos_depth` applies at start-up. The '
             'cell parameters default to `casescan_scanner_sim.core.cell.default_cell()`. '
             + VALIDATION),
    NodePage('casescan_io', 'io_node', 'casescan_io', 'casescan_io.io_node', 'io.yaml',
             'The I/O module\'s signals, states, faults and Modbus map: [../io.md](../io.md). '
             'Invalid start-up parameters end the node with exit code 2. ' + VALIDATION),
    NodePage('casescan_bringup', 'recorder', 'casescan_recorder',
             'casescan_bringup.recorder_node', '',
             'The session runner starts it with `bag_path` and `flush_period`. A bag that '
             'cannot be created, or `topics` and `types` of different lengths, end it with '
             'exit code 1. ' + VALIDATION),
)


def render(page: NodePage) -> str:
    """Return the Markdown of one page."""
    module = importlib.import_module(page.module)
    # a node that also declares parameters of plug-ins (the planner's method options) lists
    # them all in declared_parameters()
    specs = module.declared_parameters() if hasattr(module, 'declared_parameters') \
        else module.PARAMETERS
    config = None
    if page.params_file:
        data = yaml.safe_load((CONFIG / page.params_file).read_text()) or {}
        config = flatten_params_file(data, page.node)
    title = f'`{page.executable}` parameters (package `{page.package}`, node `{page.node}`)'
    where = (f'Defaults are the node\'s; the column `{page.params_file}` shows what '
             f'`casescan_bringup/config/{page.params_file}` (used by the session runner and '
             'the launch file) sets.' if page.params_file else 'No params file ships for it.')
    return reference_page(title, page.intro + '\n\n' + where, specs, COMMAND, config,
                          page.params_file)


def pages() -> dict[Path, str]:
    """Return every page path -> its current content."""
    return {DOCS / f'{p.executable}.md': render(p) for p in PAGES}


def main(argv: list[str] | None = None) -> int:
    """Write the pages (or with ``--check`` say which are stale); return the exit code."""
    args = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    args.add_argument('--check', action='store_true', help='only check, write nothing')
    opts = args.parse_args(argv)
    stale = [path for path, text in pages().items()
             if not path.exists() or path.read_text() != text]
    if opts.check:
        for path in stale:
            print(f'stale: {path.relative_to(ROOT)} (run {COMMAND})')
        return 1 if stale else 0
    DOCS.mkdir(parents=True, exist_ok=True)
    for path, text in pages().items():
        if path in stale:
            path.write_text(text)
            print(f'wrote {path.relative_to(ROOT)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
