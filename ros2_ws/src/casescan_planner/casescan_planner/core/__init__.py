"""ROS-free core of casescan_planner (no rclpy, no message imports)."""
