# PD line follower (edgedrive.control.line.PdLineController). Units are in the key names.
kind: pd

# Camera: bearing of the line point = -atan((x - principal_x_px) / focal_length_px), rad, left
# positive (REP 103). 600 px is the horizontal focal length of the OriginBot camera as simulated
# (cameras/originbot_x3.yaml); set your calibrated fx. null principal point = image centre (480 px).
focal_length_px: 600.0
principal_x_px: null

# Turn rate w = kp * bearing + kd * d(bearing)/dt. kp = 2.0 equals the original's law for small
# offsets (1/300 rad/s per px = 2.0 rad/s per rad at 600 px focal length).
kp_rad_s_per_rad: 2.0
kd_rad_s_per_rad_s: 0.15
derivative_tau_s: 0.1          # low-pass time constant on d(bearing)/dt (s)

# Speed v = min + (max - min) * s_bearing * s_rate * s_confidence (each factor in [0, 1]).
max_linear_m_s: 0.25
min_linear_m_s: 0.05
slow_bearing_rad: 0.6          # bearing at which s_bearing reaches 0 (rad, ~34 deg)
slow_bearing_rate_rad_s: 1.0   # bearing rate that halves s_rate (rad/s)
min_confidence: 0.3            # below this an estimate counts as lost

# Limits.
max_angular_rad_s: 1.5
max_linear_accel_m_s2: 0.5
max_linear_decel_m_s2: 1.0
max_angular_accel_rad_s2: 6.0

# Time step used on the first frame, and the longest step the rate limits will use (s).
nominal_dt_s: 0.0333
max_dt_s: 0.2

# Lost line: hold the last command, scaled by hold_decay_per_frame each frame, for up to
# lost_frames_to_stop consecutive lost frames (5 frames = 0.17 s at 30 Hz); then stop.
lost_frames_to_stop: 5
hold_decay_per_frame: 0.7
