"""The robot-only install on ARM64 CPU kernels (a Raspberry Pi's, a Jetson's, an RDK X3's),
emulated: the line follower's core, the pilot and the car driver give the same answers there.

The emulated aarch64 Python (../shared/tools/arm64-python, root) gets the robot-side wheels
only (numpy, onnxruntime, OpenCV, pyyaml, pydantic, smbus2: no torch, no ROS) in an
ARM64_ROOT of its own; `make test` sets it up before entering the loopback-only namespace.
Emulated timings mean nothing: this is about exactness.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnx")

from onnx import helper  # noqa: E402

import kernel_paths  # noqa: E402
from onnx_models import random_init, save_pooled_classifier  # noqa: E402
from pilot_models import line_pilot  # noqa: E402

pytestmark = pytest.mark.kernels

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
#: The robot-only install's wheels, beside numpy and onnxruntime (the tool's own).
ROBOT_WHEELS = "opencv-python-headless pyyaml pydantic smbus2"
ROBOT_ROOT = Path(os.environ.get("ARM64_ROBOT_ROOT", "/tmp/arm64-robot"))


def _unavailable() -> str | None:
    tool = kernel_paths.ARM64_TOOL
    if not tool.is_file():
        return f"{tool} not found (a clone without ../shared/ beside it)"
    if os.geteuid() != 0:
        return "the emulated ARM64 Python needs root (unshare -m, mount, apt-get)"
    probe = "import cv2, numpy, onnxruntime, pydantic, yaml, smbus2"
    env = {**os.environ, "ARM64_ROOT": str(ROBOT_ROOT), "EXTRA_WHEELS": ROBOT_WHEELS}
    try:
        subprocess.run([str(tool), "-c", probe], check=True, capture_output=True,
                       timeout=kernel_paths.SETUP_TIMEOUT_S, env=env)  # fmt: skip
    except (OSError, subprocess.SubprocessError) as err:
        tail = (getattr(err, "stderr", b"") or b"")[-300:].decode(errors="replace")
        return f"the ARM64 robot Python ({ROBOT_ROOT}) could not be set up: {err} {tail}"
    return None


def _line_model(path: Path) -> Path:
    init = random_init(np.random.default_rng(3))
    inits = [init("w1", (8, 3, 5, 5), 0.2), init("b1", (8,), 0.1),
             init("w2", (16, 8, 3, 3), 0.2), init("b2", (16,), 0.1),
             init("wf", (2, 16), 0.3), init("bf", (2,), 0.0)]  # fmt: skip
    body = [
        helper.make_node("Conv", ["input", "w1", "b1"], ["c1"], strides=[2, 2], pads=[2] * 4),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=[1] * 4),
        helper.make_node("Relu", ["c2"], ["r2"]),
    ]
    return save_pooled_classifier(path, "line", body, "r2", inits, 64, opset=13, ir=8)


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, dict]:
    if platform.machine() != "x86_64":
        pytest.skip("compares this x86_64 machine with emulated ARM64")
    reason = _unavailable()
    if reason:
        pytest.skip(reason)
    work = tmp_path_factory.mktemp("arm64-robot")
    _line_model(work / "line.onnx")
    line_pilot(work / "pilot.onnx")
    rng = np.random.default_rng(0)
    frames = {}
    for i in range(4):
        f = rng.integers(60, 200, (544, 960, 3), dtype=np.uint8)
        f[:, 200 + 150 * i : 240 + 150 * i] = 20  # a dark line, moving right
        frames[f"f{i}"] = f
    np.savez(work / "frames.npz", **frames)
    script = [str(HERE / "arm64_robot_check.py"), str(work)]
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    subprocess.run([sys.executable, *script], check=True, env=env, timeout=120)
    arm_env = {**env, "ARM64_ROOT": str(ROBOT_ROOT), "EXTRA_WHEELS": ROBOT_WHEELS}
    done = subprocess.run([str(kernel_paths.ARM64_TOOL), *script], env=arm_env,
                          capture_output=True, text=True, timeout=kernel_paths.RUN_TIMEOUT_S)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return {m: json.loads((work / f"{m}.json").read_text()) for m in ("x86_64", "aarch64")}


def test_the_line_follower_core_sees_and_steers_the_same_on_arm64(results):
    x86, arm = results["x86_64"], results["aarch64"]
    assert arm["machine"] == "aarch64"
    # FP32 on other kernels: the same point to far under a pixel, the same command.
    assert np.allclose(arm["points"], x86["points"], atol=1e-3, equal_nan=True)
    assert np.allclose(arm["twists"], x86["twists"], atol=1e-5)
    assert any(abs(w) > 0.01 for _, w in x86["twists"])  # the commands steer: a real check


def test_the_pilot_steers_the_same_on_arm64(results):
    # Normalised steering in [-1, 1]: FP32 sums in another order differ by about 1e-5.
    assert np.allclose(results["aarch64"]["steering"], results["x86_64"]["steering"], atol=1e-4)


def test_the_car_driver_writes_the_same_registers_on_arm64(results):
    x86, arm = results["x86_64"], results["aarch64"]
    assert arm["pulses"] == x86["pulses"] and arm["counts"] == x86["counts"]
    assert any(c > 0 for c in x86["counts"].values())  # the NaN command was refused, counted
