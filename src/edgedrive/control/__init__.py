"""Control: line following, sign behaviour, collision monitoring (ROS-free, no torch).

One per-frame method: ``step(inputs..., now) -> command``, ``now`` the time in s. A line
controller's ``step(estimate, now)`` and the sign controller's ``step(detections, odom, base,
now=...)`` return a :class:`~edgedrive.types.Twist` (``cmd_vel_in``); the collision monitor's
``step(cmd, now)`` returns a :class:`~edgedrive.control.collision.Verdict` whose ``cmd`` goes to
the motors (``cmd_vel``). Nothing here imports the simulator or the data tools.
"""
