"""The edgedrive nodes, by the name ``edgedrive node NAME`` and launch profiles use."""

from __future__ import annotations

import importlib
from typing import Any

from edgedrive.config import ConfigError

# name -> "module:Class" (a NodeAdapter subclass); imported only when run.
NODES: dict[str, str] = {
    "collision_monitor": "edgedrive.ros.nodes.collision_monitor:CollisionMonitorNode",
    "sign_controller": "edgedrive.ros.nodes.sign_controller:SignControllerNode",
    "sign_detector": "edgedrive.ros.nodes.sign_detector:SignDetectorNode",
    "line_follower": "edgedrive.ros.nodes.line_follower:LineFollowerNode",
    "sim_bridge": "edgedrive.ros.nodes.sim_bridge:SimBridgeNode",
    "teleop_keyboard": "edgedrive.ros.nodes.teleop_keyboard:TeleopKeyboardNode",
    "gamepad": "edgedrive.ros.nodes.gamepad:GamepadNode",
    "pilot": "edgedrive.ros.nodes.pilot:PilotNode",
    "predict_service": "edgedrive.ros.nodes.predict_service:PredictServiceNode",
    "car_driver": "edgedrive.ros.nodes.car_driver:CarDriverNode",
    "diff_driver": "edgedrive.ros.nodes.diff_driver:DiffDriverNode",
    "camera": "edgedrive.ros.nodes.camera:CameraNode",
    "view_bridge": "edgedrive.ros.nodes.view_bridge:ViewBridgeNode",
}


def resolve(name: str) -> Any:
    """The NodeAdapter class of an edgedrive node name, or of ``module:Class``."""
    target = NODES.get(name, name)
    if ":" not in target:
        known = ", ".join(sorted(NODES)) or "none yet"
        raise ConfigError(f"node {name!r}: not an edgedrive node ({known}) nor module:Class")
    module, _, cls = target.partition(":")
    try:
        obj = getattr(importlib.import_module(module), cls)
    except (ImportError, AttributeError) as err:
        raise ConfigError(f"node {name!r}: cannot load {target} ({err})") from None
    return obj
