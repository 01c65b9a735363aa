"""ROS 2 adapters (the ``ros`` extra): rclpy nodes around the robot-side core classes.

Nothing outside this package imports rclpy. Every node, tool and test starts ROS through
:func:`edgedrive.ros.context.ros_context`, which keeps DDS discovery on this host unless the
user chose a discovery range.
"""
