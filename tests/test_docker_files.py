"""Checks of docker/: the image can install every dependency and runs real executables."""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros2_ws' / 'src'
DOCKERFILE = (ROOT / 'docker' / 'Dockerfile').read_text()
COMPOSE = yaml.safe_load((ROOT / 'docker' / 'compose.yaml').read_text())
# rosdep keys of ROS 2 Jazzy / Ubuntu noble that the packages use (ros:jazzy has rosdep).
ROS_KEYS = {'rclpy', 'launch', 'launch_ros', 'ros2bag', 'rosbag2_storage_mcap', 'std_msgs',
            'std_srvs', 'geometry_msgs', 'sensor_msgs', 'rosgraph_msgs', 'visualization_msgs',
            'builtin_interfaces', 'action_msgs', 'rosidl_default_generators',
            'rosidl_default_runtime', 'ament_cmake', 'ament_python', 'ament_lint_auto',
            'ament_lint_common', 'ament_flake8', 'ament_pep257', 'ament_copyright',
            'ament_index_python', 'rcl_interfaces', 'tf2_ros', 'urdf', 'xacro',
            'robot_state_publisher', 'rosidl_interface_packages', 'tf2_msgs'}
APT_KEYS = {'python3-numpy', 'python3-scipy', 'python3-matplotlib', 'python3-yaml',
            'python3-pytest', 'python3-lxml', 'python3-pymodbus', 'python3-pil'}


def manifests():
    return sorted(SRC.glob('*/package.xml'))


def test_every_dependency_resolves_to_something_the_image_installs():
    workspace = {ET.parse(m).getroot().findtext('name') for m in manifests()}
    skipped = set(re.search(r'--skip-keys "([^"]+)"', DOCKERFILE).group(1).split())
    pip = set(re.search(r'pip3 install [^\n]*--no-cache-dir ([^\n\\]+)', DOCKERFILE)
              .group(1).split())
    unknown = []
    for manifest in manifests():
        for dep in ET.parse(manifest).getroot():
            if not dep.tag.endswith('depend'):
                continue
            key = dep.text.strip()
            if key in workspace or key in ROS_KEYS or key in APT_KEYS:
                continue
            if key in skipped and key.removeprefix('python3-').removesuffix('-pip') in pip:
                continue
            unknown.append(f'{manifest.parent.name}: {key}')
    assert unknown == [], 'dependencies the image cannot install: ' + ', '.join(unknown)


def test_dockerfile_builds_from_jazzy_with_rosdep_colcon_and_entrypoint():
    assert re.search(r'^FROM ros:jazzy', DOCKERFILE, re.M)
    assert 'rosdep install --from-paths src' in DOCKERFILE
    assert 'colcon build' in DOCKERFILE
    assert 'ENTRYPOINT ["/entrypoint.sh"]' in DOCKERFILE
    entry = (ROOT / 'docker' / 'entrypoint.sh').read_text()
    assert 'source /opt/ros/jazzy/setup.bash' in entry and 'install/setup.bash' in entry
    for src in re.findall(r'^COPY (\S+)', DOCKERFILE, re.M):
        assert (ROOT / src).exists(), src


def test_compose_runs_real_executables_config_and_bag_record():
    entry_points = {}
    for setup in SRC.glob('*/setup.py'):
        text = setup.read_text()
        entry_points[setup.parent.name] = set(re.findall(r"'([\w-]+) = ", text))
    services = COMPOSE['services']
    for name, svc in services.items():
        cmd = svc['command']
        assert cmd[0] == 'ros2' and cmd[1] == 'run', name
        assert cmd[3] in entry_points[cmd[2]], (name, cmd[2], cmd[3])
        if '--params-file' in cmd:
            cfg = cmd[cmd.index('--params-file') + 1]
            assert (SRC / 'casescan_bringup' / 'config' / Path(cfg).name).exists(), cfg
    assert {svc['command'][3] for svc in services.values()} == {
        'planner_node', 'scanner_sim_node', 'io_node', 'recorder'}


def test_compose_has_one_time_base():
    """The simulator publishes /clock (time_scale 0 in its params file): the others follow."""
    for name, svc in COMPOSE['services'].items():
        cmd = svc['command']
        follows = 'use_sim_time:=true' in cmd
        assert follows == (cmd[3] != 'scanner_sim_node'), name
