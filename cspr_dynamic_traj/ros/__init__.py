"""ROS 2 (rclpy) nodes of cspr_dynamic_traj: thin adapters over the ROS-free core."""
