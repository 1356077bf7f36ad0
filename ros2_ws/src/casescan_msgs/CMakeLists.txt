cmake_minimum_required(VERSION 3.8)
project(casescan_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(rcl_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CasingGeometry.msg"
  "msg/ScannerModel.msg"
  "msg/ScanRing.msg"
  "msg/ScanPlan.msg"
  "msg/IoState.msg"
  "msg/IoEvent.msg"
  "msg/ScanProgress.msg"
  "srv/PlanScan.srv"
  "srv/InjectFault.srv"
  "action/ExecuteScan.action"
  DEPENDENCIES builtin_interfaces geometry_msgs rcl_interfaces std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
