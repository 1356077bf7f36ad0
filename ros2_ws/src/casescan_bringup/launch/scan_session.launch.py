"""Launch the casescan scan cell: planner, scanner simulator and I/O node in /casescan.

Usage (full ROS 2 Jazzy install)::

    ros2 launch casescan_bringup scan_session.launch.py
    ros2 launch casescan_bringup scan_session.launch.py record:=true bag_dir:=/tmp/scan1

``record:=true`` also runs ``ros2 bag record -s mcap`` on the session topics.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

NAMESPACE = 'casescan'
SESSION_TOPICS = [
    'scan_plan', 'scan_path', 'scan_path_markers', 'points', 'scanner_pose', 'joint_states',
    'sim/status', 'io/state', 'io/events', 'io/scanner/trigger',
]


def generate_launch_description():
    """Three nodes in namespace casescan with their YAML config, optional bag recording."""
    config = os.path.join(get_package_share_directory('casescan_bringup'), 'config')
    use_sim_time = LaunchConfiguration('use_sim_time')
    record = LaunchConfiguration('record')
    bag_dir = LaunchConfiguration('bag_dir')
    common = {'use_sim_time': PythonExpression(["'", use_sim_time, "' == 'true'"])}

    def node(package, executable, name, params_file):
        return Node(package=package, executable=executable, name=name, namespace=NAMESPACE,
                    parameters=[os.path.join(config, params_file), common],
                    output='screen', emulate_tty=True)

    topics = ['/' + NAMESPACE + '/' + t for t in SESSION_TOPICS] + ['/clock']
    return LaunchDescription([
        DeclareLaunchArgument('record', default_value='false',
                              description='also record the session with ros2 bag (MCAP)'),
        DeclareLaunchArgument('bag_dir', default_value='casescan_bag',
                              description='output directory of ros2 bag record'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='use /clock of the simulator as ROS time'),
        node('casescan_planner', 'planner_node', 'casescan_planner', 'planner.yaml'),
        node('casescan_scanner_sim', 'scanner_sim_node', 'casescan_scanner_sim',
             'scanner_sim.yaml'),
        node('casescan_io', 'io_node', 'casescan_io', 'io.yaml'),
        ExecuteProcess(
            cmd=['ros2', 'bag', 'record', '-s', 'mcap', '-o', bag_dir] + topics,
            output='screen', condition=IfCondition(record)),
    ])
