"""Pilot architectures side by side: val error after a short training, ONNX Runtime latency.

Records expert drives (pure pursuit on ground truth) of the Donkey car in the simulator (train: oval and figure8 under four
lighting conditions; val: a fifth condition, sessions never trained on), builds the drive
dataset, trains each architecture for --epochs, exports FP32 and INT8, and measures:

* val steering MAE / P95 (normalised units) of the kept epoch;
* ONNX Runtime median latency of the network alone, batch 1, 1 thread (FP32 and INT8);
* PilotDriver.predict median on a 160x120 frame (preprocessing + FP32 network), 1 thread.

    .venv/bin/python benchmarks/bench_pilot_archs.py --out runs/bench_pilot --epochs 8
    ... --set flip=true --set loss=smooth_l1    # the simulator recipe `demo pilot` trains with

Writes results.json and results.md under --out. The figures in docs/pilot.md come from it.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

TRAIN = [("oval", "nominal"), ("oval", "warm"), ("figure8", "cool"), ("figure8", "textured")]
VAL = [("oval", "noisy"), ("figure8", "noisy")]


def _dataset(out: Path, duration: float) -> Path:
    from edgedrive.data.build import BuildOptions, build_from_bags
    from edgedrive.sim.record import RecordConfig, record_sim

    ds = out / "ds"
    if (ds / "dataset.json").is_file():
        return ds
    bags, split = [], {}
    for i, (world, cond) in enumerate(TRAIN + VAL):
        name = f"{'train' if i < len(TRAIN) else 'val'}{i}_{world}_{cond}"
        cfg = RecordConfig(world=world, robot="donkey", camera="donkey_160x120",
                           driver="expert", duration_s=duration, condition=cond, seed=i)  # fmt: skip
        record_sim(out / "bags" / name, cfg, progress=False)
        bags.append(out / "bags" / name)
        split[name] = "train" if i < len(TRAIN) else "val"
    build_from_bags(
        bags,
        ds,
        options=BuildOptions(split_overrides=split),
        task="drive",
        progress=False,
        overwrite=True,
    )
    return ds


def _predict_ms(model: Path, runs: int = 200) -> float:
    import numpy as np

    from edgedrive.perception.pilot import PilotDriver

    drv = PilotDriver(model, threads=1)
    frame = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    for _ in range(10):
        drv.predict(frame)
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        drv.predict(frame)
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", default="runs/bench_pilot")
    p.add_argument(
        "--archs",
        default="fast,donkey,donkey_categorical,pilotnet,resnet18",
        help="comma list; fast@WxH trains fast at another input size",
    )
    p.add_argument("--epochs", type=int, default=8)
    p.add_argument(
        "--resnet18-epochs",
        "--seed-epochs",
        dest="resnet18_epochs",
        type=int,
        default=2,
        help="epochs of the slow resnet18 arch (older flag: --seed-epochs)",
    )
    p.add_argument("--train-seed", type=int, default=0, help="TrainPilotConfig.seed")
    p.add_argument("--duration", type=float, default=30.0, help="simulated s per session")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a TrainPilotConfig field for every run, e.g. --set flip=true --set "
        "loss=smooth_l1 (the simulator recipe of `demo pilot`); repeatable",
    )
    a = p.parse_args()
    import yaml

    bad = [kv for kv in a.set if "=" not in kv]
    if bad:
        p.error(f"--set {bad[0]!r}: expected KEY=VALUE")
    overrides = {k: yaml.safe_load(v) for k, v in (kv.split("=", 1) for kv in a.set)}

    from edgedrive.learn.runtime import configure_threads

    configure_threads()
    from edgedrive.learn.latency import latency_ms
    from edgedrive.learn.pilot.config import PILOT_ARCH_ALIASES, TrainPilotConfig
    from edgedrive.learn.pilot.quantize import PilotInt8GateError
    from edgedrive.learn.pilot.steps import export_pilot, train_pilot

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = _dataset(out, a.duration)
    # Rows of an earlier call on the same --out are kept unless this call reruns them.
    prev = out / "results.json"
    rows = json.loads(prev.read_text())["rows"] if prev.is_file() else []
    rows = [r for r in rows if r["arch"] not in a.archs.split(",")]
    for name in a.archs.split(","):
        arch, _, size = name.partition("@")
        input_size = tuple(int(v) for v in size.split("x")) if size else None
        run = out / name.replace("@", "_")
        arch = PILOT_ARCH_ALIASES.get(arch, arch)  # "seed": the older name of resnet18
        epochs = a.resnet18_epochs if arch == "resnet18" else a.epochs
        t0 = time.perf_counter()
        cfg = TrainPilotConfig(
            data=[str(ds)], arch=arch, epochs=epochs, input_size=input_size, seed=a.train_seed,
            **overrides,
        )  # fmt: skip
        m = train_pilot(cfg, run, progress=False)
        train_s = time.perf_counter() - t0
        try:
            int8 = export_pilot(run, run / "pilot.onnx", int8=True, latency_runs=0)
            int8_ms = round(latency_ms(int8, 1, 200), 3)
        except PilotInt8GateError as err:  # reported, not hidden: the row says rejected
            int8_ms = f"rejected ({err.report.drift})"
        b = m["best"]
        rows.append({
            "arch": name,
            "input": f"{m['spec']['edgedrive.pilot.input_width']}x"
                     f"{m['spec']['edgedrive.pilot.input_height']}",
            "epochs": len(m["epochs"]),
            "train_s": round(train_s, 1),
            "val_steering_mae": round(b["val_steering_mae"], 4),
            "val_steering_p95": round(b["val_steering_p95"], 4),
            "val_throttle_mae": round(b.get("val_throttle_mae", float("nan")), 4),
            "fp32_ms_1t": round(latency_ms(run / "pilot.onnx", 1, 200), 3),
            "int8_ms_1t": int8_ms,
            "predict_ms_1t": round(_predict_ms(run / "pilot.onnx"), 3),
            "n_train": m["n_train"],
            "n_val": m["n_val"],
            "notes": m["notes"],
        })  # fmt: skip
        print(json.dumps(rows[-1]), flush=True)
    res = {"cpu": platform.processor() or platform.machine(), "rows": rows, "args": vars(a)}
    (out / "results.json").write_text(json.dumps(res, indent=2), encoding="utf-8")
    head = ("| arch | input | epochs | train s | val steering MAE | P95 | throttle MAE | "
            "FP32 ms | INT8 ms | predict ms |")  # fmt: skip
    lines = [head, "|---" * 10 + "|"]
    for r in rows:
        lines.append(
            f"| {r['arch']} | {r['input']} | {r['epochs']} | {r['train_s']} | "
            f"{r['val_steering_mae']} | {r['val_steering_p95']} | {r['val_throttle_mae']} | "
            f"{r['fp32_ms_1t']} | {r['int8_ms_1t']} | {r['predict_ms_1t']} |"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
