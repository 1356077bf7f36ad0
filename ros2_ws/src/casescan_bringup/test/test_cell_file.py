"""The shipped cell files: the default one is current, every one loads (bringup config)."""
from pathlib import Path

import pytest

from casescan_planner.core import cell as cm

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def test_shipped_default_cell_file_is_current():
    """config/cell.yaml is default_cell() written out (regenerate it when this fails:
    python -m casescan_planner.core.cell --write-default config/cell.yaml)."""
    path = CONFIG / 'cell.yaml'
    assert path.read_text() == cm.default_cell_yaml()
    assert cm.load_cell(str(path)).identity == cm.default_cell().identity


@pytest.mark.parametrize('path', sorted(CONFIG.glob('cell*.yaml')), ids=lambda p: p.name)
def test_every_shipped_cell_file_loads(path):
    cell = cm.load_cell(str(path))
    assert cell.name and len(cell.identity.sha256) == 64
