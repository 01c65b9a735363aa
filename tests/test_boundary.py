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


def _imports(path) -> set[str]:
    """Every module an edgedrive source file imports, absolute names (function-level too)."""
    import ast

    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


def _offenders(below: str, forbidden: tuple[str, ...]) -> list[str]:
    from pathlib import Path

    src = Path(__file__).resolve().parents[1] / "src" / "edgedrive"
    return [
        f"{p.relative_to(src)} imports {m}"
        for p in sorted((src / below).rglob("*.py") if below else src.rglob("*.py"))
        for m in sorted(_imports(p))
        if any(m == f or m.startswith(f + ".") for f in forbidden)
        and not (not below and p.relative_to(src).parts[0] in ("cli", "__main__.py"))
    ]


def test_no_library_module_imports_the_cli():
    """argparse code lives in edgedrive.cli; the library raises and returns."""
    assert _offenders("", ("edgedrive.cli",)) == []


def test_the_hardware_drivers_import_no_ros_sim_or_training():
    """Cameras and motor drivers are plain classes; the nodes in edgedrive.ros wire them."""
    forbidden = ("rclpy", "edgedrive.ros", "edgedrive.sim", "edgedrive.learn", "torch")
    assert _offenders("hardware", forbidden) == []
