"""ROS 2 node shells: convert messages, call the core."""
