"""Training speed under three OpenMP wait policies, one job alone and two jobs side by side.

Usage::

    .venv/bin/python benchmarks/bench_omp_wait.py [--seconds 10] [--repeats 3]

``edgedrive.learn.runtime.configure_threads`` sets ``GOMP_SPINCOUNT=5000`` (on Linux, unless the user set
``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``): idle OpenMP threads spin that many times before they
sleep. This measures why. Each job is a fresh process that trains the sign detector's two
stages on random data (the work per step is that of real training): the one-class FCOS box
stage (batch 16, 300x150 px) and the crop classifier (batch 128, 32x32 px), with as many torch
threads as cores. Policies: ``passive`` (sleep at once), ``spin5000`` (the package default) and
``default`` (libgomp's own, 300000 spins, about 3 ms). "Two jobs" starts two processes at
once, as two trainings or a training beside a test run would be. Prints steps/s (median over
repeats, per job) and the ratio to ``passive`` measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

POLICIES = {
    "passive": {"OMP_WAIT_POLICY": "PASSIVE"},
    "spin5000": {"GOMP_SPINCOUNT": "5000"},
    "default": {"GOMP_SPINCOUNT": "300000"},
}


def _worker(seconds: float) -> None:
    import torch

    from bench_train_step import training_steps  # this folder is on sys.path

    torch.set_num_threads(os.cpu_count() or 1)
    box_step, clf_step = training_steps()

    def rate(step) -> float:
        for _ in range(3):  # warm-up: oneDNN picks its kernels on the first calls
            step(False)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            step(False)  # float32: the policies are compared on the same work
            n += 1
        return n / (time.perf_counter() - t0)

    print(json.dumps({"box": rate(box_step), "classifier": rate(clf_step)}), flush=True)


def _run(policy: str, jobs: int, seconds: float) -> list[dict[str, float]]:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "GOMP_SPINCOUNT")}
    env.update(POLICIES[policy])
    cmd = [sys.executable, __file__, "--worker", "--seconds", str(seconds)]
    procs = [subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True) for _ in range(jobs)]
    out = []
    for p in procs:
        stdout, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"bench_omp_wait: a {policy} worker failed (exit {p.returncode})")
        out.append(json.loads(stdout.strip().splitlines()[-1]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="timed seconds per stage")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        _worker(a.seconds)
        return
    results: dict[str, dict[str, float]] = {}
    for jobs in (1, 2):
        for policy in POLICIES:
            runs: dict[str, list[float]] = {"box": [], "classifier": []}
            for _ in range(a.repeats):
                for r in _run(policy, jobs, a.seconds):
                    for k in runs:
                        runs[k].append(r[k])
            results[f"{policy}, {jobs} job{'s' if jobs > 1 else ''}"] = {
                k: statistics.median(v) for k, v in runs.items()
            }
    print(f"{'steps/s per job (median)':28s} {'box stage':>16s} {'crop classifier':>18s}")
    for name, r in results.items():
        base = results[f"passive, {name.split(', ')[1]}"]
        print(
            f"{name:28s} {r['box']:7.2f} (x{r['box'] / base['box']:.2f})"
            f" {r['classifier']:9.2f} (x{r['classifier'] / base['classifier']:.2f})"
        )
    print(json.dumps({"cpu_count": os.cpu_count(), "seconds": a.seconds, **results}))


if __name__ == "__main__":
    main()
