"""Robot hardware without ROS: camera sources, motor drivers and their calibration files.

Each device is a plain class (a camera yields stamped frames; an actuator takes a command and has
``stop()``); the nodes in ``edgedrive.ros.nodes`` only wire them to topics, and tests drive them
through fakes that speak the device's own protocol (registers, frames).
"""
