"""Simulator speed: frames per second of render + step on one core, expert driving,
randomization on (the `mixed` condition: texture, lighting, shadows, noise, blur).

    .venv/bin/python benchmarks/bench_sim.py [--seconds 5] [--repeats 5]

Baseline: PyBullet's CPU renderer (TinyRenderer) rendering the same camera size, measured in the
same run when `pybullet` is importable; otherwise the figures measured on this kind of machine
(DESIGN.md: about 9 frames/s at 960x544 and 75 at 224x224) are used and labelled as such.
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2

from edgedrive.camera import CameraSpec, load_camera
from edgedrive.sim.expert import PurePursuitExpert
from edgedrive.sim.simulator import Simulator

PYBULLET_REFERENCE_FPS = {(960, 544): 9.0, (224, 224): 75.0}


def camera_for(w: int, h: int) -> CameraSpec:
    base = load_camera("originbot_x3")
    if (w, h) == (base.width, base.height):
        return base
    scale = w / base.width
    return base.model_copy(
        update={"width": w, "height": h, "fx": base.fx * scale, "fy": base.fy * scale}
    )


def fps_edgedrive(w: int, h: int, seconds: float, condition: str, rows=None) -> float:
    sim = Simulator(
        "test_track", camera=camera_for(w, h), condition=condition, seed=1, render_rows=rows
    )
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        obs = sim.step(expert.step(obs, obs.stamp))
        n += 1
    return n / (time.perf_counter() - t0)


def fps_pybullet(w: int, h: int, seconds: float) -> float | None:
    try:
        import pybullet as p
    except ImportError:
        return None
    cid = p.connect(p.DIRECT)
    plane = p.createCollisionShape(p.GEOM_PLANE)
    p.createMultiBody(0, plane)
    view = p.computeViewMatrix([0, 0, 0.12], [1, 0, -0.22], [0, 0, 1])
    proj = p.computeProjectionMatrixFOV(48.8, w / h, 0.01, 20)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        p.getCameraImage(w, h, view, proj, renderer=p.ER_TINY_RENDERER)
        p.stepSimulation()
        n += 1
    p.disconnect(cid)
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="per repeat")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--condition", default="mixed")
    a = ap.parse_args()
    cv2.setNumThreads(1)  # one core, as the target is stated
    print(f"simulator: render + step on one core, expert driving, condition {a.condition!r}")
    print(
        f"{'size':>9} | {'edgedrive fps (median)':>22} | {'baseline fps':>22} | {'ratio':>6} | target"
    )
    for w, h in [(960, 544), (224, 224)]:
        ours = statistics.median(
            fps_edgedrive(w, h, a.seconds, a.condition) for _ in range(a.repeats)
        )
        pb = fps_pybullet(w, h, min(a.seconds, 2.0))
        base, src = (
            (pb, "PyBullet, this run")
            if pb
            else (PYBULLET_REFERENCE_FPS[(w, h)], "PyBullet, DESIGN.md")
        )
        ratio = ours / base
        print(
            f"{w}x{h:<5} | {ours:22.0f} | {base:9.1f} {src:>12} | {ratio:5.1f}x | >= 20x {'met' if ratio >= 20 else 'MISSED'}"
        )
    crop = statistics.median(
        fps_edgedrive(960, 544, a.seconds, a.condition, rows=(160, 384)) for _ in range(a.repeats)
    )
    print(f"960x544, crop rows only (what the line follower reads): {crop:.0f} fps")
    # Where the time goes at 960x544.
    sim = Simulator("test_track", condition=a.condition, seed=1)
    expert = PurePursuitExpert(sim.path, sim.robot_spec)
    obs = sim.reset()
    t_render = t_rest = 0.0
    for _ in range(300):
        t0 = time.perf_counter()
        cmd = expert.step(obs, obs.stamp)
        sim.robot.step(cmd, sim.dt)
        t1 = time.perf_counter()
        sim.renderer.render(tuple(sim.robot.pose), 0.0)
        t2 = time.perf_counter()
        obs = sim.step(cmd)
        t_render += t2 - t1
        t_rest += (time.perf_counter() - t2) + (t1 - t0)
    print(
        f"at 960x544 per frame: render {1e3 * t_render / 300:.2f} ms; a full step "
        f"(render + lidar + ground truth + expert) {1e3 * t_rest / 300:.2f} ms"
    )


if __name__ == "__main__":
    main()
