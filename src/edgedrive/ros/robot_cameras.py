"""Camera profiles of the seed robots that edgedrive's simulator has no profile for.

``jetbot_224`` (a JetBot's 224x224 CSI camera) and ``oakd_preview`` (a TurtleBot 4's OAK-D
preview) live beside the launch profiles (``ros/cameras/``); :func:`load_robot_camera` takes
them by name and everything :func:`edgedrive.camera.load_camera` takes (its built-in names,
a YAML file or URL). The camera node, the line follower and the sim bridge resolve their
``camera`` parameter through it, so one name means one camera everywhere.
"""

from __future__ import annotations

from pathlib import Path

from edgedrive.camera import CAMERA_PROFILES, CameraSpec, load_camera
from edgedrive.config import ConfigError, load_model

ROBOT_CAMERA_DIR = Path(__file__).resolve().parent / "cameras"
ROBOT_CAMERAS = ("jetbot_224", "oakd_preview")


def camera_source(name_or_path: str) -> str:
    """What :func:`edgedrive.camera.load_camera` takes for ``name_or_path``: a robot camera's
    file path, or the name or path itself."""
    name = str(name_or_path)
    if name in ROBOT_CAMERAS:
        return str(ROBOT_CAMERA_DIR / f"{name}.yaml")
    return name


def load_robot_camera(name_or_path: str) -> CameraSpec:
    """A camera profile: a robot camera (:data:`ROBOT_CAMERAS`), a built-in one, or a file;
    ConfigError listing both sets of names for an unknown one."""
    name = str(name_or_path)
    if name in ROBOT_CAMERAS:
        return load_model(CameraSpec, ROBOT_CAMERA_DIR / f"{name}.yaml")
    try:
        return load_camera(name)
    except ConfigError as err:
        if "unknown camera" not in str(err):
            raise
        raise ConfigError(
            f"unknown camera {name!r}: give a YAML path or URL, or one of "
            f"{', '.join((*CAMERA_PROFILES, *ROBOT_CAMERAS))}"
        ) from None
