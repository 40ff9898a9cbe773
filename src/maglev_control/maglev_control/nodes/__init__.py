"""ROS 2 nodes of the control side: thin wrappers over the stages (the only modules here that import rclpy)."""
