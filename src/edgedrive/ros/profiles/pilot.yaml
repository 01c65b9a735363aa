# The simulator as a robot (lock-step, the Donkey camera on a differential drive; for the Donkey car itself set the sim's robot: donkey and the pilot's cmd_type: car with a collision_profile), a pilot (set model to yours from `edgedrive export pilot`) and the collision monitor before the motors.
use_sim_time: true
# A node that dies: a zero command for the differential drive and, once the sim is the
# Donkey car (robot: donkey, cmd_type: car), for the car.
stop_topics:
  - {topic: /cmd_vel, type: twist}
  - {topic: /cmd_car, type: car}
nodes:
  - name: sim
    node: sim_bridge
    parameters: {world: oval, robot: originbot, camera: donkey_160x120, condition: nominal, lockstep: true}
  - name: pilot
    node: pilot
    # No human in the loop here: teleop_required false. Never on a robot.
    parameters:
      model: runs/pilot/pilot.onnx
      cmd_type: twist  # twist | twist_stamped | car (with the sim robot donkey)
      mode: local
      teleop_required: false
      # Nobody holds an E-stop before the simulator starts, and in lock-step the first wall
      # second is most of a short run. On a robot keep the default (1 s).
      estop_wait: 0.0
      image_qos: reliable
      max_linear: 0.3
      max_angular: 2.0
  - name: collision_monitor
    node: collision_monitor
    # Commands clamped to the OriginBot's limits (m/s, rad/s; the simulator's robot spec).
    parameters: {profile: front_sector, max_linear: 0.6, max_angular: 10.9}
