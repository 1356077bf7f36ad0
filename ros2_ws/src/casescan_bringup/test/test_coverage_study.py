"""The coverage study runs the simulator as the demo session: settings from scanner_sim.yaml."""
from pathlib import Path

import pytest
import yaml

from casescan_bringup.coverage_study import DEMO_SIM_PARAMETERS, demo_sim_parameters
from casescan_bringup.errors import SessionError

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'scanner_sim.yaml'


def test_demo_parameters_are_the_config_files():
    params = demo_sim_parameters(CONFIG)
    section = yaml.safe_load(CONFIG.read_text())['/**/casescan_scanner_sim']['ros__parameters']
    assert sorted(params) == sorted(DEMO_SIM_PARAMETERS)
    assert params['casing.mesh_spacing'] == section['casing']['mesh_spacing']
    for name in DEMO_SIM_PARAMETERS:
        if '.' not in name:
            assert params[name] == section[name], name
    # the default is the installed (or source) config of casescan_bringup: the same values
    assert demo_sim_parameters() == params


def test_changed_and_missing_parameters(tmp_path):
    document = yaml.safe_load(CONFIG.read_text())
    section = document['/**/casescan_scanner_sim']['ros__parameters']
    section['point_rate'] = 123.0
    section['casing']['mesh_spacing'] = 0.02
    changed = tmp_path / 'sim.yaml'
    changed.write_text(yaml.safe_dump(document))
    params = demo_sim_parameters(changed)
    assert params['point_rate'] == 123.0 and params['casing.mesh_spacing'] == 0.02
    del section['collision_stride']
    changed.write_text(yaml.safe_dump(document))
    with pytest.raises(SessionError, match='collision_stride'):
        demo_sim_parameters(changed)
    (tmp_path / 'other.yaml').write_text('other_node:\n  ros__parameters: {a: 1}\n')
    with pytest.raises(SessionError, match='no casescan_scanner_sim'):
        demo_sim_parameters(tmp_path / 'other.yaml')
