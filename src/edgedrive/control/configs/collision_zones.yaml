# A Nav2-style zone set for a small differential-drive robot (about 0.34 m across, like a
# TurtleBot 4 or OriginBot). Shapes are in the robot base frame (REP 103: x forward, y left, m).
# The most restrictive active zone wins: stop < approach < limit < slowdown at equal ratio.
profile: zones
lidar:
  x_m: 0.0
  y_m: 0.0
  yaw_deg: -90.0          # the TurtleBot 4 lidar: its 0 deg points to the robot's right
source_timeout_s: 0.5     # s
negative_inf_as_point: false
zones:
  - name: stop_front      # just ahead of the bumper: stop
    action: stop
    shape:
      type: polygon
      points_m: [[0.12, 0.20], [0.35, 0.20], [0.35, -0.20], [0.12, -0.20]]
    min_points: 3
    debounce_scans: 1
    release_scans: 2
  - name: slow_front      # farther ahead: keep 40 % of the command
    action: slowdown
    shape:
      type: polygon
      points_m: [[0.12, 0.30], [0.70, 0.30], [0.70, -0.30], [0.12, -0.30]]
    min_points: 3
    slowdown_ratio: 0.4
    debounce_scans: 1
    release_scans: 2
  - name: near_limit      # anything around the robot: cap speed
    action: limit
    shape:
      type: circle
      center_m: [0.0, 0.0]
      radius_m: 0.45
    min_points: 3
    linear_limit_mps: 0.15
    angular_limit_radps: 0.8
  - name: footprint       # the footprint moved along the commanded arc
    action: approach
    shape:
      type: circle
      center_m: [0.0, 0.0]
      radius_m: 0.18
    min_points: 3
    time_before_collision_s: 1.5   # keep time to collision above this (s); also the horizon
    simulation_time_step_s: 0.05   # s
