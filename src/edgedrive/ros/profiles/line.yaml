# The simulator as a robot (lock-step) and the line follower (the threshold baseline; set model to an ONNX file from `edgedrive export line`).
use_sim_time: true
nodes:
  - name: sim
    node: sim_bridge
    parameters: {world: oval, condition: nominal, lockstep: true}
  - name: line_follower
    node: line_follower
    parameters: {model: threshold, controller: pursuit, image_qos: reliable}
