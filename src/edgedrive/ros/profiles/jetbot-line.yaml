# A JetBot following a floor line: the camera node (the CSI camera through GStreamer, or a USB camera), the line follower on its 224x224 frames, and the diff driver on the motor HAT. docs/robots.md, "JetBot".
# Everything runs here: no robot driver is needed beyond the I2C bus (i2c-1) and the camera.
# Calibrate the motors first: `edgedrive calibrate diff jetbot.yaml` (docs/hardware.md).
# A node that dies: a zero Twist on /cmd_vel, and the launcher writes neutral (both motors
# coasting) to the motor HAT of a diff driver that ended or was killed.
stop_topics:
  - {topic: /cmd_vel, type: twist}
nodes:
  - name: camera
    node: camera
    parameters:
      # The CSI camera (needs an OpenCV built with GStreamer: JetPack's python3-opencv, not
      # PyPI's). A USB camera instead: source: /dev/video0
      source: "gst:nvarguscamerasrc ! video/x-raw(memory:NVMM),width=1640,height=1232,framerate=30/1 ! nvvidconv ! video/x-raw,width=224,height=224,format=BGRx ! videoconvert ! video/x-raw,format=BGR ! appsink drop=true max-buffers=1"
      camera: jetbot_224
      output: raw
    remap: {image_raw: /camera/image_raw, camera_info: /camera/camera_info}
  - name: line_follower
    node: line_follower
    parameters:
      model: threshold  # or an ONNX line model trained on 224x224 JetBot crops
      camera: jetbot_224
      controller: pursuit
      cmd_type: twist
      image_timeout: 0.25
      image_qos: sensor
    remap: {image_raw: /camera/image_raw, cmd_vel: /cmd_vel}
  - name: diff_driver
    node: diff_driver
    parameters:
      calibration: jetbot.yaml  # the absolute path of yours (`edgedrive calibrate diff`)
      cmd_type: auto  # takes Twist or TwistStamped, whichever /cmd_vel carries
      cmd_timeout: 0.25
    remap: {cmd_vel: /cmd_vel}
