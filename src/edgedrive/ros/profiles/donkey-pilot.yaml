# A real Donkey car with a human in the loop: the camera node, a gamepad (hold L2 to drive, circle E-stop on /estop/gamepad, start releases it; d-pad down/left/up: user/local_angle/local) feeding the pilot's mux on teleop, the pilot putting edgedrive_msgs/CarCommand on /cmd_car, and the car driver on the PCA9685. Also loads as pilot-robot. docs/robots.md, "Donkey car".
# Everything runs here: no robot driver is needed beyond the I2C bus and the camera.
# Calibrate the car first: `edgedrive calibrate car car.yaml` (docs/hardware.md), and set the
# ESC's own failsafe.
# A node that dies: a zero CarCommand (steering 0, throttle 0) on /cmd_car, and the launcher
# writes neutral to the PCA9685 of a car driver that ended or was killed (the board keeps its
# last pulse otherwise).
# Never teleop here: the pilot takes every teleop message as a live human.
stop_topics:
  - {topic: /cmd_car, type: car}
nodes:
  - name: camera
    node: camera
    parameters:
      source: /dev/video0  # a USB camera; a Pi CSI camera: picamera2
      camera: donkey_160x120  # the size the pilot was trained on
      output: raw
    remap: {image_raw: /camera/image_raw, camera_info: /camera/camera_info}
  - name: gamepad
    node: gamepad
    parameters:
      preset: ps3  # or ps4, xbox, f710, or custom with mapping: FILE
      device: /dev/input/event0  # yours: `edgedrive teleop gamepad` lists the devices
      cmd_type: car
      topic: teleop  # the pilot's human input and heartbeat
      rate: 50.0
      deadman: lefttrigger  # L2: released, the car stops in every mode
      mode_buttons: dpdown,dpleft,dpup  # user, local_angle, local
      pilot_node: pilot  # the mode buttons set its mode parameter
      # Stopped (E-stop, deadman, device gone): nothing on teleop, so the pilot's heartbeat
      # stops it in every mode (a zero would count as a live human in local).
      silent_on_stop: true
      # E-stop now, not when the heartbeat lapses: True here while E-stopped, the deadman
      # released or the pad gone (std_msgs/Bool, transient local).
      estop_topic: /estop/gamepad
      estop_any_stop: true
  - name: pilot
    node: pilot
    parameters:
      model: runs/pilot/pilot.onnx
      cmd_type: car
      mode: local_angle  # the pilot steers, the human's throttle (the safest pilot mode)
      ai_throttle_mult: 1.0  # local: the pilot's throttle times this
      max_throttle: 0.5  # |throttle| limit in every mode; raise it once the car behaves
      teleop_required: true
      teleop_timeout: 0.25  # s: 12 gamepad ticks; the fallback stop for a silent or dead pad
      # Stop inputs (True: zero at once, held until that topic says False): the pad's, the
      # drive page's (edgedrive drive --ros) and /estop for your own button.
      estop_topics: /estop,/estop/gamepad,/estop/web
      image_timeout: 0.25
      # With a lidar on /scan, the collision monitor in front of cmd_car:
      # collision_profile: front_sector
    # A JPEG camera: remap image_raw/compressed to /camera/image_raw/compressed instead.
    remap: {image_raw: /camera/image_raw}
  - name: car_driver
    node: car_driver
    parameters:
      calibration: car.yaml  # the absolute path of yours (`edgedrive calibrate car`)
      cmd_timeout: 0.25  # s without a command -> neutral
      # The same stop inputs as the pilot: an E-stop reaches the board even if the pilot hangs.
      estop_topics: /estop,/estop/gamepad,/estop/web
    remap: {cmd_car: /cmd_car}
