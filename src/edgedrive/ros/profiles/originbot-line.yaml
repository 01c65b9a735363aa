# A real robot: the line follower alone, on the robot's camera topic (remap image_raw to yours) and /cmd_vel.
nodes:
  - name: line_follower
    node: line_follower
    parameters: {model: threshold, controller: pursuit, image_timeout: 0.25}
