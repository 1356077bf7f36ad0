"""The workspace's package manifests are valid for colcon, rosdep and ``ros2 run``.

The rosdep keys below were checked against ros/rosdistro (rosdep/python.yaml and
jazzy/distribution.yaml, Ubuntu noble). embreex and rosbags have no rosdep key; they come
from pip (requirements/lock.txt) and are named in a comment instead.
"""
import ast
import configparser
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src'
PACKAGES = sorted(p.parent for p in SRC.glob('*/package.xml'))
PYTHON_PACKAGES = [p for p in PACKAGES if (p / 'setup.py').exists()]

JAZZY_ROS_PACKAGES = {
    'rclpy', 'std_msgs', 'geometry_msgs', 'sensor_msgs', 'visualization_msgs', 'std_srvs',
    'rosgraph_msgs', 'builtin_interfaces', 'rcl_interfaces', 'rosidl_default_generators',
    'rosidl_default_runtime', 'launch', 'launch_ros', 'ros2bag', 'rosbag2_storage_mcap',
    'ament_flake8', 'ament_pep257', 'ament_cmake', 'ament_index_python', 'rcl_interfaces',
    # in Jazzy (geometry2); on the PyPI wheels built from ros2_ws/fallback/tf2_msgs
    'tf2_msgs',
}
ROSDEP_SYSTEM_KEYS = {
    'python3-numpy', 'python3-scipy', 'python3-trimesh-pip', 'python3-pybullet-pip',
    'python3-matplotlib', 'python3-yaml', 'python3-pymodbus', 'python3-pytest',
    'python3-psutil', 'python3-pil', 'python3-hypothesis',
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


# ----------------------------------------------------------------------------- imports
#: Import name -> the package.xml key that provides it (workspace packages map to themselves).
IMPORT_KEYS = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'trimesh': 'python3-trimesh-pip',
    'pybullet': 'python3-pybullet-pip', 'pybullet_utils': 'python3-pybullet-pip',
    'matplotlib': 'python3-matplotlib', 'yaml': 'python3-yaml', 'pymodbus': 'python3-pymodbus',
    'pytest': 'python3-pytest', 'psutil': 'python3-psutil', 'PIL': 'python3-pil',
    'hypothesis': 'python3-hypothesis',
    # contourpy comes with matplotlib (a dependency of it on PyPI and in Ubuntu's package)
    'contourpy': 'python3-matplotlib',
    **{name: name for name in JAZZY_ROS_PACKAGES},
}
#: Imports without a rosdep key: the pip distribution that provides them, which the
#: package.xml must name in a comment.
PIP_ONLY = {'embreex': 'embreex', 'rosbags': 'rosbags', 'lz4': 'rosbags',
            'backports': 'rosbags'}
#: Imports that break the rules until their fix lands: (package, file, import). Each must
#: still occur: delete it here once fixed. (Empty: the coverage-estimate test of the
#: simulator no longer imports casescan_bringup's report.)
PENDING: set = set()
RUN_TAGS = ('depend', 'exec_depend')
TEST_TAGS = RUN_TAGS + ('test_depend',)


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in a Python file (nested imports too)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {a.name.split('.')[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split('.')[0])
    return names


def _declared(pkg: Path, tags: tuple[str, ...]) -> set[str]:
    root = ET.parse(pkg / 'package.xml').getroot()
    return {d.text.strip() for tag in tags for d in root.findall(tag)}


def _sources(pkg: Path) -> list[Path]:
    """Every Python file of a package: modules, tests, launch files, scripts (not setup.py)."""
    skip = {'build', 'install', 'log', '__pycache__'}
    return sorted(p for p in pkg.rglob('*.py')
                  if p.name != 'setup.py' and not skip & set(p.relative_to(pkg).parts))


def _workspace_graph() -> dict[str, set[str]]:
    """Package -> the workspace packages its package.xml depends on (any tag)."""
    names = {p.name for p in PACKAGES}
    return {p.name: _declared(p, DEPEND_TAGS) & names for p in PACKAGES}


def test_import_keys_are_known_keys() -> None:
    """The import map names only keys the manifest test above accepts."""
    known = JAZZY_ROS_PACKAGES | ROSDEP_SYSTEM_KEYS
    assert set(IMPORT_KEYS.values()) <= known, set(IMPORT_KEYS.values()) - known


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES, ids=[p.name for p in PYTHON_PACKAGES])
def test_every_import_is_a_declared_dependency(pkg: Path) -> None:
    """Each import of a package's code is an exec dependency, of its tests a test one too.

    Local modules (the package itself, a test directory's own helpers) and the standard
    library need nothing; every other import must map to a key (``IMPORT_KEYS``) the
    package.xml declares, or be a pip-only distribution named in a package.xml comment.
    """
    workspace = {p.name for p in PACKAGES}
    xml_text = (pkg / 'package.xml').read_text()
    problems = []
    for path in _sources(pkg):
        rel = path.relative_to(pkg)
        is_test = rel.parts[0] == 'test'
        declared = _declared(pkg, TEST_TAGS if is_test else RUN_TAGS)
        local = {p.stem for p in path.parent.glob('*.py')} | {pkg.name}
        for name in sorted(_imports(path) - local - set(sys.stdlib_module_names)):
            if (pkg.name, str(rel), name) in PENDING:
                continue
            if name in PIP_ONLY:
                if f'<!-- {PIP_ONLY[name]} ' not in xml_text:
                    problems.append(f'{rel}: {name} (pip: {PIP_ONLY[name]}) not named in a '
                                    'package.xml comment')
                continue
            key = name if name in workspace else IMPORT_KEYS.get(name)
            if key is None:
                problems.append(f'{rel}: import {name} has no entry in IMPORT_KEYS (add its '
                                'rosdep key or package name there)')
            elif key not in declared:
                tags = 'test_depend or exec_depend' if is_test else 'exec_depend'
                problems.append(f'{rel}: imports {name}: add <{tags.split()[0]}>{key}'
                                f'</{tags.split()[0]}> to package.xml ({tags})')
    assert not problems, f'{pkg.name}:\n' + '\n'.join(problems)


def test_pending_exceptions_still_occur() -> None:
    """Every entry of ``PENDING`` is still a real import (else it must leave the list)."""
    gone = [entry for entry in sorted(PENDING) if not (SRC / entry[0] / entry[1]).is_file()
            or entry[2] not in _imports(SRC / entry[0] / entry[1])]
    assert not gone, f'fixed: delete these from PENDING in {Path(__file__).name}: {gone}'


def test_workspace_dependencies_have_no_cycle() -> None:
    """The workspace packages form a DAG: no package imports one that depends on it."""
    graph = _workspace_graph()
    state: dict[str, int] = {}

    def visit(name: str, path: list[str]) -> None:
        if state.get(name) == 1:
            raise AssertionError('dependency cycle: ' + ' -> '.join(path + [name]))
        if state.get(name) == 2:
            return
        state[name] = 1
        for dep in sorted(graph[name]):
            visit(dep, path + [name])
        state[name] = 2
    for name in sorted(graph):
        visit(name, [])


def test_casescan_common_depends_on_no_workspace_package() -> None:
    """The shared plumbing is at the bottom: every other Python package may use it."""
    assert _workspace_graph()['casescan_common'] == set()
