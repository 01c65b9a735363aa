"""Run every benchmark in this folder, one after another, each with the inputs it needs.

    .venv/bin/python benchmarks/run_all.py               # all of them (about an hour on 2 cores)
    .venv/bin/python benchmarks/run_all.py --only sim,line_pipeline
    .venv/bin/python benchmarks/run_all.py --list

Scripts that need a model or a run folder get one made here first (random-weight line models,
a one-epoch pilot run on a short simulated drive); the ROS benchmarks run inside
tools/loopback-only, as their own docstrings ask. Prints each script's figures as it goes, then a
table of exit codes and wall times. A script this table does not know is run without arguments,
so a new benchmark is never left out silently.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
EDGEDRIVE = [sys.executable, "-m", "edgedrive"]


@dataclass(frozen=True)
class Bench:
    """How to run one script: its arguments ({work} is a scratch folder, {pilot_run} a
    `train pilot` run made on demand), and whether it talks DDS."""

    args: tuple[str, ...] = ()
    ros: bool = False
    needs_pilot_run: bool = False


BENCHES: dict[str, Bench] = {
    "bench_line_pipeline.py": Bench(("--make-random-models", "{work}/line_models")),
    "bench_pilot_kernels.py": Bench(
        ("{pilot_run}", "--out", "{work}/pilot_kernels"), needs_pilot_run=True
    ),
    "bench_pilot_archs.py": Bench(("--out", "{work}/pilot_archs")),
    "bench_drivers.py": Bench(ros=True),
    "bench_ros_latency.py": Bench(ros=True),
    "bench_ros_record.py": Bench(ros=True),
    "bench_predict_service.py": Bench(ros=True),
    "bench_check_robot.py": Bench(ros=True),
}


def short(name: str) -> str:
    return name.removeprefix("bench_").removesuffix(".py")


def make_pilot_run(work: Path) -> Path:
    """A one-epoch pilot trained on a 20-s simulated Donkey drive: inputs for the pilot benchmarks."""
    run = work / "pilot_run"
    if (run / "model.pt").is_file():
        return run
    steps = [
        [*EDGEDRIVE, "record", "--world", "oval", "--robot", "donkey", "--camera", "donkey_160x120"]
        + ["--duration", "20", "--out", str(work / "bag")],
        [*EDGEDRIVE, "dataset", "build", str(work / "bag"), "--task", "drive"]
        + ["--out", str(work / "drive_ds")],
        [*EDGEDRIVE, "train", "pilot", "--data", str(work / "drive_ds"), "--epochs", "1"]
        + ["--out", str(run)],
    ]
    for cmd in steps:
        print("+", " ".join(cmd[2:]), flush=True)
        subprocess.run(cmd, check=True, cwd=REPO)
    return run


def command(script: Path, bench: Bench, work: Path, pilot_run: Path | None) -> list[str]:
    fields = {"work": str(work), "pilot_run": str(pilot_run or "")}
    cmd = [sys.executable, str(script), *(a.format(**fields) for a in bench.args)]
    if bench.ros and os.environ.get("EDGEDRIVE_LOOPBACK_ONLY") != "1":
        cmd = [str(REPO / "tools" / "loopback-only"), *cmd]
    return cmd


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated names (sim, line_pipeline, ...) to run")
    ap.add_argument("--list", action="store_true", help="print the scripts and their commands")
    ap.add_argument("--work", type=Path, help="scratch folder (default: a temporary one)")
    a = ap.parse_args(argv)

    scripts = sorted(HERE.glob("bench_*.py"))
    if a.only:
        wanted = {n.strip() for n in a.only.split(",") if n.strip()}
        unknown = wanted - {short(s.name) for s in scripts}
        if unknown:
            known = ", ".join(short(s.name) for s in scripts)
            ap.error(f"--only: no benchmark named {', '.join(sorted(unknown))} (known: {known})")
        scripts = [s for s in scripts if short(s.name) in wanted]
    with tempfile.TemporaryDirectory(prefix="edgedrive-bench-") as tmp:
        work = a.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        if a.list:
            for s in scripts:
                b = BENCHES.get(s.name, Bench())
                run = work / "pilot_run" if b.needs_pilot_run else None
                print(" ".join(command(s, b, work, run)))
            return 0
        results: list[tuple[str, int, float]] = []
        pilot_run: Path | None = None
        for script in scripts:
            bench = BENCHES.get(script.name, Bench())
            print(f"\n=== {script.name} ===", flush=True)
            t0 = time.monotonic()
            try:
                if bench.needs_pilot_run and pilot_run is None:
                    pilot_run = make_pilot_run(work)
                code = subprocess.run(command(script, bench, work, pilot_run), cwd=REPO).returncode
            except subprocess.CalledProcessError as err:
                print(f"{script.name}: preparing its inputs failed: {err}", flush=True)
                code = err.returncode or 1
            results.append((script.name, code, time.monotonic() - t0))
    print("\nbenchmark                      exit   wall s")
    for name, code, wall in results:
        print(f"{name:<30} {code:>4} {wall:>8.0f}")
    failed = [n for n, c, _ in results if c != 0]
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
