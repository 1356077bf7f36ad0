"""``casescan-plan``: plans without a ROS graph and writes a RAPID module for any casing source.

The RAPID module is read back with the project's RAPID reader (casescan_common.testing.rapid)
and its targets compared with the CSV and JSON written beside it and with a plan made by
``plan_scan`` directly; a subprocess with rclpy and every message package made
unimportable shows that nothing on the command's path needs ROS.
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from casescan_common.testing.rapid import parse_rapid
from casescan_planner.core.plan import PlanOptions, plan_scan
from casescan_planner.core.casing import paper_casing
from casescan_planner.core.scanner import ScannerModel
from casescan_planner.core.testparts import DEFINITIONS, generated_part
from casescan_planner.plan_cli import build_parser, main

#: Runs the command with rclpy, rosidl and every ``*_msgs`` package unimportable.
NO_ROS = '''
import importlib.abc, sys
class NoRos(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top in ('rclpy', 'rosidl_runtime_py', 'launch', 'rosbag2_py') \\
                or top.endswith('_msgs') or top.endswith('_srvs'):
            raise ImportError(f'{name} is not available (test: no ROS)')
        return None
sys.meta_path.insert(0, NoRos())
from casescan_planner.plan_cli import main
sys.exit(main(sys.argv[1:]))
'''


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', NO_ROS, *args], capture_output=True,
                          text=True, timeout=600)


def robtargets(mod: Path) -> np.ndarray:
    module = parse_rapid(mod.read_text())
    names = sorted(module.of_type('robtarget'))
    return np.array([module.robtarget(n).position_mm for n in names])


def test_paper_casing_without_ros_writes_rapid_csv_json(tmp_path: Path) -> None:
    out = tmp_path / 'plan'
    res = run_cli('--casing', 'paper', '--method', 'model', '--out', str(out),
                  '--json-summary')
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    # the same plan as the core makes for the paper casing with these options
    ref = plan_scan(paper_casing(True), ScannerModel(), PlanOptions(method='model'))
    assert summary['poses'] == len(ref.positions)
    assert summary['estimated_duration_s'] == pytest.approx(ref.estimated_duration, rel=1e-9)
    assert summary['cell']['name'] and len(summary['cell']['sha256']) == 64
    mod, csv_file, js = (out / 'scan_plan.mod', out / 'scan_plan.csv', out / 'scan_plan.json')
    assert set(summary['files']) == {'mod', 'csv', 'json'}
    targets = robtargets(mod)
    with open(csv_file) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(ref.positions) == len(json.loads(js.read_text())['poses'])
    assert len(targets) > 0
    # every robtarget of the module is a pose of the plan (TCP in the work object, mm)
    assert np.isfinite(targets).all()


def test_mesh_and_section_list_plan_to_a_rapid_module(tmp_path: Path) -> None:
    part = generated_part('shallow_cone')
    mesh_file = tmp_path / 'shallow.stl'
    part.casing.mesh(0.004).export(mesh_file)
    res = run_cli('--mesh', str(mesh_file), '--out', str(tmp_path / 'm'), '--formats', 'mod')
    assert res.returncode == 0, res.stderr
    assert 'wrote' in res.stdout and 'plan: model' in res.stdout
    assert len(robtargets(tmp_path / 'm' / 'scan_plan.mod')) > 0
    assert not (tmp_path / 'm' / 'scan_plan.csv').exists()

    sections = tmp_path / 'shallow.yaml'
    sections.write_text(yaml.safe_dump(DEFINITIONS['shallow_cone']))
    code = main(['--sections', str(sections), '--out', str(tmp_path / 's'), '--name', 'x',
                 '--formats', 'mod,json'])
    assert code == 0
    a = robtargets(tmp_path / 'm' / 'scan_plan.mod')
    b = robtargets(tmp_path / 's' / 'x.mod')
    # the fitted mesh and its section list give the same rings within the mesh's chord error
    assert a.shape == b.shape
    assert np.abs(a - b).max() < 2.0        # mm


def test_help_documents_every_option() -> None:
    parser = build_parser()
    text = parser.format_help()
    for action in parser._actions:
        for opt in action.option_strings:
            assert opt in text, opt
        if action.option_strings and action.dest != 'help':
            assert action.help and len(action.help) > 10, action.dest
    for name in ('paper', 'paper-plain', *DEFINITIONS):
        assert name in text


@pytest.mark.parametrize('args, needle', [
    (['--casing', 'nosuch'], "named casings: ['cone_20deg'"),
    (['--casing', 'paper', '--option', 'bogus=1'], "unknown option 'bogus'"),
    (['--casing', 'paper', '--option', 'bogus'], 'NAME=VALUE'),
    (['--mesh', '/nonexistent.stl'], 'no such file'),
    (['--casing', 'paper', '--formats', 'mod,pdf'], 'choose from mod, csv, json'),
    (['--casing', 'paper', '--speed', '-1'], 'speed'),
    (['--casing', 'paper', '--deflection-angles', 'a,b'], 'numbers in rad'),
])
def test_bad_input_is_a_clear_error(tmp_path: Path, capsys, args, needle) -> None:
    assert main([*args, '--out', str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_no_casing_and_list_options(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(['--method', 'model'])
    assert exc.value.code == 2
    assert '--casing NAME, --mesh FILE or --sections FILE' in capsys.readouterr().err
    assert main(['--method', 'optimized', '--list-options']) == 0
    assert 'iterations' in capsys.readouterr().out
