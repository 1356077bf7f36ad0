"""scan_session.launch.py, without `launch` installed: the actions it gives per argument set.

``launch`` and ``launch_ros`` are not on PyPI. This test loads the launch file against a
minimal stand-in of the parts of their API it uses (the Jazzy signatures: ``LaunchDescription``,
``DeclareLaunchArgument(name, default_value=, description=, choices=)``,
``OpaqueFunction(function=)`` called with the launch context, ``LaunchConfiguration(name)
.perform(context)``, ``launch_ros.actions.Node(package=, executable=, name=, namespace=,
parameters=, ...)``, ``ExecuteProcess(cmd=, ...)``, ``RegisterEventHandler(OnProcessExit(
target_action=, on_exit=))``, ``Shutdown(reason=)``, ``LogInfo(msg=)``); each stand-in only
records its arguments. With a real ``launch`` installed the same test runs against it
(``launch.LaunchContext``), so both are checked where both exist.
"""
from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'ros2_ws/src/casescan_bringup/launch/scan_session.launch.py'
NS = 'casescan'


class _Recorded:
    """A stand-in action: keeps its positional and keyword arguments."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


class _LaunchDescription(_Recorded):
    def __init__(self, entities: Any = ()) -> None:
        super().__init__(list(entities))
        self.entities = list(entities)


class _LaunchConfiguration:
    def __init__(self, name: str) -> None:
        self.name = name

    def perform(self, context: Any) -> str:
        return context.launch_configurations[self.name]


def _fake_modules() -> dict[str, types.ModuleType]:
    names = ('launch', 'launch.actions', 'launch.event_handlers', 'launch.substitutions',
             'launch_ros', 'launch_ros.actions')
    mods = {n: types.ModuleType(n) for n in names}
    mods['launch'].LaunchDescription = _LaunchDescription
    for cls in ('DeclareLaunchArgument', 'ExecuteProcess', 'LogInfo', 'OpaqueFunction',
                'RegisterEventHandler', 'Shutdown'):
        setattr(mods['launch.actions'], cls, type(cls, (_Recorded,), {}))
    mods['launch.event_handlers'].OnProcessExit = type('OnProcessExit', (_Recorded,), {})
    mods['launch.substitutions'].LaunchConfiguration = _LaunchConfiguration
    mods['launch_ros.actions'].Node = type('Node', (_Recorded,), {})
    return mods


@pytest.fixture
def launch_file(monkeypatch: pytest.MonkeyPatch) -> types.ModuleType:
    """The launch file as a module, on the stand-in API."""
    for name, module in _fake_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location('scan_session_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Context:
    def __init__(self, values: dict[str, str]) -> None:
        self.launch_configurations = values


def _actions(module: types.ModuleType, **overrides: str) -> list:
    """Declared defaults + overrides, then the OpaqueFunction's actions."""
    desc = module.generate_launch_description()
    args = {a.args[0]: a for a in desc.entities if type(a).__name__ == 'DeclareLaunchArgument'}
    values = {name: a.kwargs['default_value'] for name, a in args.items()}
    for name, value in overrides.items():
        assert name in args, f'{name} is no launch argument'
        choices = args[name].kwargs.get('choices')
        assert choices is None or value in choices, f'{name}:={value} not in {choices}'
        values[name] = value
    (opaque,) = [a for a in desc.entities if type(a).__name__ == 'OpaqueFunction']
    return opaque.kwargs['function'](_Context(values))


def _nodes(actions: list) -> dict[str, Any]:
    return {a.kwargs['executable']: a for a in actions if type(a).__name__ == 'Node'}


def _params(node: Any) -> dict[str, Any]:
    merged: dict[str, Any] = {}
    for p in node.kwargs['parameters']:
        if isinstance(p, dict):
            merged.update(p)
    return merged


def test_arguments_are_declared_with_defaults_and_choices(launch_file) -> None:
    desc = launch_file.generate_launch_description()
    args = {a.args[0]: a.kwargs for a in desc.entities
            if type(a).__name__ == 'DeclareLaunchArgument'}
    assert set(args) == {'record', 'recorder', 'bag_dir', 'time_scale', 'use_sim_time'}
    assert args['record']['default_value'] == 'false'
    assert args['recorder']['default_value'] == 'casescan'
    assert args['recorder']['choices'] == ['casescan', 'rosbag2']
    assert args['use_sim_time']['default_value'] == 'auto'
    # the simulator's session pace comes from its params file (scanner_sim.yaml: 0.0)
    import yaml
    sim_yaml = yaml.safe_load((ROOT / 'ros2_ws/src/casescan_bringup/config/'
                               'scanner_sim.yaml').read_text())
    shipped = next(iter(sim_yaml.values()))['ros__parameters']['time_scale']
    assert float(args['time_scale']['default_value']) == float(shipped)
    assert all(a['description'] for a in args.values())


