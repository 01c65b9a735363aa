"""The saved Foxglove layout for the view's channels (``edgedrive view --layout FILE``).

It is built here rather than shipped as a file, so it always names the topics of
:data:`edgedrive.view.channels.TOPICS`. The format is the one Foxglove exports and imports
(Layouts -> Import from file): ``configById`` (each panel's settings, by a ``Type!id`` name),
``layout`` (the panels' arrangement: a tree of ``first`` / ``second`` splits), and empty
``globalVariables`` and ``userNodes``. Panels: the camera with the line and sign annotations;
a top-down 3D view (map, scan, driven path, the monitor's zones, following the robot); the
commands before and after the collision monitor as a plot; the monitor's action as an
indicator and its state; the diagnostics.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from edgedrive.view.channels import BASE_FRAME, MAP_FRAME, TOPICS

CAMERA = "Image!edgedrive-camera"
SCENE = "3D!edgedrive-map"
COMMANDS = "Plot!edgedrive-commands"
MONITOR = "Indicator!edgedrive-monitor"
STATE = "RawMessages!edgedrive-monitor"
DIAGNOSTICS = "RawMessages!edgedrive-diagnostics"


def _split(first: Any, second: Any, direction: str, percent: float) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": percent}


def _series(path: str, label: str, color: str) -> dict[str, Any]:
    return {
        "value": path, "enabled": True, "label": label, "color": color,
        "timestampMethod": "receiveTime",
    }  # fmt: skip


def layout() -> dict[str, Any]:
    """The layout as a JSON-ready dict."""
    t = TOPICS
    config: dict[str, Any] = {
        CAMERA: {
            "title": "camera: line crop and point, signs",
            "imageMode": {
                "imageTopic": t["camera"],
                "annotations": {t["line"]: {"visible": True}, t["signs"]: {"visible": True}},
            },
        },
        SCENE: {
            "title": "map (top down): scan, path, collision zones",
            "followTf": BASE_FRAME,
            "followMode": "follow-position",
            "cameraState": {
                "distance": 5.0,
                "perspective": False,
                "phi": 0.0,
                "thetaOffset": 90.0,
                "target": [0, 0, 0],
                "targetOffset": [0, 0, 0],
                "targetOrientation": [0, 0, 0, 1],
                "fovy": 45,
                "near": 0.01,
                "far": 100,
            },  # fmt: skip
            "transforms": {},
            "layers": {},
            "topics": {
                t["map"]: {"visible": True},
                t["scan"]: {
                    "visible": True,
                    "pointSize": 4,
                    "colorMode": "flat",
                    "flatColor": "#ff3b30",
                },  # fmt: skip
                t["path"]: {
                    "visible": True,
                    "type": "line",
                    "lineWidth": 0.02,
                    "gradient": ["#1e90ffff", "#1e90ffff"],
                },  # fmt: skip
                t["zones"]: {"visible": True},
                t["odom"]: {"visible": True},
            },
            "fixedFrame": MAP_FRAME,
        },
        COMMANDS: {
            "title": "commands: into and out of the collision monitor",
            "paths": [
                _series(f"{t['cmd_in']}.linear_x", "in linear_x (m/s)", "#1e90ff"),
                _series(f"{t['cmd_out']}.linear_x", "out linear_x (m/s)", "#ff9500"),
                _series(f"{t['cmd_in']}.angular_z", "in angular_z (rad/s)", "#5ac8fa"),
                _series(f"{t['cmd_out']}.angular_z", "out angular_z (rad/s)", "#ffcc00"),
            ],
            "showLegend": True,
            "legendDisplay": "floating",
            "xAxisVal": "timestamp",
            "followingViewWidth": 20,
        },
        MONITOR: {
            "title": "collision monitor",
            "path": f"{t['monitor']}.action",
            "style": "background",
            "rules": [
                {"operator": "=", "rawValue": "none", "color": "#34c759", "label": "clear"},
                {"operator": "=", "rawValue": "stop", "color": "#ff3b30", "label": "STOP"},
                {
                    "operator": "=",
                    "rawValue": "timeout",
                    "color": "#ff3b30",
                    "label": "STOP: stale scan",
                },
                {
                    "operator": "=",
                    "rawValue": "no_scan",
                    "color": "#ff3b30",
                    "label": "STOP: no scan",
                },
                {
                    "operator": "=",
                    "rawValue": "bad_scan",
                    "color": "#ff3b30",
                    "label": "STOP: bad scan",
                },
                {
                    "operator": "=",
                    "rawValue": "invalid_cmd",
                    "color": "#ff3b30",
                    "label": "STOP: bad command",
                },
                {"operator": "=", "rawValue": "slowdown", "color": "#ff9500", "label": "slow down"},
                {"operator": "=", "rawValue": "limit", "color": "#ffcc00", "label": "limited"},
                {"operator": "=", "rawValue": "approach", "color": "#1e90ff", "label": "approach"},
            ],  # fmt: skip
            "fallbackColor": "#8e8e93",
            "fallbackLabel": "no state",
        },
        STATE: {"title": "monitor state", "topicPath": t["monitor"], "expansion": "all"},
        DIAGNOSTICS: {"title": "diagnostics", "topicPath": t["diagnostics"], "expansion": "all"},
    }
    left = _split(CAMERA, SCENE, "column", 50)
    monitor = _split(MONITOR, STATE, "column", 25)
    right = _split(COMMANDS, _split(monitor, DIAGNOSTICS, "row", 50), "column", 45)
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split(left, right, "row", 55),
    }


def write_layout(path: str | Path) -> Path:
    """Write the layout JSON to ``path`` (a file; its folder must exist); the path."""
    p = Path(path)
    p.write_text(json.dumps(layout(), indent=2) + "\n", encoding="utf-8")
    return p
