"""Session configuration: casings given by a mesh or section list alone (issue 14.3)."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from casescan_bringup.core.sessionconf import (MESH_CASING, casing_parameters, load_config)
from casescan_bringup.errors import SessionError

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'session.yaml'
SECTIONS = (Path(__file__).resolve().parents[2] / 'casescan_planner' / 'config'
            / 'casing_sections.yaml')


def _with_casing(tmp_path: Path, entry: dict) -> Path:
    config = yaml.safe_load(CONFIG.read_text())
    config['casings']['part'] = entry
    config['session']['casing'] = 'part'
    path = tmp_path / 'session.yaml'
    path.write_text(yaml.safe_dump(config))
    return path


def test_casing_mesh_option_needs_no_cone_numbers(tmp_path):
    mesh = tmp_path / 'part.stl'
    mesh.write_bytes(b'solid x\nendsolid x\n')          # validation only checks the file
    config = load_config(CONFIG, {'casing': 'paper'}, casing_mesh=mesh)
    assert config['session']['casing'] == MESH_CASING
    fields = casing_parameters(config)
    assert fields['mesh_file'] == str(mesh.resolve())
    assert fields['bottom_radius'] == fields['height'] == 0.0


def test_casing_entry_with_only_a_mesh_file(tmp_path):
    config = load_config(_with_casing(tmp_path, {'mesh_file': str(SECTIONS)}),
                         {'surfaces': 'all'})
    assert casing_parameters(config)['mesh_file'] == str(SECTIONS)
    assert config['session']['surfaces'] == 'all'


@pytest.mark.parametrize('entry, words', [
    ({'mesh_file': '/nonexistent/part.stl'}, 'casings.part.mesh_file .* is not a file'),
    ({'mesh_file': 3}, 'casings.part.mesh_file must be a file name'),
    ({'bottom_radius': 0.4, 'height': 0.3, 'cone_angle': 0.1},
     r'casings.part.wall_thickness must be a number.*or give only a mesh_file'),
    ('paper', 'casings.part must be a mapping'),
])
def test_bad_casing_entries_are_named(tmp_path, entry, words):
    with pytest.raises(SessionError, match=words):
        load_config(_with_casing(tmp_path, entry))


def test_missing_casing_mesh_is_refused(tmp_path):
    with pytest.raises(SessionError, match='mesh_file .* is not a file'):
        load_config(CONFIG, casing_mesh=tmp_path / 'missing.stl')
