# A TurtleBot 4 on ROS 2 Jazzy driving the sign course: the sign detector on the OAK-D preview, the sign controller on /odom, the collision monitor with the lidar and the Create 3's hazards, TwistStamped on /cmd_vel. docs/robots.md, "TurtleBot 4".
# The robot's own drivers provide (the turtlebot4 bring-up, not here): the OAK-D's
# /oakd/rgb/preview/image_raw, the RPLIDAR's /scan (0 deg to the robot's right: yaw -90 deg
# in the collision profile front_sector), and from the Create 3 nav_msgs/Odometry on /odom,
# irobot_create_msgs/HazardDetectionVector on /hazard_detection and geometry_msgs/TwistStamped
# on /cmd_vel.
# A node that dies: a zero TwistStamped on /cmd_vel.
stop_topics:
  - {topic: /cmd_vel, type: twist_stamped}
nodes:
  - name: sign_detector
    node: sign_detector
    parameters:
      model: runs/demo_signs/detector.onnx  # yours: trained on this camera's frames
      image_qos: sensor
    remap: {image_raw: /oakd/rgb/preview/image_raw}
  - name: sign_controller
    node: sign_controller
    parameters:
      profile: camera
      cmd_type: twist_stamped
    remap: {odom: /odom}
  - name: collision_monitor
    node: collision_monitor
    parameters:
      profile: front_sector
      cmd_type: twist_stamped
      cmd_in_type: auto
      hazard_topic: /hazard_detection
      max_linear: 0.306
      max_angular: 2.62
    remap: {scan: /scan, cmd_vel: /cmd_vel}
