# The OriginBot X3 line follower's law (profile originbot_x3, also accepted as "seed"):
# angular.z = -(x - 480) / 300 rad/s, linear.x = 0.1 m/s, where x is
# the line point's column in the 960x544 frame (px). The three constants are read from
# edgedrive/contract.py (ORIGINBOT_CENTER_X_PX, ORIGINBOT_GAIN_DIVISOR_PX, ORIGINBOT_LINEAR_X)
# so they live in one place; to experiment, override them here:
#   center_x_px: image column that means "straight ahead" (px)
#   gain_divisor_px: pixels of offset per rad/s of turn rate (px per rad/s)
#   linear_x_m_s: constant forward speed (m/s)
# A lost or non-finite line estimate stops the robot (the original had no lost-line handling).
kind: originbot  # older files say kind: seed, still read
