cmake_minimum_required(VERSION 3.16)
project(irobot_create_msgs)

# The subset of iRobot's irobot_create_msgs that edgedrive subscribes to, wire-compatible with
# the Create 3's own (same package, type names, fields and types, so DDS matches them). Not on
# PyPI, so built here like edgedrive_msgs; on a TurtleBot 4 use the robot's own package instead.
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/HazardDetection.msg"
  "msg/HazardDetectionVector.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
