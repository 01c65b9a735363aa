"""The robot-side core on this process's CPU: the body of tests/test_arm64_robot.py.

    python arm64_robot_check.py WORK

WORK holds line.onnx, pilot.onnx and frames.npz (BGR uint8 frames); writes WORK/<machine>.json
with the line follower's points and commands, the pilot's outputs and the car driver's pulse
registers. It imports only the robot-only install (numpy, onnxruntime, OpenCV, pyyaml,
pydantic; edgedrive from PYTHONPATH), so it runs under the emulated ARM64 Python too.
"""

import json
import platform
import sys
from pathlib import Path

import cv2
import numpy as np

from edgedrive.control.line import load_line_controller
from edgedrive.hardware.motors.calibration import default_calibration
from edgedrive.hardware.motors.car import CarDriver
from edgedrive.hardware.motors.pca9685 import PCA9685
from edgedrive.hardware.motors.sim_board import SimBus
from edgedrive.perception.line import OnnxLineDetector
from edgedrive.perception.pilot import PilotDriver
from edgedrive.types import CarCommand, Image

ADDR = 0x40
COMMANDS = [(0.0, 0.0), (0.5, 0.3), (-1.0, 1.0), (0.25, -0.5), (float("nan"), 0.2), (0.0, 0.0)]


def main(work: Path) -> None:
    with np.load(work / "frames.npz", allow_pickle=False) as z:
        frames = [z[k] for k in sorted(z.files)]
    # min_confidence 0: every point steers, so the commands compare on every frame.
    det = OnnxLineDetector(work / "line.onnx", min_confidence=0.0, selfcheck="off")
    ctrl = load_line_controller("originbot_x3")  # the OriginBot law: every point steers
    points, twists = [], []
    for i, f in enumerate(frames):
        est = det.detect(Image(stamp=0.1 * i, data=f, encoding="bgr8"))
        points.append([est.x_px, est.y_px, est.confidence, est.xn, est.yn])
        tw = ctrl.step(est, 0.1 * i)
        twists.append([tw.linear_x, tw.angular_z])
    pilot = PilotDriver(work / "pilot.onnx", selfcheck="off")
    # The pilot's camera is the Donkey's 160x120: the same frames, resized to it.
    steering = [pilot.predict(cv2.resize(f, (160, 120), interpolation=cv2.INTER_AREA)).steering
                for f in frames]  # fmt: skip
    bus = SimBus(addresses=[ADDR])
    cal = default_calibration("car")
    car = CarDriver(cal, PCA9685(bus, ADDR, sleep=lambda s: None))
    car.start(0.0)
    pulses = []
    for k, (s, t) in enumerate(COMMANDS):
        car.command(CarCommand(s, t), 10.0 + k)
        pulses.append(
            [bus.pulse(ADDR, cal.steering.channel), bus.pulse(ADDR, cal.throttle.channel)]
        )
    out = {
        "machine": platform.machine(),
        "points": points,
        "twists": twists,
        "steering": steering,
        "pulses": pulses,
        "counts": dict(car.counts),
    }
    (work / f"{platform.machine()}.json").write_text(json.dumps(out))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
