"""Camera calibration without ROS: boards, intrinsics and distortion, the camera's mount.

* :mod:`~edgedrive.calibration.boards`: a checkerboard or a ChArUco board (its squares and size
  in metres), found in an image, drawn for printing or for the simulator.
* :mod:`~edgedrive.calibration.intrinsics`: frames from any camera source, the collection
  feedback (coverage, blurred and duplicate frames), ``cv2.calibrateCamera`` (pinhole,
  radial-tangential) or ``cv2.fisheye.calibrate`` (equidistant), the per-frame errors and a
  picture of the residuals, written as a camera profile and a ROS camera_info YAML.
* :mod:`~edgedrive.calibration.mount`: one view of a board lying on the floor gives the
  camera's height, pitch and roll (and, from the board's measured place, x, y and yaw).
* :mod:`~edgedrive.calibration.synth`: boards rendered through a :class:`~edgedrive.camera.Camera`
  (its distortion included), for the tests and the benchmark.

``edgedrive calibrate camera`` and ``edgedrive calibrate mount`` are the command lines.
"""
