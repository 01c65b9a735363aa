# The TurtleBot 4 YOLO sign follower's behaviour (profile turtlebot4_yolo, also accepted as
# "seed"): "close" is a box width in px. Speeds in m/s, times in s, angles in deg (left =
# counter-clockwise positive), pixels of the detector's input image.
profile: turtlebot4_yolo
min_confidence: 0.6          # detections below this are ignored (counted in stats)
confirm_frames: 1            # the original acts on the first frame a sign is seen in
default_speed_mps: 0.2       # cruise speed at start and after "straight"
base_speed_mode: replace     # with a line follower: its arc, at the sign speed
rearm_after_s: 2.0           # a sign acted on is ignored until out of view this long
lost_timeout_s: 1.0          # an approached sign unseen this long -> give up, cruise on
detections_timeout_s: 1.5    # no detector result this long -> stop (the original's YOLO lags ~0.5 s)
odometry_timeout_s: 0.5      # odometry older than this -> stop
turn:
  angular_speed_radps: 0.5   # the original's RotateAngle max_rotation_speed
  min_angular_speed_radps: 0.1
  tolerance_deg: 2.0
  slow_zone_deg: 20.0        # ramp the rate down inside this much of the target
  timeout_s: 20.0
proximity:
  method: box_width
  close_width_px: 45         # the original's min_width: box at least this wide = close
actions:
  bump:        {type: slow, speed_mps: 0.05, hold_after_lost_s: 2.0}
  left_turn:   {type: turn, angle_deg: 90}
  left_Uturn:  {type: turn, angle_deg: 180}
  right_turn:  {type: turn, angle_deg: -90}
  right_Uturn: {type: turn, angle_deg: -180}
  speed_10:    {type: speed, speed_mps: 0.1}
  speed_20:    {type: speed, speed_mps: 0.2}
  speed_30:    {type: speed, speed_mps: 0.35}
  stop:        {type: stop, hold_s: 3.0, close_width_px: 40}   # the original stops at min_width - 5
  straight:    {type: go}
