# A Donkey car's camera (the Donkey write-up's): DonkeyCar's default 160x120 frames (a wide-angle
# Raspberry Pi camera) at 20 Hz, DonkeyCar's loop rate, on a mast above the front axle and
# pitched down so that the floor from about 0.3 m ahead to the horizon is in view.
name: donkey_160x120
width: 160
height: 120
fx: 95.0
fy: 95.0
height_m: 0.16
pitch_deg: 22.0
x_m: 0.08
rate_hz: 20.0
encoding: bgr8
