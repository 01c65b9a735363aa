# A DualShock 3 (Sony PLAYSTATION(R)3 Controller) under Linux's hid-sony driver; the
# Donkey write-up's mapping.
# The write-up read ROS 1 joy's ps3joy layout: axis 3 (right stick up) throttle, axis 0 (left stick
# left) steering, button 9 (R2) new session, 11 (R1) start recording, 10 (L1) stop. In the
# canonical order those are righty, leftx, righttrigger, rightshoulder and leftshoulder.
name: ps3
description: DualShock 3 (hid-sony); the Donkey write-up's sticks and recording buttons
device_names: ["PLAYSTATION(R)3"]
axes: {ABS_X: leftx, ABS_Y: lefty, ABS_RX: rightx, ABS_RY: righty, ABS_Z: lefttrigger, ABS_RZ: righttrigger}
buttons:
  BTN_SOUTH: a          # cross
  BTN_EAST: b           # circle
  BTN_WEST: x           # square
  BTN_NORTH: y          # triangle
  BTN_SELECT: back
  BTN_MODE: guide       # PS
  BTN_START: start
  BTN_THUMBL: leftstick
  BTN_THUMBR: rightstick
  BTN_TL: leftshoulder  # L1
  BTN_TR: rightshoulder # R1
  BTN_DPAD_UP: dpup
  BTN_DPAD_DOWN: dpdown
  BTN_DPAD_LEFT: dpleft
  BTN_DPAD_RIGHT: dpright
hat: false              # the DualShock 3's d-pad is four buttons
ignore: [BTN_TL2, BTN_TR2]  # digital copies of the analog triggers
steering: leftx
throttle: righty
estop: b
estop_release: start
actions:
  righttrigger: new_session
  rightshoulder: record_start
  leftshoulder: record_stop
