<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.1.0</version>
  <description>The tf2_msgs/msg/TFMessage interface of ROS 2 Jazzy (the type of /tf and
    /tf_static), for installs without the tf2_msgs package (the PyPI wheels have none).
    casescan's bootstrap builds it only when no tf2_msgs exists in the underlay; a full ROS 2
    install uses its own. Same definition, so the type hash is the standard one.</description>
  <maintainer email="maintainers@casescan.dev">casescan maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
