"""``edgedrive check robot PROFILE``: is this robot ready for the profile, before it drives?

Run on the robot, or a PC on its network. What a launch profile (:mod:`edgedrive.ros.launch`)
needs from the robot's own drivers is worked out from its nodes (:func:`~edgedrive.ros.check.needs.node_ports`: the
topics each edgedrive node takes and sends, under the profile's remaps and namespaces): a topic
a node takes that no node of the profile sends is the robot's to publish; a motor command that
no node of the profile takes is the robot's to take. Then, one PASS/FAIL line each:

* **topics**: each is published (or, a command topic, taken) with its type (a Twist sent where
  the robot listens for TwistStamped is named, with the ``cmd_type`` to set), at its rate (half
  the camera profile's ``rate_hz`` for frames, ``1 / timeout`` of the node that stops without
  it), and with no gap longer than that node's timeout;
* **camera**: the frames have the size of the node's camera profile, and ``camera_info`` beside
  them is there with that size and intrinsics (fx, fy, cx, cy) within a tolerance;
* **stamps**: the header stamps are within tolerance of this machine's clock (the simulated
  ``/clock`` under ``use_sim_time``): behind by at most ``stamp_tolerance_s``, ahead by at
  most the consuming node's ``future_tolerance`` (it drops frames stamped further ahead);
* **models**: each node's ONNX model loads and its stored self-check
  (:mod:`edgedrive.perception.selfcheck`) passes on this CPU;
* **dry run**: the profile's nodes run with the motor drivers left out and every motor command
  topic remapped under :data:`DRY_RUN_NS`; a few commands are printed, and nothing of ours
  publishes on a motor topic.

Modules: :mod:`~edgedrive.ros.check.needs` (what the profile needs) and
:mod:`~edgedrive.ros.check.verdicts` (stats to PASS/FAIL lines) need no ROS;
:mod:`~edgedrive.ros.check.probe` and :mod:`~edgedrive.ros.check.dry_run` measure over DDS
(rclpy started through :func:`edgedrive.ros.context.ros_context`);
:mod:`~edgedrive.ros.check.run` is the whole check.
"""
