<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>casescan_common</name>
  <version>0.1.0</version>
  <description>Plumbing shared by the casescan packages: the node main loop, parameter declaration tables (and their reference pages), node processes (start, ros-args, stop) and the pytest fixtures of every package's tests.</description>
  <maintainer email="maintainers@casescan.dev">casescan maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-pytest</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-yaml</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
