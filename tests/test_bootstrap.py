"""The bootstrap's failure handling: a missing or broken venv is rebuilt or reported.

Checks run ``tools/bootstrap.sh --check`` (report only) against venvs made broken on purpose in
a temporary folder; one test rebuilds a broken venv for real (``--venv-only``).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BOOTSTRAP = ROOT / 'tools' / 'bootstrap.sh'


def _run(*args: str, env: dict[str, str] | None = None,
         timeout: float = 60) -> subprocess.CompletedProcess:
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run(['bash', str(BOOTSTRAP), *args], env=full_env, capture_output=True,
                          text=True, timeout=timeout)


def test_check_accepts_the_project_venv() -> None:
    """The venv that runs these tests is complete and current."""
    result = _run('--check')
    assert result.returncode == 0, result.stderr
    assert 'venv ok' in result.stderr


def test_missing_venv_reported(tmp_path: Path) -> None:
    """A venv that does not exist is reported as missing (exit 3)."""
    result = _run('--check', env={'CASESCAN_VENV': str(tmp_path / 'nope')})
    assert result.returncode == 3
    assert 'missing' in result.stderr


def test_half_installed_venv_reported(tmp_path: Path) -> None:
    """A venv whose install never finished (no stamp) is not used."""
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    result = _run('--check', env={'CASESCAN_VENV': str(venv)})
    assert result.returncode == 3
    assert 'incomplete' in result.stderr


def test_outdated_venv_reported(tmp_path: Path) -> None:
    """A venv built from another lock file is rebuilt."""
    venv = tmp_path / 'venv'
    subprocess.run([sys.executable, '-m', 'venv', '--without-pip', str(venv)], check=True)
    (venv / '.casescan-stamp').write_text('0000000000000000\n')
    result = _run('--check', env={'CASESCAN_VENV': str(venv)})
    assert result.returncode == 3
    assert 'outdated' in result.stderr


def test_broken_interpreter_reported(tmp_path: Path) -> None:
    """A venv whose interpreter does not run is reported as broken."""
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    (venv / 'bin' / 'python').write_text('not a program\n')
    result = _run('--check', env={'CASESCAN_VENV': str(venv)})
    assert result.returncode == 3
    assert 'broken' in result.stderr


def test_missing_python_explained() -> None:
    """No Python 3.11: a clear error with the command that fixes it."""
    result = _run('--check', env={'CASESCAN_PYTHON': 'python3.11-does-not-exist'})
    assert result.returncode == 1
    assert 'not found' in result.stderr and 'fix:' in result.stderr
    assert 'python3.11' in result.stderr


def test_missing_cmake_explained(tmp_path: Path) -> None:
    """No cmake on PATH: a clear error naming the package to install."""
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for directory in os.environ['PATH'].split(os.pathsep):
        if not os.path.isdir(directory):
            continue
        for name in os.listdir(directory):
            target = bin_dir / name
            if name != 'cmake' and not target.exists():
                target.symlink_to(os.path.join(directory, name))
    result = _run('--check', env={'PATH': str(bin_dir)})
    assert result.returncode == 1
    assert 'cmake not found' in result.stderr and 'apt-get install cmake' in result.stderr


@pytest.mark.slow
def test_broken_venv_is_rebuilt(tmp_path: Path) -> None:
    """A broken venv is removed and built again from the lock file, then passes the check."""
    venv = tmp_path / 'venv'
    (venv / 'bin').mkdir(parents=True)
    (venv / 'bin' / 'python').write_text('not a program\n')
    (venv / 'leftover.txt').write_text('from a failed install\n')
    env = {'CASESCAN_VENV': str(venv)}
    result = _run('--venv-only', env=env, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    assert 'broken' in result.stderr
    assert not (venv / 'leftover.txt').exists()
    assert _run('--check', env=env).returncode == 0
    shutil.rmtree(venv)


# ------------------------------------------------------------ fallback interface packages
def _colcon_paths(ament_prefix_path: str) -> list[str]:
    result = _run('--colcon-paths', env={'CASESCAN_USE_SYSTEM_ROS': '0',
                                         'AMENT_PREFIX_PATH': ament_prefix_path})
    assert result.returncode == 0, result.stderr
    return result.stdout.split()


def test_tf2_msgs_fallback_built_when_the_underlay_lacks_it() -> None:
    """The wheels have no tf2_msgs: the build adds ros2_ws/fallback/tf2_msgs."""
    assert _colcon_paths('') == ['.', 'fallback/tf2_msgs']
    # this workspace's own install of the fallback is not an underlay
    own = ROOT / 'ros2_ws' / 'install' / 'tf2_msgs'
    assert _colcon_paths(str(own)) == ['.', 'fallback/tf2_msgs']


def test_tf2_msgs_fallback_skipped_when_the_underlay_has_it(tmp_path: Path) -> None:
    """A ROS 2 install with tf2_msgs (e.g. /opt/ros/jazzy): its package is used, not ours."""
    prefix = tmp_path / 'opt' / 'ros' / 'jazzy'
    (prefix / 'share' / 'tf2_msgs').mkdir(parents=True)
    (prefix / 'share' / 'tf2_msgs' / 'package.xml').write_text('<package/>\n')
    assert _colcon_paths(str(prefix)) == ['.']
    assert _colcon_paths(f'{tmp_path / "other"}:{prefix}') == ['.']


def test_plain_colcon_build_never_sees_the_fallback() -> None:
    """ros2_ws/fallback has a COLCON_IGNORE: `colcon build` in ros2_ws (a full ROS 2 user's
    command) does not overlay the system tf2_msgs; the bootstrap's explicit base path does."""
    colcon = shutil.which('colcon')
    if colcon is None:
        pytest.skip('colcon is not installed')
    ws = ROOT / 'ros2_ws'

    def names(*args: str) -> set[str]:
        out = subprocess.run([colcon, 'list', '--names-only', *args], cwd=ws,
                             capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        return set(out.stdout.split())

    assert 'tf2_msgs' not in names()
    assert 'casescan_msgs' in names()
    assert 'tf2_msgs' in names('--base-paths', '.', 'fallback/tf2_msgs')
