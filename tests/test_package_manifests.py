"""The workspace's package manifests are valid for colcon, rosdep and ``ros2 run``.

The rosdep keys below were checked against ros/rosdistro (rosdep/python.yaml and
jazzy/distribution.yaml, Ubuntu noble). embreex and rosbags have no rosdep key; they come
from pip (requirements/lock.txt) and are named in a comment instead.
"""
import configparser
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src'
PACKAGES = sorted(p.parent for p in SRC.glob('*/package.xml'))
PYTHON_PACKAGES = [p for p in PACKAGES if (p / 'setup.py').exists()]

JAZZY_ROS_PACKAGES = {
    'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'visualization_msgs', 'std_srvs',
    'rosgraph_msgs', 'builtin_interfaces', 'rosidl_default_generators',
    'rosidl_default_runtime', 'launch', 'launch_ros', 'ros2bag', 'rosbag2_storage_mcap',
    'ament_flake8', 'ament_pep257', 'ament_cmake', 'ament_index_python',
}
ROSDEP_SYSTEM_KEYS = {
    'python3-numpy', 'python3-scipy', 'python3-trimesh-pip', 'python3-pybullet-pip',
    'python3-matplotlib', 'python3-yaml', 'python3-pymodbus', 'python3-pytest',
    'python3-psutil',
}
DEPEND_TAGS = ('depend', 'build_depend', 'exec_depend', 'test_depend', 'buildtool_depend',
               'build_export_depend')
EMAIL = re.compile(r'^[A-Za-z0-9._%+-]+@[A-Za-z0-9.-]+\.[A-Za-z]{2,}$')


def test_all_packages_present() -> None:
    """SPEC 3's packages plus the bringup package and the shared plumbing."""
    assert {p.name for p in PACKAGES} == {
        'casescan_msgs', 'casescan_planner', 'casescan_scanner_sim', 'casescan_io',
        'casescan_bringup', 'casescan_common'}


@pytest.mark.parametrize('pkg', PACKAGES, ids=[p.name for p in PACKAGES])
def test_manifest(pkg: Path) -> None:
    """Format 3, name = folder, valid maintainer e-mails, every dependency resolvable."""
    root = ET.parse(pkg / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.findtext('name') == pkg.name
    for maintainer in root.findall('maintainer'):
        assert EMAIL.match(maintainer.get('email', '')), maintainer.get('email')
    workspace = {p.name for p in PACKAGES}
    for tag in DEPEND_TAGS:
        for dep in root.findall(tag):
            key = dep.text.strip()
            assert key in workspace | JAZZY_ROS_PACKAGES | ROSDEP_SYSTEM_KEYS, (
                f'{pkg.name}: <{tag}>{key}</{tag}> is no workspace package, Jazzy package '
                'or known rosdep key')
    build_type = root.find('export/build_type').text
    assert build_type == ('ament_python' if (pkg / 'setup.py').exists() else 'ament_cmake')


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES, ids=[p.name for p in PYTHON_PACKAGES])
def test_python_package_layout(pkg: Path) -> None:
    """setup.cfg puts scripts in lib/<package> (for ros2 run); resource marker; core; tests."""
    cfg = configparser.ConfigParser()
    cfg.read(pkg / 'setup.cfg')
    assert cfg['develop']['script_dir'] == f'$base/lib/{pkg.name}'
    assert cfg['install']['install_scripts'] == f'$base/lib/{pkg.name}'
    assert (pkg / 'resource' / pkg.name).is_file()
    assert (pkg / pkg.name / '__init__.py').is_file()
    assert (pkg / pkg.name / 'core' / '__init__.py').is_file()
    assert any((pkg / 'test').glob('test_*.py')), f'{pkg.name} has no tests'


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES, ids=[p.name for p in PYTHON_PACKAGES])
def test_core_is_ros_free(pkg: Path) -> None:
    """No module under <package>/core imports rclpy or message packages."""
    pattern = re.compile(r'^\s*(from|import)\s+(rclpy|\w+_msgs|\w+_srvs|rosidl\w*|ament\w*)\b',
                         re.M)
    for path in (pkg / pkg.name / 'core').rglob('*.py'):
        match = pattern.search(path.read_text())
        assert match is None, f'{path} imports {match.group(2)}'
