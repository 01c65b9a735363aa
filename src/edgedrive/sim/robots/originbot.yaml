# OriginBot: two driven wheels and a caster, a small maker robot (the OriginBot line follower).
kind: diff_drive
name: originbot
wheel_separation: 0.11   # m
max_wheel_speed: 0.6     # m/s
max_linear_accel: 1.0    # m/s^2
max_angular_accel: 6.0   # rad/s^2
slip_std: 0.02
footprint_radius: 0.1    # m
