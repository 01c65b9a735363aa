# A generic two-axis drive command (seed 001's Command2D): x is throttle, y is steering, both
# in [-1, 1] (x > 0 drives forward, y > 0 turns left).
std_msgs/Header header
float64 x
float64 y
