"""Wall time of ``edgedrive check robot`` against the simulator as the robot, next to the time
Python takes to start edgedrive's CLI at all.

Starts ``sim_bridge`` in real time as a JetBot-sized robot (224x224 frames and camera_info on
``/camera``, a base taking TwistStamped on ``/cmd_vel``), writes the robot profile the tests
use (a line follower on ``jetbot_224``, ``use_sim_time``), runs the check once to warm up (it
waits for the simulator), then ``--runs`` times each: ``--no-dry-run``, with the dry run, and
the baseline ``edgedrive check robot --help`` (interpreter start and the CLI's imports, nothing
else). Prints each median and what the check adds to the baseline.

Run it in a network namespace with only loopback, niced on a shared machine::

    tools/loopback-only nice .venv/bin/python benchmarks/bench_check_robot.py --runs 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

PROFILE = {
    "use_sim_time": True,
    "stop_topics": [{"topic": "/cmd_vel", "type": "twist_stamped"}],
    "nodes": [
        {
            "name": "line_follower",
            "node": "line_follower",
            "parameters": {
                "model": "threshold",
                "camera": "jetbot_224",
                "cmd_type": "twist_stamped",
                "image_timeout": 0.5,
            },
            "remap": {"image_raw": "/camera/image_raw", "cmd_vel": "/cmd_vel"},
        }
    ],
}
SIM = [
    "-p", "camera:=jetbot_224", "-p", "lockstep:=false", "-p", "wait_for_subscribers:=false",
    "-p", "cmd_type:=twist_stamped", "-p", "image_qos:=sensor",
    "-r", "image_raw:=/camera/image_raw", "-r", "camera_info:=/camera/camera_info",
]  # fmt: skip


def timed(cmd: list[str], env: dict[str, str]) -> tuple[float, int, str]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    return time.perf_counter() - t0, proc.returncode, proc.stdout


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--domain", type=int, default=77, help="ROS_DOMAIN_ID of the run")
    a = p.parse_args()
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env["ROS_DOMAIN_ID"] = str(a.domain)
    edgedrive = [sys.executable, "-m", "edgedrive.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        profile = Path(tmp) / "robot.yaml"
        profile.write_text(yaml.safe_dump(PROFILE))
        check = [*edgedrive, "check", "robot", str(profile), "--timeout", "30"]
        sim = subprocess.Popen(
            [*edgedrive, "node", "sim_bridge", "--ros-args", *SIM],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            _, code, out = timed([*check, "--no-dry-run"], env)  # warm-up: waits for the sim
            if code != 0:
                print(out)
                raise SystemExit("the warm-up check failed: see its lines above")
            rows = {
                "check robot --no-dry-run": [*check, "--no-dry-run"],
                "check robot (with dry run)": check,
                "baseline: check robot --help": [*edgedrive, "check", "robot", "--help"],
            }
            results = {}
            for name, cmd in rows.items():
                times = []
                for _ in range(a.runs):
                    t, code, out = timed(cmd, env)
                    if code != 0:
                        print(out)
                        raise SystemExit(f"{name}: exit {code}")
                    times.append(t)
                results[name] = statistics.median(times)
        finally:
            sim.terminate()
            sim.wait(timeout=30)
    print(f"load average {os.getloadavg()[0]:.1f}, {a.runs} runs each, medians:")
    base = results["baseline: check robot --help"]
    for name, t in results.items():
        extra = "" if name.startswith("baseline") else f"  (+{t - base:.1f} s over the baseline)"
        print(f"  {name:30s} {t:6.1f} s{extra}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
