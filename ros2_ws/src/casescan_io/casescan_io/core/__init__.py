"""ROS-free core of casescan_io (no rclpy, no message imports)."""
