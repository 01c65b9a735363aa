# The sign course's behaviour with "close" decided by distance, not box width: the pinhole estimate
# d = fy_px * sign_height_m / box_height_px carries over to any camera once fy is set.
# Defaults: the simulator's turtlebot4_yolo camera (300x150 px, fy = 190 px) and its 0.10 m signs;
# at 0.42 m a sign's box is about 45 px high, where the original's width rule fires.
profile: camera
min_confidence: 0.6
confirm_frames: 2           # act on a class seen in 2 consecutive detector results (one misread frame does nothing)
default_speed_mps: 0.2
base_speed_mode: replace
rearm_after_s: 2.0
lost_timeout_s: 1.0
detections_timeout_s: 1.5
odometry_timeout_s: 0.5
turn:
  angular_speed_radps: 0.5
  min_angular_speed_radps: 0.1
  tolerance_deg: 2.0
  slow_zone_deg: 20.0
  timeout_s: 20.0
proximity:
  method: pinhole
  fy_px: 190.0               # camera focal length, vertical (px, at the detector's input size)
  sign_height_m: 0.10        # physical sign face height (m)
  trigger_distance_m: 0.42   # turn when the sign is this close (m, along the optical axis)
actions:
  bump:        {type: slow, speed_mps: 0.05, hold_after_lost_s: 2.0}
  left_turn:   {type: turn, angle_deg: 90}
  left_Uturn:  {type: turn, angle_deg: 180}
  right_turn:  {type: turn, angle_deg: -90}
  right_Uturn: {type: turn, angle_deg: -180}
  speed_10:    {type: speed, speed_mps: 0.1}
  speed_20:    {type: speed, speed_mps: 0.2}
  speed_30:    {type: speed, speed_mps: 0.35}
  stop:        {type: stop, hold_s: 3.0, trigger_distance_m: 0.47}
  straight:    {type: go}
