"""Pilots on real frames: each architecture trained on a real DonkeyCar tub, split by time.

Imports the tub with ``edgedrive dataset import donkey`` (the importer's time split: the
session's last ``--val-fraction`` of its time in val, after a gap), widens the gap to
``--gap-fraction`` of the session's time by leaving out the train frames just before the cut
(75 % train, 5 % gap, 20 % val by default, issue 30's split), keeps every ``--stride``-th
frame of each split (2 cores: the full tub is 3x the CPU time), then trains each ``--archs``
with the trainer's defaults and prints val steering MAE beside:

* the constant baselines: always the train split's mean steering, and always its median
  (a model trained on an L1-like loss that learns nothing predicts the median);
* DonkeyCar's own training of its default model (``default_n_linear(2)``, MSE, Adam 1e-3,
  batch 128, early stopping 5 with min delta 0.0005, the best epoch kept, frames scaled to
  0..1) on the same frames, run in DonkeyCar's own venv given with ``--donkey-python``:
  ``python3.11 -m venv /tmp/donkey-venv && /tmp/donkey-venv/bin/pip install donkeycar==5.3.0
  tensorflow-cpu && /tmp/donkey-venv/bin/pip install 'numpy>=2,<2.4'``. The second step
  overrides donkeycar's own ``numpy<2`` pin (pip warns): tensorflow-cpu 2.22's wheels need
  NumPy 2's C API, and building and fitting ``default_n_linear`` works with it. Without that
  venv the column is skipped and the reason printed. ``--archs ''`` runs that column alone.

    nice .venv/bin/python benchmarks/bench_pilot_real.py --out /tmp/bench_pilot_real
    nice .venv/bin/python benchmarks/bench_pilot_real.py --archs donkey --set shadows=false

``--set KEY=VALUE`` (repeatable) overrides a TrainPilotConfig field for every run (the
ablations of docs/pilot.md). Writes results.json and results.md under --out. The tub is read
in place; its import goes under --out (not the repository).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TUB = REPO.parent / "shared" / "data" / "donkey-tub-carpet"

DONKEY_FIT = r"""
import json, sys
import numpy as np
import tensorflow as tf
from donkeycar.parts.keras import default_n_linear

d = np.load(sys.argv[1])
tf.keras.utils.set_random_seed(int(sys.argv[3]))
model = default_n_linear(2, input_shape=d["xt"].shape[1:])
model.compile(optimizer=tf.keras.optimizers.Adam(1e-3), loss="mse")
stop = tf.keras.callbacks.EarlyStopping(monitor="val_loss", patience=5, min_delta=0.0005,
                                        restore_best_weights=True)
xt, xv = d["xt"] / 255.0, d["xv"] / 255.0
hist = model.fit(xt, [d["yt"][:, 0], d["yt"][:, 1]], batch_size=128, epochs=100,
                 validation_data=(xv, [d["yv"][:, 0], d["yv"][:, 1]]), callbacks=[stop],
                 shuffle=True, verbose=2)
steer, thr = model.predict(xv, batch_size=256, verbose=0)
out = {"steering_mae": float(np.abs(steer[:, 0] - d["yv"][:, 0]).mean()),
       "throttle_mae": float(np.abs(thr[:, 0] - d["yv"][:, 1]).mean()),
       "epochs": len(hist.history["loss"])}
