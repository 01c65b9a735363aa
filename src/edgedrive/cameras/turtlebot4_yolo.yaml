# The TurtleBot 4 sign follower's camera: 300x150 frames for the YOLO-style sign detector,
# looking ahead (less pitch) so that signs on posts beside the path are in view. Also accepted
# as "seed002".
name: turtlebot4_yolo
width: 300
height: 150
fx: 190.0
fy: 190.0
height_m: 0.15
pitch_deg: 8.0
x_m: 0.08
rate_hz: 30.0
encoding: bgr8
