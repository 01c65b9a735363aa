# A car-like command (Donkey convention), both values in [-1, 1].
std_msgs/Header header
float64 steering  # > 0 turns left (counter-clockwise)
float64 throttle  # > 0 drives forward