json.dump(out, open(sys.argv[2], "w"))
"""


def import_tub(tub: Path, out: Path, val_fraction: float) -> Path:
    ds = out / f"import_v{val_fraction:g}"
    if not (ds / "dataset.json").is_file():
        cmd = [sys.executable, "-m", "edgedrive", "dataset", "import", "donkey", str(tub),
               "--val-fraction", str(val_fraction), "--out", str(ds), "--overwrite"]  # fmt: skip
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        summary = [ln for ln in res.stdout.splitlines() if not ln.startswith("    ")]
        print("\n".join(summary[:3] + [ln for ln in summary if ln.startswith("note:")]))
        if res.returncode:
            sys.exit(f"import failed: {res.stderr.strip()}")
    return ds


def subset(src: Path, dst: Path, stride: int, gap_fraction: float) -> dict:
    """A dataset of every ``stride``-th frame of each split of ``src``, without the train
    frames in the ``gap_fraction`` of the session's time before val; images hard-linked
    (one file system), else copied."""
    import shutil

    rows = [json.loads(line) for line in (src / "samples.jsonl").open(encoding="utf-8")]
    stamps = [r["provenance"].get("stamp") for r in rows]
    dropped_gap = 0
    if gap_fraction > 0 and all(isinstance(t, int | float) for t in stamps):
        t0, t1 = min(stamps), max(stamps)
        v0 = min(r["provenance"]["stamp"] for r in rows if r["split"] == "val")
        cut = v0 - gap_fraction * (t1 - t0)
        keep = [r for r in rows if r["split"] != "train" or r["provenance"]["stamp"] < cut]
        dropped_gap = len(rows) - len(keep)
        rows = keep
    picked = []
    for sp in ("train", "val"):
        part = sorted((r for r in rows if r["split"] == sp),
                      key=lambda r: r["provenance"].get("stamp") or 0)  # fmt: skip
        picked += part[::stride]
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    meta = json.loads((src / "dataset.json").read_text(encoding="utf-8"))
    meta["counts"].update(samples=len(picked), train=sum(r["split"] == "train" for r in picked),
                          val=sum(r["split"] == "val" for r in picked))  # fmt: skip
    meta["notes"] = f"bench_pilot_real: every {stride}th frame, gap {gap_fraction:g}"
    (dst / "dataset.json").write_text(json.dumps(meta, indent=2), encoding="utf-8")
    with (dst / "samples.jsonl").open("w", encoding="utf-8") as f:
        for r in picked:
            p = dst / r["image"]
            p.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(src / r["image"], p)
            except OSError:
                shutil.copyfile(src / r["image"], p)
            f.write(json.dumps(r) + "\n")
    return {"train": meta["counts"]["train"], "val": meta["counts"]["val"],
            "gap_dropped": dropped_gap}  # fmt: skip


def _labels(ds: Path, split: str) -> np.ndarray:
    rows = [json.loads(line) for line in (ds / "samples.jsonl").open(encoding="utf-8")]
    return np.array([[r["label"]["steering"], r["label"]["throttle"]] for r in rows
                     if r["split"] == split], dtype=np.float64)  # fmt: skip


def donkeycar_column(ds: Path, out: Path, python: str | None, seed: int) -> dict:
    """DonkeyCar's own fit of default_n_linear(2) on the same frames, or why it was skipped."""
    if not python:
        return {"skipped": "no --donkey-python (DonkeyCar 5.3's venv) given"}
    if not Path(python).is_file():
        return {"skipped": f"--donkey-python {python}: not found"}
    from edgedrive.data.dataset import Dataset

    d = Dataset.open(ds)
    arrays = {}
    for sp, key in (("train", "t"), ("val", "v")):
        ss = d.split(sp)
        arrays["x" + key] = np.stack([d.load_image(s)[:, :, ::-1] for s in ss])  # RGB
        arrays["y" + key] = np.array([[s.label["steering"], s.label["throttle"]] for s in ss],
                                     dtype=np.float32)  # fmt: skip
    npz, script, res = out / "donkey_frames.npz", out / "donkey_fit.py", out / "donkey.json"
    np.savez(npz, **arrays)
    script.write_text(DONKEY_FIT, encoding="utf-8")
    t0 = time.perf_counter()
    env = {**os.environ, "TF_CPP_MIN_LOG_LEVEL": "2"}  # TensorFlow's C++ log off stderr
    run = subprocess.run([python, str(script), str(npz), str(res), str(seed)], check=False,
                         capture_output=True, text=True, env=env)  # fmt: skip
    npz.unlink()
    if run.returncode:
        # The error, not the log lines TensorFlow and absl print after it.
        noise = ("I0000", "W0000", "WARNING: All log messages")
        err = [ln for ln in run.stderr.splitlines() if ln.strip() and not ln.startswith(noise)]
        return {"skipped": "DonkeyCar's fit failed: " + "\n".join(err[-6:])[-600:]}
    return {**json.loads(res.read_text()), "seconds": time.perf_counter() - t0}


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tub", type=Path, default=DEFAULT_TUB)
    ap.add_argument("--out", type=Path, default=Path("/tmp/bench_pilot_real"))
    ap.add_argument("--archs", default="fast,donkey,donkey_categorical,pilotnet")
    ap.add_argument("--epochs", type=int, default=None, help="default: the trainer's")
    ap.add_argument("--stride", type=int, default=3, help="keep every n-th frame of each split")
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--gap-fraction", type=float, default=0.05)
    ap.add_argument("--seeds", default="0", help="comma-separated training seeds")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="TrainPilotConfig field for every run")  # fmt: skip
    ap.add_argument("--donkey-python", default=None,
                    help="python of DonkeyCar 5.3's venv (default: skip that column)")  # fmt: skip
    a = ap.parse_args()
    if not (a.tub / "data").is_dir() and not (a.tub / "manifest.json").is_file():
        sys.exit(f"{a.tub}: no DonkeyCar tub there (../shared/data/donkey-tub-carpet)")

    from edgedrive.learn.pilot.config import TrainPilotConfig
    from edgedrive.learn.pilot.steps import train_pilot

    a.out.mkdir(parents=True, exist_ok=True)
    full = import_tub(a.tub, a.out, a.val_fraction)
    ds = a.out / f"split_s{a.stride}_g{a.gap_fraction:g}"
    counts = subset(full, ds, a.stride, a.gap_fraction)
    yt, yv = _labels(ds, "train"), _labels(ds, "val")
    base = {
        "mean": float(np.abs(yv[:, 0] - yt[:, 0].mean()).mean()),
        "median": float(np.abs(yv[:, 0] - np.median(yt[:, 0])).mean()),
        "throttle_mean": float(np.abs(yv[:, 1] - yt[:, 1].mean()).mean()),
        # val MSE (mean over steering and throttle) of always the train means
        "mse": float(np.mean((yv - yt.mean(axis=0)) ** 2)),
    }
    print(f"split: {counts['train']} train, {counts['val']} val frames (every {a.stride}th; "
          f"{counts['gap_dropped']} train frames of the {100 * a.gap_fraction:g} % gap left "
          f"out); constant steering MAE: mean {base['mean']:.3f}, median {base['median']:.3f}")  # fmt: skip
    overrides = dict(kv.split("=", 1) for kv in a.set)
    overrides = {k: _value(v) for k, v in overrides.items()}
    rows = []
    for seed in [int(s) for s in a.seeds.split(",")]:
        for arch in [x for x in a.archs.split(",") if x]:
            run = a.out / f"run_{arch}_s{seed}"
            kw = {"data": [str(ds)], "arch": arch, "seed": seed, **overrides}
            if a.epochs:
                kw["epochs"] = a.epochs
            t0 = time.perf_counter()
            m = train_pilot(TrainPilotConfig(**kw), run, progress=False)
            b = m["best"]
            rows.append({
                "arch": arch, "seed": seed, "train_s": time.perf_counter() - t0,
                "epochs_run": len(m["epochs"]), "best_epoch": m["best_epoch"],
                "steering_mae": b["val_steering_mae"], "steering_p95": b["val_steering_p95"],
                "throttle_mae": b.get("val_throttle_mae"), "val_mse": b["val_mse"],
                "sign_agreement": b.get("val_steering_sign_agreement"),
            })  # fmt: skip
            r = rows[-1]
            print(f"{arch} seed {seed}: steering MAE {r['steering_mae']:.3f} "
                  f"({r['steering_mae'] / base['mean']:.2f} of the mean constant), val MSE "
                  f"{r['val_mse']:.3f} (constant {base['mse']:.3f}), best epoch "
                  f"{r['best_epoch']} of {r['epochs_run']}, {r['train_s']:.0f} s", flush=True)  # fmt: skip
    dk = donkeycar_column(ds, a.out, a.donkey_python, int(a.seeds.split(",")[0]))
    if "skipped" in dk:
        print(f"DonkeyCar column skipped: {dk['skipped']}")
    else:
        print(f"DonkeyCar 5.3 default_n_linear: steering MAE {dk['steering_mae']:.3f}")
    with open("/proc/loadavg") as f:
        load = f.read().split()[:3]
    res = {"counts": counts, "baseline": base, "runs": rows, "donkeycar": dk,
           "overrides": overrides, "stride": a.stride, "val_fraction": a.val_fraction,
           "gap_fraction": a.gap_fraction, "cpu": platform.processor() or platform.machine(),
           "load_avg": load}  # fmt: skip
    (a.out / "results.json").write_text(json.dumps(res, indent=2), encoding="utf-8")
    lines = ["| arch | seed | val steering MAE | / mean constant | P95 | sign agr. | throttle MAE "
             "| val MSE (constant " + f"{base['mse']:.3f}) | best epoch / run | train s |",
             "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        sa = f"{100 * r['sign_agreement']:.0f}%" if r["sign_agreement"] is not None else "-"
        lines.append(f"| `{r['arch']}` | {r['seed']} | {r['steering_mae']:.3f} | "
                     f"{r['steering_mae'] / base['mean']:.2f} | {r['steering_p95']:.3f} | {sa} | "
                     f"{r['throttle_mae']:.3f} | {r['val_mse']:.3f} | "
                     f"{r['best_epoch']} / {r['epochs_run']} | "
                     f"{r['train_s']:.0f} |")  # fmt: skip
    lines.append(f"| constant (train mean) | - | {base['mean']:.3f} | 1.00 | | | "
                 f"{base['throttle_mean']:.3f} | {base['mse']:.3f} | | |")  # fmt: skip
    lines.append(f"| constant (train median) | - | {base['median']:.3f} | "
                 f"{base['median'] / base['mean']:.2f} | | | | | | |")  # fmt: skip
    dk_txt = (f"{dk['steering_mae']:.3f} | {dk['steering_mae'] / base['mean']:.2f} | | | "
              f"{dk['throttle_mae']:.3f} | | {dk['epochs']} | {dk['seconds']:.0f} |"
              if "skipped" not in dk else f"skipped: {dk['skipped']} | | | | | | | |")  # fmt: skip
    lines.append(f"| DonkeyCar 5.3 `default_n_linear` | - | {dk_txt}")
    (a.out / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))
    print(f"load average {' '.join(load)}; wrote {a.out}/results.json, results.md")


if __name__ == "__main__":
    main()
