"""Episodes per second: the local process pool against Ray tasks on this machine.

Two kinds of episode: ``record`` (a short simulator bag each, ``record --episodes``) and
``eval`` (one closed-loop ``eval line`` run each: the threshold baseline, one lap of the oval,
a seed per run). Ray runs locally on 127.0.0.1 with the dashboard off; its start-up is timed
apart from the episodes. Ray's servers listen on every interface (docs/scaling.md): run this
under tools/loopback-only.

    tools/loopback-only .venv/bin/python benchmarks/bench_scale_episodes.py --episodes 8
    tools/loopback-only .venv/bin/python benchmarks/bench_scale_episodes.py --kind eval
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--duration", type=float, default=2.0, help="simulated s per episode")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--kind", choices=["record", "eval"], default="record")
    a = p.parse_args()
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if a.kind == "eval":
        bench_eval(a)
        return
    from edgedrive.data.record_config import RecordConfig
    from edgedrive.episodes import loopback_only
    from edgedrive.scale import Placement, episode_grid, ray_session, record_episodes

    cfg = RecordConfig(world="oval", duration_s=a.duration)
    eps = episode_grid(["oval"], ["nominal"], range(a.episodes))
    print(f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
          f"{a.episodes} episodes of {a.duration:g} s simulated, {a.jobs} at once")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        local = record_episodes(Path(tmp) / "local", cfg, eps, Placement("local", a.jobs))
        t_local = time.perf_counter() - t0
        if not loopback_only():
            print(f"local pool: {t_local:.1f} s, {a.episodes / t_local:.2f} episodes/s")
            print("ray: skipped (Ray listens on every interface; run under tools/loopback-only)")
            return
        t0 = time.perf_counter()
        with ray_session(None, num_cpus=a.jobs):
            t_start = time.perf_counter() - t0
            t1 = time.perf_counter()
            ray = record_episodes(Path(tmp) / "ray", cfg, eps, Placement("ray", a.jobs))
            t_ray = time.perf_counter() - t1
        t_stop = time.perf_counter() - t0 - t_start - t_ray
    same = [x["digest"] for x in local] == [x["digest"] for x in ray]
    print(
        f"local pool: {t_local:.1f} s, {a.episodes / t_local:.2f} episodes/s (pool start included)"
    )
    print(f"ray tasks:  {t_ray:.1f} s, {a.episodes / t_ray:.2f} episodes/s "
          f"(+ {t_start:.1f} s to start Ray, {t_stop:.1f} s to stop it)")  # fmt: skip
    print(f"same bags (message digests): {same}")


def bench_eval(a: argparse.Namespace) -> None:
    """Closed-loop runs (eval line's run_task, what `eval line` hands either engine)."""
    from edgedrive.episodes import loopback_only
    from edgedrive.eval.line_eval import run_task, tuned_threshold
    from edgedrive.scale import Placement, ray_session, run_episodes
    from edgedrive.sim.world import load_world

    world = load_world("oval")
    thr = tuned_threshold(world, 0)
    runs = [dict(world=world, model="threshold", condition="nominal", controller="pursuit",
                 laps=1, seed=s, threshold=thr) for s in range(a.episodes)]  # fmt: skip
    load = os.getloadavg()[0]
    print(f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
          f"{load:.1f}; {a.episodes} eval runs (oval, 1 lap, threshold), {a.jobs} at once")  # fmt: skip
    t0 = time.perf_counter()
    local = run_episodes(run_task, runs, Placement("local", a.jobs))
    t_local = time.perf_counter() - t0
    sim_s = sum(r.sim_time_s for r, _ in local)
    print(f"local pool: {t_local:.1f} s, {a.episodes / t_local:.2f} episodes/s "
          f"({sim_s:.0f} s simulated; pool start included)")  # fmt: skip
    if not loopback_only():
        print("ray: skipped (Ray listens on every interface; run under tools/loopback-only)")
        return
    t0 = time.perf_counter()
    with ray_session(None, num_cpus=a.jobs):
        t_start = time.perf_counter() - t0
        t1 = time.perf_counter()
        ray = run_episodes(run_task, runs, Placement("ray", a.jobs))
        t_ray = time.perf_counter() - t1
    t_stop = time.perf_counter() - t0 - t_start - t_ray
    print(f"ray tasks:  {t_ray:.1f} s, {a.episodes / t_ray:.2f} episodes/s "
          f"(+ {t_start:.1f} s to start Ray, {t_stop:.1f} s to stop it)")  # fmt: skip
    drop = ("wall_time_s", "perception_fps")
    same = [{k: v for k, v in r.to_dict().items() if k not in drop} for r, _ in local] == [
        {k: v for k, v in r.to_dict().items() if k not in drop} for r, _ in ray
    ]
    print(f"same figures (every simulated one): {same}; load now {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
