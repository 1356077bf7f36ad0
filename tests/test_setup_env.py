"""``source setup.sh`` gives a shell with the venv, ROS 2 and the workspace overlay."""
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _clean_shell(script: str) -> subprocess.CompletedProcess:
    env = {'PATH': '/usr/local/bin:/usr/bin:/bin', 'HOME': str(Path.home())}
    return subprocess.run(['bash', '-c', script], cwd='/', env=env, capture_output=True,
                          text=True, timeout=60)


def test_setup_sh_activates_everything() -> None:
    """From a bare environment, sourcing setup.sh makes the packages importable and runnable."""
    result = _clean_shell(
        f'source {ROOT}/setup.sh && python -c "import rclpy, casescan_msgs.msg, '
        'casescan_planner; print(\'IMPORT_OK\')" && echo "RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE"'
        ' && echo "AMENT=$AMENT_PREFIX_PATH" && command -v python')
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert 'IMPORT_OK' in out
    assert 'RANGE=LOCALHOST' in out
    ament = out.split('AMENT=')[1].splitlines()[0].split(':')
    assert any(p.endswith('ros2_ws/install/casescan_planner') for p in ament)
    assert str(ROOT / '.venv') in ament
    assert out.strip().splitlines()[-1].startswith(str(ROOT / '.venv'))


def test_setup_sh_is_idempotent() -> None:
    """Sourcing twice does not duplicate path entries."""
    result = _clean_shell(f'source {ROOT}/setup.sh && source {ROOT}/setup.sh && '
                          'echo "$PATH" && echo "$AMENT_PREFIX_PATH"')
    assert result.returncode == 0, result.stderr
    path, ament = result.stdout.strip().splitlines()[-2:]
    assert path.split(':').count(str(ROOT / '.venv' / 'bin')) == 1
    entries = ament.split(':')
    assert len(entries) == len(set(entries))


def test_casescan_commands_on_path() -> None:
    """After sourcing, casescan-report, casescan-session and casescan-plan run anywhere."""
    result = _clean_shell(f'source {ROOT}/setup.sh && casescan-report --help && '
                          'casescan-session --help && casescan-plan --help')
    assert result.returncode == 0, result.stderr
    assert 'usage: casescan-report' in result.stdout
    assert 'usage: casescan-plan' in result.stdout
    assert 'usage: session' in result.stdout
