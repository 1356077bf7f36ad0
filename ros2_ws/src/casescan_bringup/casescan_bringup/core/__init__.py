"""ROS-free core of casescan_bringup (no rclpy, no message imports)."""
