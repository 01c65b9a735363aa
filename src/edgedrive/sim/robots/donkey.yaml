# A Donkey car (1:16 RC car), the Donkey behaviour-cloning write-up's robot: steering and throttle.
kind: car
name: donkey
wheelbase: 0.17          # m
max_steer_deg: 25        # deg at full steering
max_speed: 2.0           # m/s at full throttle
throttle_time_constant: 0.3  # s
steer_rate_deg_s: 300    # deg/s, servo speed
slip_std: 0.02
footprint_radius: 0.14   # m
