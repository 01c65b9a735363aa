"""The older home of the ``jetbot_224`` and ``oakd_preview`` camera profiles: an alias.

Every camera profile is now one of :data:`edgedrive.camera.CAMERA_PROFILES`
(``src/edgedrive/cameras/``), loaded by :func:`edgedrive.camera.load_camera` without ROS. These
names stay so that code written against this module keeps working; new code uses
:mod:`edgedrive.camera`.
"""

from __future__ import annotations

from edgedrive.camera import CAMERA_DIR, CameraSpec, load_camera

#: Where the robot cameras' files are (the one profile folder).
ROBOT_CAMERA_DIR = CAMERA_DIR
#: The profiles that used to live here.
ROBOT_CAMERAS = ("jetbot_224", "oakd_preview")


def camera_source(name_or_path: str) -> str:
    """``name_or_path`` as given: :func:`~edgedrive.camera.load_camera` takes every profile's
    name now."""
    return str(name_or_path)


def load_robot_camera(name_or_path: str) -> CameraSpec:
    """:func:`edgedrive.camera.load_camera`."""
    return load_camera(name_or_path)
