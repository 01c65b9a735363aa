"""Control: line following, sign behaviour, collision monitoring (ROS-free, no torch)."""
