# An OriginBot (RDK X3 on TROS Humble), the OriginBot line follower: the line follower on the MIPI camera's 960x544 NV12 frames with the original's controller gains, Twist on /cmd_vel. Also loads as robot-line. docs/robots.md, "OriginBot".
# The robot's own drivers provide (started with TROS, not here):
#   - mipi_cam (hobot_mipi_cam) publishing sensor_msgs/Image, encoding nv12, 960x544, on
#     /image_raw (io_method: ros; the shared-memory /hbmem_img is TROS-only and not read here);
#   - originbot_base taking geometry_msgs/Twist on /cmd_vel.
# A node that dies: a zero Twist on /cmd_vel.
stop_topics:
  - {topic: /cmd_vel, type: twist}
nodes:
  - name: line_follower
    node: line_follower
    parameters:
      model: threshold  # or your ONNX line model (`edgedrive export line`)
      camera: originbot_x3  # 960x544, the OriginBot crop rows 160..384
      controller: originbot_x3  # the OriginBot law: angular.z = -(x - 480) / 300, 0.1 m/s
      cmd_type: twist
      image_timeout: 0.25  # s without a frame -> zero Twist
      image_qos: sensor  # mipi_cam publishes best effort
    remap: {image_raw: /image_raw, cmd_vel: /cmd_vel}
