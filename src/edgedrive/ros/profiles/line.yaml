# The simulator as a robot (lock-step) and the line follower (the threshold baseline; set model to an ONNX file from `edgedrive export line`).
use_sim_time: true
nodes:
  - name: sim
    node: sim_bridge
    parameters: {world: oval, condition: nominal, lockstep: true}
  - name: line_follower
    node: line_follower
    # threshold 45: tuned once on nominal light (edgedrive.eval.line_eval.tuned_threshold),
    # as eval does; the node's own default (100) loses the oval's line within 25 s.
    parameters: {model: threshold, threshold: 45, controller: pursuit, image_qos: reliable}
