# A TurtleBot 4 on ROS 2 Jazzy following a floor line with its OAK-D preview; the collision monitor with the lidar and the Create 3's bump, cliff and wheel-drop hazards in front of the base, TwistStamped on /cmd_vel. docs/robots.md, "TurtleBot 4".
# The robot's own drivers provide (the turtlebot4 bring-up, not here):
#   - the OAK-D: sensor_msgs/Image on /oakd/rgb/preview/image_raw (250x250 bgr8, the
#     camera profile oakd_preview: tilt the camera down, or give your own profile);
#   - the RPLIDAR: sensor_msgs/LaserScan on /scan, its 0 deg towards the robot's right (the
#     collision profile front_sector mounts it at yaw -90 deg: edit lidar.yaw_deg in a copy
#     of that profile if yours differs);
#   - the Create 3 (its own ROS computer: see docs/robots.md for discovery and namespaces):
#     geometry_msgs/TwistStamped on /cmd_vel and irobot_create_msgs/HazardDetectionVector on
#     /hazard_detection.
# A node that dies: a zero TwistStamped on /cmd_vel.
stop_topics:
  - {topic: /cmd_vel, type: twist_stamped}
nodes:
  - name: line_follower
    node: line_follower
    parameters:
      model: threshold  # or an ONNX line model trained on this camera's crops
      camera: oakd_preview
      controller: pursuit  # back-projected through the camera profile above
      cmd_type: twist_stamped
      image_timeout: 0.5  # s: the preview runs at 15 Hz
      image_qos: sensor
    remap: {image_raw: /oakd/rgb/preview/image_raw, cmd_vel: /line_follower/cmd_vel}
  - name: collision_monitor
    node: collision_monitor
    parameters:
      profile: front_sector  # the TurtleBot 4's lidar mounting (yaw -90 deg) and a front stop zone
      cmd_type: twist_stamped  # what the Create 3 takes on Jazzy
      cmd_in_type: auto
      hazard_topic: /hazard_detection
      hazard_stop: bump,cliff,wheel_drop
      hazard_hold: 0.5  # s a hazard report holds the stop
      max_linear: 0.306  # m/s: the TurtleBot 4's limits
      max_angular: 2.62  # rad/s
    remap: {cmd_vel_in: /line_follower/cmd_vel, scan: /scan, cmd_vel: /cmd_vel}
