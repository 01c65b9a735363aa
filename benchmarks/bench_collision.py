"""Time the collision monitor per 720-beam scan: the front_sector profile and the 4-zone profile.

Each timed step is one ``update_scan`` plus one ``filter`` (what a 10 Hz control loop does per
scan). The baseline is a straightforward per-beam Python loop computing the same zone counts and
the same approach-zone time to collision; both are run here, on the same scans, and must agree.

    .venv/bin/python benchmarks/bench_collision.py [--scans 400] [--baseline-scans 10]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from collections import Counter

import numpy as np

from edgedrive.control.collision import (
    ApproachZone,
    CircleShape,
    CollisionConfig,
    CollisionMonitor,
    PolygonShape,
    SectorShape,
    load_collision_config,
)
from edgedrive.types import LaserScan, Twist

N_BEAMS = 720
CMD = Twist(0.3, 0.4)


def make_scans(k: int, seed: int = 0) -> list[LaserScan]:
    """Scans of a 2 x 3 m room with a few posts near the robot and some invalid returns."""
    rng = np.random.default_rng(seed)
    inc = 2 * math.pi / N_BEAMS
    ang = np.arange(N_BEAMS) * inc
    scans = []
    for i in range(k):
        # Distance to the walls of a box room around the lidar.
        c, s = np.abs(np.cos(ang)), np.abs(np.sin(ang))
        with np.errstate(divide="ignore"):
            r = np.minimum(np.where(c > 0, 1.5 / c, np.inf), np.where(s > 0, 1.0 / s, np.inf))
        r = r + rng.normal(0.0, 0.01, N_BEAMS)
        for _ in range(3):
            centre = rng.integers(0, N_BEAMS)
            r[max(0, centre - 8) : centre + 8] = rng.uniform(0.25, 0.8)
        r[rng.random(N_BEAMS) < 0.03] = np.nan
        r[rng.random(N_BEAMS) < 0.03] = np.inf
        scans.append(LaserScan(0.1 * i, 0.0, ang[-1], inc, 0.12, 12.0, r))
    return scans


# ----------------------------------------------------------------------------- loop baseline


def _inside(shape, x: float, y: float) -> bool:
    if isinstance(shape, CircleShape):
        cx, cy = shape.center_m
        return (x - cx) ** 2 + (y - cy) ** 2 <= shape.radius_m**2
    if isinstance(shape, SectorShape):
        d = math.hypot(x, y)
        a = (math.atan2(y, x) - math.radians(shape.angle_min_deg)) % (2 * math.pi)
        width = math.radians(shape.angle_max_deg - shape.angle_min_deg)
        return shape.range_min_m <= d <= shape.range_max_m and a <= width
    assert isinstance(shape, PolygonShape)
    inside = False
    v = shape.points_m
    for i in range(len(v)):
        (x1, y1), (x2, y2) = v[i], v[(i + 1) % len(v)]
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def loop_baseline(cfg: CollisionConfig, scan: LaserScan, cmd: Twist):
    """Per-beam Python: zone counts and approach times to collision for one scan."""
    mx, my, yaw = cfg.lidar.x_m, cfg.lidar.y_m, math.radians(cfg.lidar.yaw_deg)
    pts = []
    for i, r in enumerate(scan.ranges):
        if not (math.isfinite(r) and scan.range_min <= r <= scan.range_max):
            continue
        a = scan.angle_min + i * scan.angle_increment + yaw
        pts.append((mx + r * math.cos(a), my + r * math.sin(a)))
    counts, ttcs = {}, {}
    for z in cfg.zones:
        if not isinstance(z, ApproachZone):
            counts[z.name] = sum(_inside(z.shape, x, y) for x, y in pts)
            continue
        ttcs[z.name] = None
        n = math.ceil(z.time_before_collision_s / z.simulation_time_step_s - 1e-9)
        v, w = cmd.linear_x, cmd.angular_z
        for k in range(n + 1):
            t = min(k * z.simulation_time_step_s, z.time_before_collision_s)
            th = w * t
            if abs(w) > 1e-9:
                rx, ry = v / w * math.sin(th), v / w * (1 - math.cos(th))
            else:
                rx, ry = v * t, 0.0
            c, s = math.cos(th), math.sin(th)
            hits = 0
            for x, y in pts:
                dx, dy = x - rx, y - ry
                hits += _inside(z.shape, c * dx + s * dy, c * dy - s * dx)
            if hits >= z.min_points:
                ttcs[z.name] = t
                break
    return counts, ttcs


# ----------------------------------------------------------------------------- timing


def time_monitor(cfg: CollisionConfig, scans: list[LaserScan]) -> tuple[float, Counter[str]]:
    mon = CollisionMonitor(cfg)
    times = []
    actions: Counter[str] = Counter()
    for scan in scans:
        t0 = time.perf_counter()
        mon.update_scan(scan)
        verdict = mon.step(CMD, scan.stamp)
        times.append(time.perf_counter() - t0)
        actions[verdict.action] += 1
    return statistics.median(times[5:] if len(times) > 10 else times), actions


def time_baseline(cfg: CollisionConfig, scans: list[LaserScan]) -> float:
    mon = CollisionMonitor(cfg)
    times = []
    for scan in scans:
        t0 = time.perf_counter()
        counts, ttcs = loop_baseline(cfg, scan, CMD)
        times.append(time.perf_counter() - t0)
        # The vectorized monitor must agree with the loop on every scan.
        rep = mon.update_scan(scan)
        assert rep.zone_counts == counts, (rep.zone_counts, counts)
        for z in cfg.zones:
            if isinstance(z, ApproachZone):
                got = mon.time_to_collision(z, CMD)
                assert (got is None) == (ttcs[z.name] is None), (got, ttcs[z.name])
                assert got is None or abs(got - ttcs[z.name]) < 1e-9
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=400)
    ap.add_argument("--baseline-scans", type=int, default=10)
    args = ap.parse_args()
    scans = make_scans(args.scans)
    print(f"collision monitor, {N_BEAMS} beams per scan, command {CMD}")
    print(f"{'profile':<12} {'zones':>5} {'vectorized ms':>14} {'loop ms':>9} {'speed-up':>9}")
    for name in ("front_sector", "zones"):
        cfg = load_collision_config(name)
        vec, actions = time_monitor(cfg, scans)
        loop = time_baseline(cfg, scans[: args.baseline_scans])
        print(
            f"{name:<12} {len(cfg.zones):>5} {vec * 1e3:>14.3f} {loop * 1e3:>9.2f}"
            f" {loop / vec:>8.0f}x   verdicts: {dict(actions)}"
        )


if __name__ == "__main__":
    main()
