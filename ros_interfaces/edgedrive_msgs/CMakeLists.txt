cmake_minimum_required(VERSION 3.16)
project(edgedrive_msgs)

# Built by tools/build-msgs with plain cmake against the ROS 2 Jazzy wheels in a Python venv
# (CMAKE_PREFIX_PATH = the venv), or by colcon in a ROS 2 workspace; the sources are the same.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CarCommand.msg"
  "msg/GroundTruth.msg"
  "msg/SignDetection.msg"
  "msg/SignDetections.msg"
  "msg/Command2D.msg"
  "srv/PredictCommand.srv"
  "action/RotateAngle.action"
  DEPENDENCIES std_msgs sensor_msgs geometry_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
