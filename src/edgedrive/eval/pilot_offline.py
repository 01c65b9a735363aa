"""Offline pilot scores: a pilot ONNX on recorded drives, frame by frame, no simulator.

``edgedrive eval pilot --model M.onnx --data DATASET`` runs :func:`score_offline`: every frame
of the chosen split (``val`` by default) goes through :class:`~edgedrive.perception.pilot.
PilotDriver` exactly as on the robot, and is compared with the recorded command:

* steering and throttle MAE, P95 and max |error| (normalised units, [-1, 1]);
* steering sign agreement on the frames where the label turns (|steering| > 0.05);
* the same beside the constant baseline: always the mean command of the dataset's ``train``
  split (of the scored frames themselves when there is no train split; the report says
  which). A pilot no better than that constant has learnt nothing an image tells;
* per session, and the worst stretches: the windows of ``window`` consecutive frames with the
  largest mean steering error, plotted (label, prediction, constant) in ``worst.png`` when
  matplotlib is installed (the ``train`` extra), else listed only.

A non-finite network output is what the robot answers with a stop: it is scored as the zero
command and counted (``invalid_outputs``), never dropped.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.errors import UserError
from edgedrive.eval.require import Metric

#: Labels with |steering| above this count as turning, for the sign agreement (normalised).
TURN_THRESHOLD = 0.05
#: Frames of a worst stretch (1 s at DonkeyCar's 20 Hz).
DEFAULT_WINDOW = 20
DEFAULT_WORST = 4
BATCH = 64

#: ``--require`` names of ``eval pilot --data`` (the worst model's figure counts).
PILOT_OFFLINE_METRICS: dict[str, Metric] = {
    "steering_mae": Metric(False, "steering MAE, normalised units, worst model"),
    "throttle_mae": Metric(False, "throttle MAE, normalised units, worst model"),
    "steering_sign_agreement": Metric(
        True, "share of turning frames (|label| > 0.05) steered the same way, worst model"
    ),
    "steering_mae_ratio": Metric(
        False, "steering MAE / the constant baseline's (1: no better than the mean command)"
    ),
}


@dataclass(frozen=True)
class _Frame:
    session: str
    sample_id: str
    order: float
    steering: float
    throttle: float


def _errors(pred: np.ndarray, label: np.ndarray) -> dict[str, float]:
    e = np.abs(pred - label)
    return {
        "mae": float(e.mean()),
        "p95": float(np.percentile(e, 95)),
        "max": float(e.max()),
    }


def _sign_agreement(pred: np.ndarray, label: np.ndarray) -> float | None:
    turning = np.abs(label) > TURN_THRESHOLD
    if not turning.any():
        return None
    return float((np.sign(pred[turning]) == np.sign(label[turning])).mean())


def _scores(
    steer: np.ndarray, thr: np.ndarray | None, ls: np.ndarray, lt: np.ndarray, const: tuple
) -> dict[str, Any]:
    """The figures of one set of frames: the model's and the constant baseline's."""
    c_s, c_t = const
    out: dict[str, Any] = {"frames": len(ls)}
    s = _errors(steer, ls)
    out.update({f"steering_{k}": v for k, v in s.items()})
    out["steering_sign_agreement"] = _sign_agreement(steer, ls)
    out["constant_steering_mae"] = float(np.abs(ls - c_s).mean())
    out["steering_mae_ratio"] = (
        out["steering_mae"] / out["constant_steering_mae"]
        if out["constant_steering_mae"] > 0
        else None
    )
    if thr is not None:
        t = _errors(thr, lt)
        out.update({f"throttle_{k}": v for k, v in t.items()})
        out["constant_throttle_mae"] = float(np.abs(lt - c_t).mean())
    return out


def _worst_stretches(
    by_session: dict[str, np.ndarray], window: int, count: int
) -> list[tuple[str, int, float]]:
    """(session, first frame, mean |steering error|) of the ``count`` windows of ``window``
    frames with the largest mean error, never overlapping; a session shorter than the
    window is one window."""
    cands: list[tuple[float, str, int]] = []
    for name, err in by_session.items():
        w = min(window, len(err))
        if w == 0:
            continue
        c = np.concatenate([[0.0], np.cumsum(err)])
        means = (c[w:] - c[:-w]) / w
        cands += [(float(m), name, i) for i, m in enumerate(means)]
    cands.sort(key=lambda t: -t[0])
    taken: list[tuple[str, int, float]] = []
    for m, name, i in cands:
        if len(taken) >= count:
            break
        if any(n == name and abs(i - j) < window for n, j, _ in taken):
            continue
        taken.append((name, i, m))
    return taken


def _plot_worst(
    path: Path,
    stretches: list[dict[str, Any]],
    model_name: str,
) -> bool:
    """``worst.png``: one panel per stretch, steering label, prediction and constant per
    frame. False (nothing written) when matplotlib is not installed."""
    try:
        import matplotlib
    except ImportError:
        return False
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(stretches)
    if not n:
        return False
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), dpi=100, squeeze=False)
    for ax, st in zip(axes[:, 0], stretches, strict=True):
        x = np.arange(st["context_first"], st["context_first"] + len(st["label"]))
        ax.plot(x, st["label"], "k-", label="recorded")
        ax.plot(x, st["pred"], "-", color="tab:orange", label="pilot")
        ax.axhline(st["constant"], color="tab:gray", ls="--", lw=1, label="constant")
        ax.axvspan(st["first"], st["first"] + st["frames"] - 1, color="tab:red", alpha=0.1)
        ax.set_ylim(-1.05, 1.05)
        ax.set_ylabel("steering")
        ax.set_title(
            f"{st['session']} frames {st['first']}..{st['first'] + st['frames'] - 1}: "
            f"mean |error| {st['steering_mae']:.3f}",
            fontsize=9,
        )
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("frame in session (time order)")
    fig.suptitle(f"{model_name}: worst stretches", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True


def _frames(ds: Any, split: str) -> tuple[list[Any], list[Any], str]:
    """The samples to score and those the constant comes from, with the constant's source."""
    from edgedrive.data.dataset import SPLITS

    if split != "all" and split not in SPLITS:
        raise UserError(f"--split: expected all or one of {', '.join(SPLITS)}, got {split!r}")
    scored = list(ds) if split == "all" else ds.split(split)
    train = ds.split("train")
    if split != "train" and split != "all" and train:
        return scored, train, "the mean command of the dataset's train split"
    return scored, scored, "the mean command of the scored frames themselves (no train split)"


