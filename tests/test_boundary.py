"""The robot-side core (perception, control and the modules they share) imports nothing from the
simulator, the data tools, rosbags or torch."""

from __future__ import annotations

import json
import subprocess
import sys

FORBIDDEN = ("edgedrive.sim", "edgedrive.data", "rosbags", "torch", "torchvision")

_PROBE = """
import importlib, json, pkgutil, sys
import edgedrive.perception, edgedrive.control
import edgedrive.camera, edgedrive.geometry, edgedrive.messages, edgedrive.signs, edgedrive.types
names = []
for pkg in (edgedrive.perception, edgedrive.control):
    for info in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
        importlib.import_module(info.name)
        names.append(info.name)
print(json.dumps({"imported": names, "modules": sorted(sys.modules)}))
"""


def test_perception_and_control_import_no_sim_data_rosbags_or_torch():
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, timeout=120
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert "edgedrive.control.sign_controller" in result["imported"]
    assert "edgedrive.perception.line" in result["imported"]
    leaked = [
        m for m in result["modules"] if any(m == f or m.startswith(f + ".") for f in FORBIDDEN)
    ]
    assert leaked == []
