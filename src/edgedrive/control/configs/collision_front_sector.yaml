# The TurtleBot 4 sign follower's lidar obstacle check as a collision-monitor profile (profile
# front_sector, also accepted as "seed"): one stop zone, a front sector.
# The original keeps beams 90..269 of a 0.5 deg lidar whose 0 deg points to the robot's right (the
# robot's front is the lidar's 90 deg), counts ranges <= 0.4 m and reports an obstacle when more
# than 3 are found on a scan (its debounce counter needs >= 1 such scan). Here that is written
# by angle: the lidar is mounted with yaw -90 deg and the zone is a +-45 deg sector in the
# robot frame, so any scan geometry (angle_min, angle_increment, beam count) gives the same zone.
profile: front_sector
lidar:
  x_m: 0.0          # lidar origin in the base frame (m); the original measures from the lidar itself
  y_m: 0.0
  yaw_deg: -90.0    # lidar x axis relative to base x axis (deg, counter-clockwise positive)
source_timeout_s: 0.5   # no scan for longer than this (s) -> stop (the original has no timeout)
negative_inf_as_point: false
zones:
  - name: front
    action: stop
    shape:
      type: sector
      angle_min_deg: -45.0
      angle_max_deg: 45.0
      range_max_m: 0.4
    min_points: 4        # the original: "more than 3" returns
    debounce_scans: 1    # consecutive scans with >= min_points before the flag goes up
    release_scans: 1     # consecutive clear scans before it goes down (the original resumes at once)
