# The OriginBot (RDK X3) line follower's camera: 960x544 bgr8 at 30 Hz (an F37 module scaled
# from 1080p), low on the front of the robot and pitched down so that the line-follower crop
# (rows 160..384) sees the floor from about 0.2 m to 0.8 m ahead. Also accepted as "seed000".
name: originbot_x3
width: 960
height: 544
fx: 600.0
fy: 600.0
height_m: 0.12
pitch_deg: 19.0
x_m: 0.06
rate_hz: 30.0
encoding: bgr8
