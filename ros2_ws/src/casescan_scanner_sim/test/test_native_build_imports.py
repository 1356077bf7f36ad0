"""The bootstrap builds the native kernel with the simulator's source alone on the path."""
import os
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1]


def test_native_module_imports_without_the_other_packages():
    """``python -m casescan_scanner_sim.core.native`` runs before the overlay is sourced
    (tools/bootstrap.sh): its imports must not reach the planner or ROS packages."""
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(SRC)
    code = ('import sys, casescan_scanner_sim.core.native; '
            "print(sorted(m for m in sys.modules if m.startswith(('casescan_planner', "
            "'rclpy'))))")
    out = subprocess.run([sys.executable, '-c', code], env=env, cwd='/', capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == '[]', out.stdout
