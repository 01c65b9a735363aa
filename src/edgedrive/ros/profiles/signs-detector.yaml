# The sign course in the simulator (lock-step) with a trained sign detector (model: edgedrive demo signs' detector.onnx, or any export signs or Ultralytics ONNX), the sign controller and the collision monitor.
use_sim_time: true
nodes:
  - name: sim
    node: sim_bridge
    parameters:
      scenario: sign_course
      robot: turtlebot4
      camera: turtlebot4_yolo
      lidar_mount: front_sector
      lockstep: true
  - name: sign_detector
    node: sign_detector
    parameters: {model: runs/demo_signs/detector.onnx, image_qos: reliable}
  - name: sign_controller
    node: sign_controller
    parameters: {profile: camera}
  - name: collision_monitor
    node: collision_monitor
    # Commands clamped to the TurtleBot 4's limits (m/s, rad/s; the simulator's robot spec).
    parameters: {profile: front_sector, max_linear: 0.306, max_angular: 2.62}
