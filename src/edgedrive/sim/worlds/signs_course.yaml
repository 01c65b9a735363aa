name: signs_course
description: >
  The TurtleBot 4 sign course: a rounded-rectangle loop of black tape (4.0 m x 2.4 m, corner radius
  0.6 m, about 11.8 m a lap) on a grey floor, driven counter-clockwise, with one sign of each of
  the ten classes on a post 0.3 m to the right of the line, facing the oncoming robot, about a
  metre apart (at the turtlebot4_yolo camera, 300x150 and fx 190 px, a 0.10 m face is 45 px wide at
  0.42 m and 8 px high at 2.4 m, so one or two signs are in view at a time). A static box stands
  on the line on the top straight and a box crosses the bottom straight back and forth;
  a low wall and a bin stand inside the loop.
floor:
  size: [5.0, 3.4]
  texture: noise
  color: [172, 172, 168]
line:
  closed: true
  width: 0.02
  color: [22, 22, 22]
  waypoints: [[2.0, 0.0], [2.0, 0.3], [2.0, 0.6], [1.954, 0.83], [1.824, 1.024], [1.63, 1.154], [1.4, 1.2], [1.0, 1.2], [0.6, 1.2], [0.2, 1.2], [-0.2, 1.2], [-0.6, 1.2], [-1.0, 1.2], [-1.4, 1.2], [-1.63, 1.154], [-1.824, 1.024], [-1.954, 0.83], [-2.0, 0.6], [-2.0, 0.3], [-2.0, 0.0], [-2.0, -0.3], [-2.0, -0.6], [-1.954, -0.83], [-1.824, -1.024], [-1.63, -1.154], [-1.4, -1.2], [-1.0, -1.2], [-0.6, -1.2], [-0.2, -1.2], [0.2, -1.2], [0.6, -1.2], [1.0, -1.2], [1.4, -1.2], [1.63, -1.154], [1.824, -1.024], [1.954, -0.83], [2.0, -0.6], [2.0, -0.3]]
start: {s: 0.0}
signs:
  - {class_name: speed_20, s: 0.6, offset: -0.3}
  - {class_name: speed_30, s: 1.9, offset: -0.3}
  - {class_name: bump, s: 3.0, offset: -0.3}
  - {class_name: left_turn, s: 4.0, offset: -0.3}
  - {class_name: speed_10, s: 5.7, offset: -0.3}
  - {class_name: left_Uturn, s: 6.6, offset: -0.3}
  - {class_name: stop, s: 7.8, offset: -0.3}
  - {class_name: straight, s: 8.8, offset: -0.3}
  - {class_name: right_turn, s: 9.8, offset: -0.3}
  - {class_name: right_Uturn, s: 11.3, offset: -0.3}
obstacles:
  # On the line of the top straight (s = 2.45 m): the robot must stop for it.
  - {type: box, center: [0.49, 1.2], size: [0.12, 0.12, 0.12], yaw_deg: 15, color: [176, 134, 86]}
  # Across the bottom straight (x = 0.3 m) and back, 0.8 m each way at 0.15 m/s.
  - type: box
    center: [0.3, -1.6]
    size: [0.12, 0.12, 0.12]
    color: [200, 60, 50]
    motion: {waypoints: [[0.3, -0.8]], speed: 0.15, mode: ping_pong}
  - {type: wall, start: [-0.9, 0.2], end: [0.9, 0.2], height: 0.25, thickness: 0.03}
  - {type: cylinder, center: [-1.2, -0.4], radius: 0.08, height: 0.3, color: [60, 110, 170]}
