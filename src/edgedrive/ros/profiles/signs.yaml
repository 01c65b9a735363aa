# The simulator as a TurtleBot 4 on the sign course (lock-step), its sign truth as detections (the oracle), the sign controller and the collision monitor.
# Nodes: sim (sim_bridge: /clock, scan, odom, detections) -> sign_controller (cmd_vel_in)
# -> collision_monitor (cmd_vel) -> sim. For a trained detector instead of the oracle, use
# signs-detector.yaml. scenario: sign_course, static_obstacle, sign_stop, ... (see
# edgedrive.sim.sign_scenario_defs.all_scenarios).
use_sim_time: true
nodes:
  - name: sim
    node: sim_bridge
    parameters:
      scenario: sign_course
      robot: turtlebot4
      camera: turtlebot4_yolo
      lidar_mount: front_sector
      sign_oracle: true
      render: false
      lockstep: true
  - name: sign_controller
    node: sign_controller
    parameters: {profile: camera}
  - name: collision_monitor
    node: collision_monitor
    # Commands clamped to the TurtleBot 4's limits (m/s, rad/s; the simulator's robot spec).
    parameters: {profile: front_sector, max_linear: 0.306, max_angular: 2.62}
