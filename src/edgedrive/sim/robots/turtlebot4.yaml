# TurtleBot 4 (iRobot Create 3 base), the sign course's robot.
kind: diff_drive
name: turtlebot4
wheel_separation: 0.233  # m
max_wheel_speed: 0.306   # m/s (the Create 3's limit)
max_linear_accel: 0.9    # m/s^2
max_angular_accel: 4.0   # rad/s^2
slip_std: 0.02
footprint_radius: 0.178  # m
