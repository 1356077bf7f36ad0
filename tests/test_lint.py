"""Lint of all Python code: flake8 (line length 99) and pydocstyle (pep257 convention)."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY_DIRS = ['ros2_ws/src', 'tests', 'bench', 'tools', 'conftest.py']
EXCLUDE = 'build,install,log,.venv,__pycache__'


def _existing(paths: list[str]) -> list[str]:
    return [p for p in paths if (ROOT / p).exists()]


def test_flake8_clean() -> None:
    """Every Python file passes flake8 with the project's settings."""
    result = subprocess.run(
        [sys.executable, '-m', 'flake8', '--max-line-length', '99', '--exclude', EXCLUDE]
        + _existing(PY_DIRS), cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, 'flake8 found problems:\n' + result.stdout + result.stderr


def test_pydocstyle_clean() -> None:
    """Package and tool code has pep257 docstrings (tests may skip docstrings on helpers)."""
    targets = [str(p) for p in (ROOT / 'ros2_ws/src').glob('*/*') if p.is_dir()
               and (p / '__init__.py').exists()]
    targets += _existing(['bench', 'conftest.py'])
    result = subprocess.run(
        [sys.executable, '-m', 'pydocstyle', '--convention=pep257',
         '--add-ignore=D105,D107', '--match-dir=^(?!(build|install|log|__pycache__)).*']
        + targets, cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, 'pydocstyle found problems:\n' + result.stdout + result.stderr
