# Seed 002's camera: 300x150 frames for the sign detector, looking ahead (less pitch) so that signs
# on posts beside the path are in view.
name: seed002
width: 300
height: 150
fx: 190.0
fy: 190.0
height_m: 0.15
pitch_deg: 8.0
x_m: 0.08
rate_hz: 30.0
encoding: bgr8
