"""Camera profiles live in one place: every one is a file in ``src/edgedrive/cameras/`` named in
``CAMERA_PROFILES`` and loaded by ``edgedrive.camera.load_camera`` without ROS.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from edgedrive.camera import CAMERA_DIR, CAMERA_PROFILES, load_camera
from edgedrive.config import ConfigError

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "edgedrive"
ROBOT_CAMERAS = {"jetbot_224": (224, 224), "oakd_preview": (250, 250)}


def test_every_profile_file_is_listed_and_every_listed_name_has_its_file():
    assert sorted(p.stem for p in CAMERA_DIR.glob("*.yaml")) == sorted(CAMERA_PROFILES)
    for name in CAMERA_PROFILES:
        assert load_camera(name).name == name


def _looks_like_a_camera(path: Path) -> bool:
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return isinstance(data, dict) and {"width", "height", "fx", "fy"} <= set(data)


def test_no_camera_profile_lives_anywhere_else_in_the_package():
    assert not (PACKAGE / "ros" / "cameras").exists()
    elsewhere = [
        str(p.relative_to(PACKAGE))
        for p in sorted(PACKAGE.rglob("*.yaml"))
        if p.parent != CAMERA_DIR and _looks_like_a_camera(p)
    ]
    assert elsewhere == []


def test_the_robot_cameras_load_without_ros():
    # rclpy and edgedrive.ros made unimportable: load_camera needs neither.
    code = (
        "import json, sys\n"
        "sys.modules['rclpy'] = None\n"
        "sys.modules['edgedrive.ros'] = None\n"
        "from edgedrive.camera import load_camera\n"
        f"names = {sorted(ROBOT_CAMERAS)!r}\n"
        "print(json.dumps({n: [load_camera(n).width, load_camera(n).height] for n in names}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got == {n: list(size) for n, size in ROBOT_CAMERAS.items()}


def test_an_unknown_camera_names_every_profile():
    with pytest.raises(ConfigError, match="unknown camera 'jetbot'") as err:
        load_camera("jetbot")
    assert all(name in str(err.value) for name in CAMERA_PROFILES)
