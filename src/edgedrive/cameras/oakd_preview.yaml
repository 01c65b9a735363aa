# A TurtleBot 4's OAK-D (Pro or Lite) RGB preview stream, /oakd/rgb/preview/image_raw: 250x250
# frames (the turtlebot4 package's preview size) of the 69-degree-wide colour camera, at 15 Hz,
# on the top plate about 0.24 m above the floor. The stock bracket holds the camera level; a
# line follower needs the floor in its crop, so this profile assumes it tilted down by 40
# degrees. Measure your camera's tilt and height, and give that file instead.
name: oakd_preview
width: 250
height: 250
fx: 182.0
fy: 182.0
height_m: 0.24
pitch_deg: 40.0
x_m: -0.02
rate_hz: 15.0
encoding: bgr8
