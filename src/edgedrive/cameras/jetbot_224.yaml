# A JetBot's camera (an IMX219 module on the CSI port) as the JetBot examples read it: 224x224
# frames, scaled from the sensor's 3280x2464 (4:3 squeezed to 1:1), at 30 Hz; low on the front
# of the chassis, pitched down by about 40 degrees so that the line crop sees only floor. The lens is
# treated as a pinhole of about 90 degrees across: measure yours (`edgedrive calibrate camera`)
# and the mounting, and give that file instead.
name: jetbot_224
width: 224
height: 224
fx: 112.0
fy: 112.0
height_m: 0.10
pitch_deg: 40.0
x_m: 0.05
rate_hz: 30.0
encoding: bgr8
