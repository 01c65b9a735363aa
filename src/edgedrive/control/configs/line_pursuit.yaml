# Pure-pursuit line follower (edgedrive.control.line.PdLineController with steering: pursuit).
# The line point is back-projected onto the floor with the camera model, and the robot drives the
# arc through it: w = v * 2 y / (x^2 + y^2), plus kd * d(y)/dt to damp the weave. Units are in
# the key names.
kind: pd
steering: pursuit
camera: originbot_x3           # camera profile name or YAML path (intrinsics and mounting)

focal_length_px: 600.0         # used by the bearing-based speed factor only
principal_x_px: null
kp_rad_s_per_rad: 0.0          # unused by pursuit steering
kd_rad_s_per_rad_s: 0.5        # rad/s per (m/s) of lateral-offset rate
derivative_tau_s: 0.1

# Speed: the arc's curvature limits it to sqrt(a_lat / |curvature|), then the confidence scales
# it between min and max.
max_linear_m_s: 0.3
min_linear_m_s: 0.05
max_lateral_accel_m_s2: 0.35
slow_bearing_rad: 0.6
slow_bearing_rate_rad_s: 1.0
min_confidence: 0.3

max_angular_rad_s: 2.0
max_linear_accel_m_s2: 0.5
max_linear_decel_m_s2: 1.0
max_angular_accel_rad_s2: 8.0

nominal_dt_s: 0.0333
max_dt_s: 0.2

lost_frames_to_stop: 5
hold_decay_per_frame: 0.7
