"""ROS-free part of casescan_common: processes, ros-args command lines, parameter tables."""
