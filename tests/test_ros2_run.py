"""What ``ros2 run <package> <executable>`` does, checked without the ros2 CLI.

``ros2 run`` looks the package up in the ament index (AMENT_PREFIX_PATH), then runs
``<prefix>/lib/<package>/<executable>``. Each executable of SPEC 4.1 must be found that way and
must start a node with the specified name, which stops cleanly on SIGINT and SIGTERM.
"""
import signal

import pytest
from ament_index_python.packages import get_package_prefix, get_packages_with_prefixes

from casescan_common.testing import executable_path

EXECUTABLES = [
    ('casescan_planner', 'planner_node', 'casescan_planner'),
    ('casescan_scanner_sim', 'scanner_sim_node', 'casescan_scanner_sim'),
    ('casescan_io', 'io_node', 'casescan_io'),
]
PACKAGES = ['casescan_msgs', 'casescan_planner', 'casescan_scanner_sim', 'casescan_io',
            'casescan_bringup', 'casescan_common']


def test_all_packages_in_ament_index() -> None:
    """Every workspace package is registered in the ament index of the overlay."""
    known = get_packages_with_prefixes()
    missing = [p for p in PACKAGES if p not in known]
    assert not missing, f'not in the ament index: {missing}'
    for package in PACKAGES:
        assert 'ros2_ws/install' in get_package_prefix(package)


@pytest.mark.parametrize('package,executable,node_name', EXECUTABLES)
def test_executable_in_lib_dir(package: str, executable: str, node_name: str) -> None:
    """``lib/<package>/<executable>`` exists and is executable (setup.cfg script dirs)."""
    path = executable_path(package, executable)
    assert path.parent.name == package and path.parent.parent.name == 'lib'


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT], ids=['SIGTERM', 'SIGINT'])
@pytest.mark.parametrize('package,executable,node_name', EXECUTABLES)
def test_executable_starts_named_node(launch_node, package: str, executable: str,
                                      node_name: str, sig: int) -> None:
    """The executable starts a node of the specified name; a signal stops it with exit 0."""
    proc = launch_node(package, executable, namespace='/casescan')
    proc.wait_for_node('/casescan/' + node_name, timeout=60.0)
    code = proc.stop(sig, timeout=20.0)
    out = proc.output()
    assert code == 0, f'exit code {code} on {signal.Signals(sig).name}:\n{out}'
    assert 'Traceback' not in out, out