def score_offline(
    models: list[str | Path],
    data: str | Path,
    out: str | Path,
    *,
    split: str = "val",
    window: int = DEFAULT_WINDOW,
    worst: int = DEFAULT_WORST,
    threads: int = 1,
) -> dict[str, Any]:
    """Score each pilot ONNX in ``models`` on ``split`` of the drive dataset ``data``; write
    ``report.json``, ``predictions_<model>.csv`` and ``worst_<model>.png`` under ``out``.
    Returns the report (per model: overall, per session, worst stretches)."""
    from edgedrive.data.dataset import Dataset, ImageFileError, Task
    from edgedrive.perception.pilot import PilotDriver

    if window < 1 or worst < 0:
        raise UserError(f"window must be >= 1 and worst >= 0 (got {window}, {worst})")
    ds = Dataset.open(data)
    if ds.task is not Task.DRIVE:
        raise UserError(f"{ds.root}: task: expected 'drive', got {ds.task.value!r}")
    samples, const_from, const_what = _frames(ds, split)
    if not samples:
        raise UserError(
            f"{ds.root}: no frames in split {split!r} (splits: "
            + ", ".join(f"{k} {len(ds.split(k))}" for k in ("train", "val", "test"))
            + "); give --split all or another split"
        )

    def label(s: Any, key: str) -> float:
        v = s.label.get(key)
        if v is None or not math.isfinite(float(v)):
            raise UserError(
                f"{ds.root}: sample {s.id} (samples.jsonl line {s.line}) has no finite {key} "
                "label; pilots are scored on a car's normalised steering and throttle"
            )
        return float(v)

    c_s = float(np.mean([label(s, "steering") for s in const_from]))
    c_t = float(np.mean([label(s, "throttle") for s in const_from]))
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    # Time order within each session: the stamp when every frame has one, else the index.
    stamps = [s.provenance.get("stamp") for s in samples]
    use_stamp = all(isinstance(t, int | float) for t in stamps)
    order = {s.id: (float(s.provenance["stamp"]) if use_stamp else float(i))
             for i, s in enumerate(samples)}  # fmt: skip
    samples = sorted(samples, key=lambda s: (s.session, order[s.id]))

    report: dict[str, Any] = {
        "data": str(ds.root),
        "split": split,
        "frames": len(samples),
        "sessions": sorted({s.session for s in samples}),
        "constant": {"steering": c_s, "throttle": c_t, "from": const_what},
        "time_order": "time stamps" if use_stamp else "dataset order",
        "window_frames": window,
        "models": [],
    }
    for model in models:
        drv = PilotDriver(model, threads=threads, selfcheck="warn")
        has_thr = drv.spec.has_throttle
        rows: list[tuple[Any, float, float | None, bool]] = []
        unreadable: dict[str, int] = defaultdict(int)
        for i in range(0, len(samples), BATCH):
            chunk, imgs = [], []
            for s in samples[i : i + BATCH]:
                try:
                    imgs.append(ds.load_image(s))
                    chunk.append(s)
                except ImageFileError as err:
                    unreadable[err.reason] += 1
            for s, o in zip(chunk, drv.predict_batch(imgs) if imgs else [], strict=True):
                rows.append((s, o.steering, o.throttle, o.valid))
        if not rows:
            raise UserError(f"{ds.root}: no readable frame in split {split!r} ({dict(unreadable)})")
        ls = np.array([label(r[0], "steering") for r in rows])
        lt = np.array([label(r[0], "throttle") for r in rows])
        ps = np.array([r[1] for r in rows])
        pt = np.array([r[2] for r in rows], dtype=float) if has_thr else None
        overall = _scores(ps, pt, ls, lt, (c_s, c_t))
        overall["invalid_outputs"] = sum(1 for r in rows if not r[3])
        overall["unreadable"] = dict(unreadable)
        per_session: dict[str, Any] = {}
        idx_of: dict[str, list[int]] = defaultdict(list)
        for k, r in enumerate(rows):
            idx_of[r[0].session].append(k)
        for name, ks in idx_of.items():
            k = np.array(ks)
            per_session[name] = _scores(
                ps[k], pt[k] if pt is not None else None, ls[k], lt[k], (c_s, c_t)
            )
        err = np.abs(ps - ls)
        picks = _worst_stretches({n: err[np.array(ks)] for n, ks in idx_of.items()}, window,
                                 worst)  # fmt: skip
        stretches = []
        for name, first, m in picks:
            ks = idx_of[name]
            lo, hi = max(0, first - window), min(len(ks), first + 2 * window)
            sel = np.array(ks[lo:hi])
            stretches.append({
                "session": name, "first": first, "frames": min(window, len(ks)),
                "steering_mae": m, "first_id": rows[ks[first]][0].id,
                "context_first": lo, "label": ls[sel].tolist(), "pred": ps[sel].tolist(),
                "constant": c_s,
            })  # fmt: skip
        stem = Path(str(model)).name.removesuffix(".onnx").replace(".", "_")
        with open(out / f"predictions_{stem}.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(["id", "session", "steering", "pred_steering", "throttle",
                        "pred_throttle", "valid"])  # fmt: skip
            for r, a, b in zip(rows, ls, lt, strict=True):
                w.writerow([r[0].id, r[0].session, f"{a:.4f}", f"{r[1]:.4f}", f"{b:.4f}",
                            "" if r[2] is None else f"{r[2]:.4f}", int(r[3])])  # fmt: skip
        plotted = _plot_worst(out / f"worst_{stem}.png", stretches, Path(str(model)).name)
        report["models"].append({
            "model": str(model), "arch": drv.spec.arch, "outputs": list(drv.spec.outputs),
            "overall": overall, "per_session": per_session,
            "worst": [{k: v for k, v in st.items() if k not in ("label", "pred")}
                      for st in stretches],
            "plot": f"worst_{stem}.png" if plotted else None,
            "plot_note": None if plotted else "matplotlib not installed (the train extra): "
            "no plot, the stretches are listed",
        })  # fmt: skip
    (out / "report.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    return report


def verdict_values(report: dict[str, Any]) -> dict[str, float | None]:
    """The worst model's figure for each of :data:`PILOT_OFFLINE_METRICS`."""
    values: dict[str, float | None] = {}
    for key, m in PILOT_OFFLINE_METRICS.items():
        vals = [r["overall"].get(key) for r in report["models"]]
        vals = [float(v) for v in vals if v is not None]
        values[key] = ((min if m.higher_is_better else max)(vals)) if vals else None
    return values


def format_lines(report: dict[str, Any]) -> list[str]:
    """The summary the CLI prints: per model, overall and per session, beside the constant."""
    lines = [
        f"{report['data']} split {report['split']}: {report['frames']} frames in "
        f"{len(report['sessions'])} sessions; constant steering {report['constant']['steering']:+.3f}"
        f" throttle {report['constant']['throttle']:+.3f} ({report['constant']['from']})"
    ]

    def fmt(s: dict[str, Any]) -> str:
        txt = (f"steering MAE {s['steering_mae']:.3f} (constant {s['constant_steering_mae']:.3f})"
               f" P95 {s['steering_p95']:.3f}")  # fmt: skip
        if s.get("steering_sign_agreement") is not None:
            txt += f", sign agreement {100 * s['steering_sign_agreement']:.0f}%"
        if "throttle_mae" in s:
            txt += (f", throttle MAE {s['throttle_mae']:.3f} "
                    f"(constant {s['constant_throttle_mae']:.3f})")  # fmt: skip
        return txt

    for r in report["models"]:
        o = r["overall"]
        lines.append(f"{r['model']} ({r['arch']}): {fmt(o)}")
        if o["invalid_outputs"]:
            lines.append(f"  invalid (non-finite) outputs: {o['invalid_outputs']}, scored as stops")
        if o["unreadable"]:
            lines.append(f"  unreadable frames left out: {o['unreadable']}")
        for name, s in sorted(r["per_session"].items()):
            lines.append(f"  {name} ({s['frames']} frames): {fmt(s)}")
        for st in r["worst"]:
            lines.append(
                f"  worst: {st['session']} frames {st['first']}..{st['first'] + st['frames'] - 1}"
                f" (from {st['first_id']}): mean |steering error| {st['steering_mae']:.3f}"
            )
        if r["plot_note"]:
            lines.append(f"  {r['plot_note']}")
    return lines