def test_default_session_follows_the_simulator_clock(launch_file) -> None:
    """Off real time the simulator publishes /clock: planner and io follow it, the simulator
    (the clock itself) does not; every node in the namespace with its params file."""
    actions = _actions(launch_file)
    nodes = _nodes(actions)
    assert set(nodes) == {'planner_node', 'scanner_sim_node', 'io_node'}
    for exe, params_file in (('planner_node', 'planner.yaml'),
                             ('scanner_sim_node', 'scanner_sim.yaml'), ('io_node', 'io.yaml')):
        node = nodes[exe]
        assert node.kwargs['namespace'] == NS
        assert str(node.kwargs['parameters'][0]).endswith(f'config/{params_file}')
    assert _params(nodes['scanner_sim_node']) == {'time_scale': 0.0, 'use_sim_time': False}
    assert _params(nodes['planner_node']) == {'use_sim_time': True}
    assert _params(nodes['io_node']) == {'use_sim_time': True}
    assert not any(type(a).__name__ in ('ExecuteProcess', 'RegisterEventHandler')
                   for a in actions)


def test_real_time_and_forced_clock(launch_file) -> None:
    nodes = _nodes(_actions(launch_file, time_scale='1.0'))
    assert _params(nodes['io_node'])['use_sim_time'] is False
    assert _params(nodes['scanner_sim_node'])['time_scale'] == 1.0
    nodes = _nodes(_actions(launch_file, use_sim_time='false'))
    assert _params(nodes['planner_node'])['use_sim_time'] is False
    for bad in ('fast', '-1', '2000'):
        with pytest.raises(launch_file.LaunchError, match='time_scale'):
            _actions(launch_file, time_scale=bad)


def test_record_uses_the_project_recorder_and_stops_the_launch_when_it_exits(
        launch_file, monkeypatch, tmp_path) -> None:
    """record:=true: the casescan recorder node, on the session clock; its exit shuts down."""
    lib = tmp_path / 'lib' / 'casescan_bringup'
    lib.mkdir(parents=True)
    (lib / 'recorder').write_text('#!/bin/sh\n')
    (lib / 'recorder').chmod(0o755)
    monkeypatch.setattr(launch_file, 'get_package_prefix', lambda pkg: str(tmp_path))
    actions = _actions(launch_file, record='true', bag_dir='/tmp/scan1')
    rec = _nodes(actions)['recorder']
    assert rec.kwargs['package'] == 'casescan_bringup' and rec.kwargs['namespace'] == NS
    assert _params(rec) == {'bag_path': '/tmp/scan1', 'use_sim_time': True}
    (handler,) = [a for a in actions if type(a).__name__ == 'RegisterEventHandler']
    on_exit = handler.args[0]
    assert on_exit.kwargs['target_action'] is rec
    (shutdown,) = on_exit.kwargs['on_exit']
    assert type(shutdown).__name__ == 'Shutdown' and 'recorder' in shutdown.kwargs['reason']


def test_missing_recorders_stop_the_launch_with_the_reason(
        launch_file, monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(launch_file, 'get_package_prefix', lambda pkg: str(tmp_path))
    with pytest.raises(launch_file.LaunchError, match='casescan recorder .* not installed'):
        _actions(launch_file, record='true')

    def no_package(pkg: str) -> str:
        raise launch_file.PackageNotFoundError(pkg)
    monkeypatch.setattr(launch_file, 'get_package_prefix', no_package)
    with pytest.raises(launch_file.LaunchError, match='ros2bag, rosbag2_storage_mcap'):
        _actions(launch_file, record='true', recorder='rosbag2')


def test_record_with_rosbag2_where_installed(launch_file, monkeypatch) -> None:
    """recorder:=rosbag2: ros2 bag record -s mcap of every session topic, on sim time."""
    monkeypatch.setattr(launch_file, 'get_package_prefix', lambda pkg: '/opt/ros/jazzy')
    monkeypatch.setattr(launch_file.shutil, 'which', lambda cmd: '/opt/ros/jazzy/bin/ros2')
    actions = _actions(launch_file, record='true', recorder='rosbag2', bag_dir='b')
    (proc,) = [a for a in actions if type(a).__name__ == 'ExecuteProcess']
    cmd = proc.kwargs['cmd']
    assert cmd[:7] == ['ros2', 'bag', 'record', '-s', 'mcap', '-o', 'b']
    assert '--use-sim-time' in cmd
    from casescan_bringup.core.bag import SESSION_TOPICS
    expected = {t.name if t.name.startswith('/') else f'/{NS}/{t.name}' for t in SESSION_TOPICS}
    assert set(cmd[7:]) - {'--use-sim-time'} == expected
    assert {'/tf', '/tf_static', '/clock', f'/{NS}/robot_description'} <= expected
    handlers = [a for a in actions if type(a).__name__ == 'RegisterEventHandler']
    assert handlers[0].args[0].kwargs['target_action'] is proc


def test_with_the_real_launch_api() -> None:
    """Where launch is installed: the file loads and its OpaqueFunction runs on a real context."""
    launch = pytest.importorskip('launch')
    pytest.importorskip('launch_ros')
    spec = importlib.util.spec_from_file_location('scan_session_launch_real', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    desc = module.generate_launch_description()
    names = {a.name for a in desc.get_launch_arguments()}
    assert names == {'record', 'recorder', 'bag_dir', 'time_scale', 'use_sim_time'}
    context = launch.LaunchContext()
    for a in desc.get_launch_arguments():
        context.launch_configurations[a.name] = a.default_value[0].perform(context)
    actions = module.session_actions(context)
    assert sum(type(a).__name__ == 'Node' for a in actions) == 3
