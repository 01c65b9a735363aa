"""`world from-photos` on 4 photos: its time (median of --repeats) and its accuracy; with
--drive, the fast line model trained on the reconstruction drives the original world.

    nice .venv/bin/python benchmarks/bench_world_photos.py [--repeats 3] [--out runs/bench_wp]
    nice .venv/bin/python benchmarks/bench_world_photos.py --drive   # long: the line demo

The original ("truth") world: a 3.2 x 2.4 m wood floor with an 18 cm ArUco marker printed at its
centre and a 6 m loop of dark tape; the photos: the simulator's renderer through a 1280x960
pinhole phone camera (fx 1000 px) held 1.3 m up, pitched down 45 degrees, from 4 sides.
Baseline in the same run: decoding the 4 photos and finding the marker in them (the part of the
job no method can skip). Targets: under 60 s on 2 cores; the line within 2 cm (mean and max);
--drive: 5/5 laps and mean cross-track error <= 3 cm on the original world.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from edgedrive.sim import floor_photos as fp
from edgedrive.sim.world import load_world

MARKER = fp.MarkerSpec("aruco", 0.18)


def truth_world(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / "floor.png"), fp.floor_with_marker((3.2, 2.4), 0.002, MARKER, (0, 0)))
    t = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    wps = [[round(1.1 * math.cos(a) + 0.15 * math.cos(3 * a), 4), round(0.75 * math.sin(a), 4)]
           for a in t]  # fmt: skip
    world = {
        "name": "truth",
        "floor": {"size": [3.2, 2.4], "image": "floor.png", "image_resolution": 0.002},
        "line": {"waypoints": wps, "width": 0.02, "color": [25, 25, 25]},
    }
    (folder / "world.yaml").write_text(yaml.safe_dump(world, sort_keys=False))
    return folder / "world.yaml"


def photos(world_yaml: Path, folder: Path) -> list[Path]:
    world = load_world(world_yaml)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(4):
        yaw = k * math.pi / 2 + 0.3
        pose = (-1.4 * math.cos(yaw), -1.4 * math.sin(yaw), yaw)
        img = fp.render_photo(world, pose, 1.3, 45, seed=k)
        p = folder / f"photo{k}.jpg"
        cv2.imwrite(str(p), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
        out.append(p)
    return out


def line_error(truth_yaml: Path, rec: fp.Reconstruction) -> tuple[float, float]:
    """Mean and max distance (m) between the reconstructed and the true path, both ways."""
    true = load_world(truth_yaml).path.points
    got = load_world(rec.world_yaml).path.points - np.array(rec.marker_xy)

    def to_poly(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        b2 = np.vstack([b, b[:1]])
        p0, seg = b2[:-1], np.diff(b2, axis=0)
        t = np.clip(((a[:, None] - p0[None]) * seg[None]).sum(-1) / (seg**2).sum(-1), 0, 1)
        return np.hypot(*(p0[None] + t[..., None] * seg[None] - a[:, None]).transpose(2, 0, 1)).min(
            1
        )

    d = np.concatenate([to_poly(got[::2], true), to_poly(true[::2], got)])
    return float(d.mean()), float(d.max())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="runs/bench_world_photos")
    ap.add_argument("--drive", action="store_true", help="also train on it and drive the truth")
    a = ap.parse_args()
    out = Path(a.out).resolve()
    truth = truth_world(out / "truth")
    shots = photos(truth, out / "photos")
    base, full, cpu = [], [], []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        for p in shots:
            fp.detect_markers(cv2.imread(str(p)), MARKER)
        base.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), time.process_time()
        rec = fp.world_from_photos([out / "photos"], MARKER, out / "recon")
        full.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)  # both cores' CPU time: less hostage to the load
    mean_e, max_e = line_error(truth, rec)
    load = os.getloadavg()[0]
    print(f"world from-photos, 4 photos 1280x960: median {statistics.median(full):.1f} s "
          f"(of {a.repeats}), CPU {statistics.median(cpu):.1f} s; baseline decode + marker search {statistics.median(base):.2f} s; "
          f"load {load:.1f} on {os.cpu_count()} cores")  # fmt: skip
    print(f"line vs truth: mean {100 * mean_e:.2f} cm, max {100 * max_e:.2f} cm "
          f"(target 2 cm); {rec.summary()['line']}")  # fmt: skip
    result = {"seconds_median": statistics.median(full), "cpu_s_median": statistics.median(cpu), "baseline_s": statistics.median(base),
              "line_mean_m": mean_e, "line_max_m": max_e, "load": load}  # fmt: skip
    if a.drive:
        result["drive"] = drive(out, rec, truth)
    (out / "bench.json").write_text(json.dumps(result, indent=2, default=str))


def drive(out: Path, rec: fp.Reconstruction, truth: Path) -> dict:
    """The line demo's pipeline, trained on the reconstruction, evaluated on the truth."""
    from edgedrive.pipelines.line_demo import DemoPlan, run_demo

    os.chdir(out)  # the demo names its bags after the world argument: keep it relative
    plan = DemoPlan(
        train_worlds=(os.path.relpath(rec.world_yaml, out),),
        eval_world=os.path.relpath(truth, out),
        laps=5,
        eval_conditions=("nominal",),
    )
    t0 = time.perf_counter()
    s = run_demo(out / "demo", plan, jobs=2)
    runs = [r for r in s["runs"] if r["model"] != "threshold"]
    for r in s["runs"]:
        print(f"drive {r['model']}: {r['laps_completed']}/{r['laps_attempted']} laps, cte mean "
              f"{100 * r['mean_cross_track_error_m']:.2f} cm ({r['condition']})")  # fmt: skip
    print(f"--drive took {time.perf_counter() - t0:.0f} s")
    return {"runs": runs, "seconds": time.perf_counter() - t0}


if __name__ == "__main__":
    main()
