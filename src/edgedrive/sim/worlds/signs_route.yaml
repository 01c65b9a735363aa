name: signs_route
description: >
  A TurtleBot 4 sign course for a robot that drives straight and reacts to signs (no line
  follower): four straights joined by 90 deg corners, driven east, north, west, north (left,
  left, right), with a turn sign before each corner, speed, bump and straight signs along the
  straights and a stop sign at the end. Signs stand 0.25 m (turn signs: in view when
  close) to 0.38 m (signs driven past: clear of the front_sector collision profile's
  +-45 deg, 0.4 m stop sector) beside the route, turned 20 deg towards it, so they face the
  oncoming robot and not the robot on another straight. A turn sign stands 0.45 m past its
  corner: the sign controller's pinhole rule (signs_camera.yaml: 0.42 m along the
  turtlebot4_yolo camera's axis, 0.08 m ahead of the base) starts the turn in place about 0.47 m before the sign, braking adds up to 0.05 m at
  0.3 m/s, so the robot pivots within a few cm of the corner. Signs of the next straight are
  placed where they come into view only after the previous sign is done (a sign is about 10 px
  high, the oracle's minimum, 1.9 m away), because while the robot approaches a turn or stop
  sign it ignores all others. The tape line marks the route for people and top-down plots; the
  robot does not follow it. Checkpoints: edgedrive.eval.sign_scenarios.COURSE_CHECKPOINTS.
floor:
  size: [7.0, 6.6]
  texture: noise
  color: [172, 172, 168]
line:
  closed: false
  width: 0.02
  color: [22, 22, 22]
  waypoints: [[-3.0, -2.2], [-1.6, -2.2], [-0.5, -2.2], [-0.4, -2.2], [-0.4, -2.1], [-0.4, -0.9],
              [-0.4, 0.4], [-0.4, 0.5], [-0.3, 0.5], [1.1, 0.5], [2.5, 0.5], [2.6, 0.5],
              [2.6, 0.6], [2.6, 1.7], [2.6, 2.9]]
start: {s: 0.2}
signs:
  # East from the start along y = -2.2: signs on the right.
  - {class_name: speed_30, x: -2.000, y: -2.580, yaw_deg: 160.0}
  - {class_name: left_turn, x: 0.050, y: -2.450, yaw_deg: 160.0}
  # North along x = -0.4. A turn ends within its 2 deg tolerance (about 88 deg), so after a
  # left turn the robot drifts a little to the right: the bump sign stands on the left. Signs
  # of a straight stand at least 1.6 m past its corner: from the straight before, they are
  # either out of the camera's view or smaller than 10 px (else they would act too early).
  - {class_name: bump, x: -0.780, y: -0.600, yaw_deg: -70.0}
  - {class_name: right_turn, x: -0.150, y: 0.950, yaw_deg: -110.0}
  # East along y = 0.5 (the right turn cancelled the left turn's heading error).
  - {class_name: speed_10, x: 1.200, y: 0.120, yaw_deg: 160.0}
  - {class_name: straight, x: 2.100, y: 0.120, yaw_deg: 160.0}
  - {class_name: left_turn, x: 3.050, y: 0.250, yaw_deg: 160.0}
  # North along x = 2.6 to the end: the stop sign on the left, close enough to stay in view
  # when the robot has drifted a few cm to the right.
  - {class_name: stop, x: 2.350, y: 2.500, yaw_deg: -70.0}
obstacles:
  # Scenery away from the route (the lidar and the camera see them).
  - {type: cylinder, center: [1.2, -1.3], radius: 0.08, height: 0.3, color: [60, 110, 170]}
  - {type: box, center: [0.9, 1.7], size: [0.3, 0.2, 0.2], yaw_deg: 20}
