"""Launch the casescan scan cell: planner, scanner simulator and I/O node in /casescan.

Usage (full ROS 2 Jazzy install)::

    ros2 launch casescan_bringup scan_session.launch.py
    ros2 launch casescan_bringup scan_session.launch.py record:=true bag_dir:=/tmp/scan1
    ros2 launch casescan_bringup scan_session.launch.py record:=true recorder:=rosbag2

Arguments: ``record`` (``false``) records the session topics (``casescan_bringup``'s
``SESSION_TOPICS``: plan, clouds, poses, joints, I/O, ``/clock``, ``/tf``, ``/tf_static``,
``robot_description``) into ``bag_dir`` (MCAP) with ``recorder`` ``casescan`` (the project's
recorder node, the default: no rosbag2 needed) or ``rosbag2`` (``ros2 bag record -s mcap``,
where rosbag2 and its MCAP plugin are installed). A recorder that cannot be started, or that
exits, stops the whole launch with the reason: a session is never run unrecorded by
accident. ``time_scale`` (default: ``scanner_sim.yaml``'s) paces the simulator; off real
time it publishes ``/clock`` and ``use_sim_time`` (``auto``) makes the planner, the I/O node
and the recorder follow it (``true`` / ``false`` force it; the simulator is the clock and
never follows one).
"""
import os
import shutil

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_prefix
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, ExecuteProcess, LogInfo, OpaqueFunction,
                            RegisterEventHandler, Shutdown)
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from casescan_bringup.core.bag import SESSION_TOPICS

NAMESPACE = 'casescan'
RECORDERS = ('casescan', 'rosbag2')
#: (package, executable, node name, params file) of the session's nodes.
NODES = (('casescan_planner', 'planner_node', 'casescan_planner', 'planner.yaml'),
         ('casescan_scanner_sim', 'scanner_sim_node', 'casescan_scanner_sim',
          'scanner_sim.yaml'),
         ('casescan_io', 'io_node', 'casescan_io', 'io.yaml'))
SIMULATOR = 'casescan_scanner_sim'


class LaunchError(RuntimeError):
    """An argument combination or installation that cannot give the session asked for."""


def _config_dir():
    return os.path.join(get_package_share_directory('casescan_bringup'), 'config')


def default_time_scale(config_dir):
    """``time_scale`` of the shipped ``scanner_sim.yaml`` (the simulator's session value)."""
    with open(os.path.join(config_dir, 'scanner_sim.yaml')) as f:
        doc = yaml.safe_load(f)
    for section in doc.values():
        value = (section or {}).get('ros__parameters', {}).get('time_scale')
        if value is not None:
            return float(value)
    return 1.0


def _flag(name, text, allowed=('true', 'false')):
    value = text.strip().lower()
    if value not in allowed:
        raise LaunchError(f'{name}:={text!r}: allowed {", ".join(allowed)}')
    return value


def _installed(package):
    try:
        get_package_prefix(package)
        return True
    except PackageNotFoundError:
        return False


