"""ROS-free core of casescan_scanner_sim (no rclpy, no message imports)."""