def recorder_actions(recorder, bag_dir, sim_time):
    """Return the recording actions of ``recorder``, checked to be runnable here.

    :raises LaunchError: when the recorder is not installed (the launch stops).
    """
    if recorder == 'casescan':
        try:
            prefix = get_package_prefix('casescan_bringup')
        except PackageNotFoundError:
            prefix = ''
        if not os.access(os.path.join(prefix, 'lib', 'casescan_bringup', 'recorder'), os.X_OK):
            raise LaunchError('record:=true: the casescan recorder (casescan_bringup/recorder) '
                              'is not installed; build the workspace (colcon build) or use '
                              'recorder:=rosbag2')
        action = Node(package='casescan_bringup', executable='recorder',
                      name='casescan_recorder', namespace=NAMESPACE, output='screen',
                      parameters=[{'bag_path': bag_dir, 'use_sim_time': sim_time}])
    else:
        missing = [p for p in ('ros2bag', 'rosbag2_storage_mcap') if not _installed(p)]
        if shutil.which('ros2') is None:
            missing.insert(0, 'the ros2 command')
        if missing:
            raise LaunchError(f'record:=true recorder:=rosbag2 needs rosbag2 with its MCAP '
                              f'plugin, missing: {", ".join(missing)} (apt-get install '
                              'ros-jazzy-rosbag2 ros-jazzy-rosbag2-storage-mcap), or use the '
                              'default recorder:=casescan')
        topics = [t.name if t.name.startswith('/') else f'/{NAMESPACE}/{t.name}'
                  for t in SESSION_TOPICS]
        action = ExecuteProcess(
            cmd=['ros2', 'bag', 'record', '-s', 'mcap', '-o', bag_dir]
            + (['--use-sim-time'] if sim_time else []) + topics,
            name='rosbag2_recorder', output='screen')
    stop = RegisterEventHandler(OnProcessExit(target_action=action, on_exit=[
        Shutdown(reason=f'the {recorder} recorder exited: the session is not recorded')]))
    return [action, stop]


def session_actions(context):
    """Nodes (and recorder) of the session for the launch arguments in ``context``.

    :raises LaunchError: on a bad argument or a recorder that is not installed.
    """
    def arg(name):
        return LaunchConfiguration(name).perform(context)

    config = _config_dir()
    try:
        scale = float(arg('time_scale'))
    except ValueError:
        raise LaunchError(f'time_scale:={arg("time_scale")!r} is not a number') from None
    if not 0.0 <= scale <= 1000.0:
        raise LaunchError(f'time_scale:={scale} outside [0, 1000] (0 = as fast as possible)')
    sim_time = {'auto': scale != 1.0, 'true': True, 'false': False}[
        _flag('use_sim_time', arg('use_sim_time'), ('auto', 'true', 'false'))]
    actions = [LogInfo(msg=f'casescan: time_scale {scale:g}, use_sim_time '
                           f'{str(sim_time).lower()} (planner, io, recorder)')]
    for package, executable, name, params_file in NODES:
        params = [os.path.join(config, params_file)]
        if package == SIMULATOR:
            params.append({'time_scale': scale, 'use_sim_time': False})
        else:
            params.append({'use_sim_time': sim_time})
        actions.append(Node(package=package, executable=executable, name=name,
                            namespace=NAMESPACE, parameters=params, output='screen',
                            emulate_tty=True))
    if _flag('record', arg('record')) == 'true':
        recorder = arg('recorder')
        if recorder not in RECORDERS:
            raise LaunchError(f'recorder:={recorder!r}: allowed {", ".join(RECORDERS)}')
        actions += recorder_actions(recorder, arg('bag_dir'), sim_time)
    return actions


def generate_launch_description():
    """Declare the arguments; the session's actions come from :func:`session_actions`."""
    return LaunchDescription([
        DeclareLaunchArgument('record', default_value='false', choices=['true', 'false'],
                              description='record the session topics (MCAP) into bag_dir'),
        DeclareLaunchArgument('recorder', default_value='casescan', choices=list(RECORDERS),
                              description="casescan: the project's recorder node; rosbag2: "
                                          'ros2 bag record -s mcap (needs rosbag2)'),
        DeclareLaunchArgument('bag_dir', default_value='casescan_bag',
                              description='bag directory to create (must not exist)'),
        DeclareLaunchArgument('time_scale', default_value=str(default_time_scale(_config_dir())),
                              description='simulator pace: 1 real time, k faster, 0 as fast '
                                          'as possible (off 1 it publishes /clock)'),
        DeclareLaunchArgument('use_sim_time', default_value='auto',
                              choices=['auto', 'true', 'false'],
                              description='planner, io and recorder follow /clock: auto = '
                                          'when time_scale is not 1'),
        OpaqueFunction(function=session_actions),
    ])
