"""The motors-off check: a recording replayed through a pilot, scored against the human's commands.

JetRacer's and JetBot's maintainers answer "the predictions look right but the car drives
wrong" with "test with the motors off". :func:`check_pilot` is that test as a tool: it pairs
each camera frame of a bag with the recorded human command exactly as ``dataset build --task
drive`` does (the same topic picking, ApproximateTime with queue 10 and slop 0.2 s), runs the
pilot on every paired frame, and scores the predicted steering (and throttle) against the
human's.

The metrics are pure functions of the two signals (numpy only), each returning a small
frozen dataclass:

* :func:`sign_agreement`: the fraction of samples where the prediction turns the same way as
  the human, counting only samples where the human's |steering| is at least ``deadband``
  (near-zero commands have no meaningful sign); a prediction of exactly 0 disagrees.
* :func:`fit_gain`: the least-squares slope of predicted on human (1: the right amount of
  steering; < 1 too timid; > 1 too eager), with intercept and R^2.
* :func:`cross_correlation_lag`: the lag at the peak of the normalised cross-correlation.
  **Sign convention: a positive lag means the prediction comes later than the human**
  (``pred[t] ~ human[t - lag]``); a negative lag means the pilot anticipates the human, which
  is what a model trained on a human's delayed reactions usually does. In frames (of the
  uniform grid at the median frame period) and in s, refined below a frame by a parabola
  through the peak.
* :func:`rms_error`: root mean square of predicted minus human, at zero lag (what the motors
  would have received), normalised units.
* :func:`latency_stats`: median and p95 of the pilot's own inference time per frame, ms.

Gain is measured after the prediction is shifted by the measured lag (a delayed copy of a
signal regresses onto it with a slope shrunk by the delay, which is not a gain error); the
zero-lag slope is reported beside it. Signals are resampled onto a uniform time grid (linear
interpolation) for the cross-correlation only, so a dropped frame does not skew the lag.

Every frame is accounted for: paired and predicted, paired with a non-finite prediction
(counted as ``invalid`` and left out of the metrics; any makes the check fail, as the robot
would have stopped), or not paired by the synchronizer (counted by reason).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, model_validator

from edgedrive.config import StrictModel
from edgedrive.errors import UserError

REPORT_FILE = "report.json"
PLOT_FILES = ("timeseries.png", "scatter.png", "xcorr.png")
QUEUE_SIZE = 10  # the Donkey write-up's ApproximateTimeSynchronizer
SLOP_S = 0.2


class PilotCheckConfig(StrictModel):
    """Thresholds of the motors-off check (normalised command units, s, ms)."""

    deadband: float = Field(default=0.05, ge=0.0, lt=1.0)  # |human steering| below: no sign
    min_sign_agreement: float = Field(default=0.9, ge=0.0, le=1.0)
    min_gain: float = Field(default=0.7, gt=0.0)
    max_gain: float = Field(default=1.3, gt=0.0)
    # The pilot may lead the human (a human reacts late; a clone of one learns to turn
    # earlier) by more than it may trail (a late pilot drives as if the camera lagged).
    max_lag_s: float = Field(default=0.1, ge=0.0)  # s the prediction may come after the human
    max_lead_s: float = Field(default=0.3, ge=0.0)  # s it may come before
    max_rms: float = Field(default=0.2, gt=0.0)  # steering RMS error, normalised
    max_latency_p95_ms: float = Field(default=15.0, gt=0.0)
    lag_search_s: float = Field(default=1.0, gt=0.0)  # cross-correlation lags within +-this
    max_angular: float = Field(default=2.0, gt=0.0)  # rad/s: a Twist's angular_z = steering 1
    max_linear: float = Field(default=0.3, gt=0.0)  # m/s: a Twist's linear_x = throttle 1

    @model_validator(mode="after")
    def _gain_range(self) -> PilotCheckConfig:
        if self.min_gain > self.max_gain:
            raise ValueError(f"min_gain {self.min_gain} exceeds max_gain {self.max_gain}")
        return self


# ------------------------------------------------------------------------------- the metrics


def _pair(human: Sequence[float], pred: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    h = np.asarray(human, dtype=np.float64).reshape(-1)
    p = np.asarray(pred, dtype=np.float64).reshape(-1)
    if h.shape != p.shape:
        raise ValueError(f"human and predicted signals differ in length: {h.size} vs {p.size}")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(p))):
        raise ValueError("signals must be finite (leave invalid predictions out first)")
    return h, p


@dataclass(frozen=True)
class SignAgreement:
    """fraction: agreeing / counted (NaN when nothing was counted); ignored: |human| < deadband."""

    fraction: float
    agreeing: int
    counted: int
    ignored: int
    deadband: float


def sign_agreement(
    human: Sequence[float], pred: Sequence[float], deadband: float = 0.05
) -> SignAgreement:
    """Share of samples with |human| >= ``deadband`` where ``pred`` has the human's sign."""
    h, p = _pair(human, pred)
    counted = np.abs(h) >= deadband
    agree = int(np.count_nonzero(counted & (h * p > 0)))
    n = int(np.count_nonzero(counted))
    return SignAgreement(agree / n if n else math.nan, agree, n, int(h.size - n), deadband)


@dataclass(frozen=True)
class GainFit:
    """pred ~ intercept + slope * human (least squares); r2 of that fit. NaN when undefined."""

    slope: float
    intercept: float
    r2: float
    n: int


def fit_gain(human: Sequence[float], pred: Sequence[float]) -> GainFit:
    """Least-squares slope of ``pred`` on ``human``; NaN when the human signal is constant."""
    h, p = _pair(human, pred)
    if h.size < 2:
        return GainFit(math.nan, math.nan, math.nan, int(h.size))
    hc, pc = h - h.mean(), p - p.mean()
    var = float(hc @ hc)
    if var <= 1e-12 * h.size:
        return GainFit(math.nan, math.nan, math.nan, int(h.size))
    slope = float(hc @ pc) / var
    intercept = float(p.mean() - slope * h.mean())
    resid = pc - slope * hc
    total = float(pc @ pc)
    r2 = 1.0 - float(resid @ resid) / total if total > 0 else math.nan
    return GainFit(slope, intercept, r2, int(h.size))


@dataclass(frozen=True)
class LagEstimate:
    """The cross-correlation peak. frames: integer lag at the peak; frames_refined: with the
    parabola through the peak; seconds: frames_refined * dt_s. Positive: the prediction is
    later than the human. lags/corr: the whole curve (frames, Pearson r)."""

    frames: int
    frames_refined: float
    seconds: float
    peak_corr: float
    dt_s: float
    lags: np.ndarray = field(repr=False)
    corr: np.ndarray = field(repr=False)


def cross_correlation(
    human: Sequence[float], pred: Sequence[float], max_lag: int
) -> tuple[np.ndarray, np.ndarray]:
    """(lags, r): Pearson r of ``human[t]`` with ``pred[t + k]`` for k in -max_lag..max_lag,
    over the overlapping samples (NaN where fewer than 3 overlap or either part is constant)."""
    h, p = _pair(human, pred)
    n = h.size
    lags = np.arange(-max_lag, max_lag + 1)
    r = np.full(lags.size, np.nan)
    for i, k in enumerate(lags):
        a, b = (h[: n - k], p[k:]) if k >= 0 else (h[-k:], p[: n + k])
        if a.size < 3:
            continue
        a, b = a - a.mean(), b - b.mean()
        den = math.sqrt(float(a @ a) * float(b @ b))
        if den > 0:
            r[i] = float(a @ b) / den
    return lags, r


def cross_correlation_lag(
    human: Sequence[float], pred: Sequence[float], dt_s: float, max_lag_s: float = 1.0
) -> LagEstimate:
    """The lag (see :class:`LagEstimate`) of uniformly sampled signals, ``dt_s`` s apart,
    searched within +-``max_lag_s`` (at most half the record)."""
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be a finite period > 0 s, got {dt_s}")
    h, p = _pair(human, pred)
    max_lag = max(0, min(int(round(max_lag_s / dt_s)), h.size // 2))
    lags, r = cross_correlation(h, p, max_lag)
    if not np.any(np.isfinite(r)):
        return LagEstimate(0, math.nan, math.nan, math.nan, dt_s, lags, r)
    i = int(np.nanargmax(r))
    refined = float(lags[i])
    if 0 < i < lags.size - 1 and np.isfinite(r[i - 1]) and np.isfinite(r[i + 1]):
        den = r[i - 1] - 2 * r[i] + r[i + 1]
        if den < 0:  # a true maximum: the vertex of the parabola through three points
            refined += 0.5 * float(r[i - 1] - r[i + 1]) / float(den)
    return LagEstimate(int(lags[i]), refined, refined * dt_s, float(r[i]), dt_s, lags, r)


def shift_by_lag(
    human: Sequence[float], pred: Sequence[float], frames: int
) -> tuple[np.ndarray, np.ndarray]:
    """The overlapping parts of ``human[t]`` and ``pred[t + frames]`` (the lag undone)."""
    h, p = _pair(human, pred)
    n = h.size
    if frames >= 0:
        return h[: n - frames], p[frames:]
    return h[-frames:], p[: n + frames]


def rms_error(human: Sequence[float], pred: Sequence[float]) -> float:
    """sqrt(mean((pred - human)^2)), NaN for empty signals."""
    h, p = _pair(human, pred)
    return float(np.sqrt(np.mean((p - h) ** 2))) if h.size else math.nan


def latency_stats(latencies_s: Sequence[float]) -> dict[str, float]:
    """Median, p95 and max of per-frame latencies, in ms (NaN when there are none)."""
    ms = 1000.0 * np.asarray(latencies_s, dtype=np.float64)
    if ms.size == 0:
        return {"median_ms": math.nan, "p95_ms": math.nan, "max_ms": math.nan, "n": 0}
    return {
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "max_ms": float(ms.max()),
        "n": int(ms.size),
    }


def resample_uniform(
    stamps: Sequence[float], *signals: Sequence[float]
) -> tuple[float, list[np.ndarray]]:
    """(dt_s, signals on the grid t0, t0 + dt, ...) with dt the median stamp step (s).

    Stamps must increase strictly; values between samples are interpolated linearly.
    """
    t = np.asarray(stamps, dtype=np.float64)
    if t.size < 2:
        raise ValueError(f"need at least 2 samples to resample, got {t.size}")
    steps = np.diff(t)
    if not np.all(steps > 0):
        raise ValueError("stamps must increase strictly")
    dt = float(np.median(steps))
    grid = t[0] + dt * np.arange(int(math.floor((t[-1] - t[0]) / dt + 1e-9)) + 1)
    return dt, [np.interp(grid, t, np.asarray(s, dtype=np.float64)) for s in signals]


# --------------------------------------------------------------------------- the whole check


@dataclass(frozen=True)
class Verdict:
    """One metric's pass/fail line."""

    metric: str
    value: float | None
    threshold: str
    passed: bool
    note: str = ""
    fmt: str = ".3f"

    def line(self) -> str:
        v = self.value
        shown = "n/a" if v is None or not math.isfinite(v) else format(v, self.fmt)
        word = "PASS" if self.passed else "FAIL"
        return f"{word}  {self.metric}: {shown} (threshold {self.threshold})" + (
            f"; {self.note}" if self.note else ""
        )


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def score_signals(
    stamps: Sequence[float],
    human: Sequence[float],
    pred: Sequence[float],
    latencies_s: Sequence[float],
    cfg: PilotCheckConfig | None = None,
    *,
    invalid: int = 0,
    human_throttle: Sequence[float] | None = None,
    pred_throttle: Sequence[float] | None = None,
) -> dict[str, Any]:
    """Every metric and verdict for paired steering signals (and throttle if both given).

    ``stamps`` (s), ``human`` and ``pred`` are the valid pairs only; ``invalid`` counts the
    frames whose prediction was non-finite (any fails the check). Returns a JSON-ready dict
    with ``metrics``, ``verdicts`` (lines) and ``passed``; the curves are in ``_curves``.
    """
    cfg = cfg or PilotCheckConfig()
    t = np.asarray(stamps, dtype=np.float64)
    h, p = _pair(human, pred)
    if t.shape != h.shape:
        raise ValueError(f"stamps and signals differ in length: {t.size} vs {h.size}")
    if h.size < 4:
        raise UserError(
            f"only {h.size} valid frame(s) paired with a command: too few to check a pilot"
        )
    sign = sign_agreement(h, p, cfg.deadband)
    dt, (hu, pu) = resample_uniform(t, h, p)
    lag = cross_correlation_lag(hu, pu, dt, cfg.lag_search_s)
    gain_zero = fit_gain(h, p)
    k = lag.frames if math.isfinite(lag.seconds) else 0
    gain = fit_gain(*shift_by_lag(hu, pu, k))
    rms = rms_error(h, p)
    lat = latency_stats(latencies_s)
    metrics: dict[str, Any] = {
        "frames_scored": int(h.size),
        "frames_invalid": int(invalid),
        "frame_period_s": dt,
        "steering": {
            "sign_agreement": _finite(sign.fraction),
            "sign_counted": sign.counted,
            "sign_ignored_near_zero": sign.ignored,
            "gain": _finite(gain.slope),
            "gain_intercept": _finite(gain.intercept),
            "gain_r2": _finite(gain.r2),
            "gain_at_zero_lag": _finite(gain_zero.slope),
            "lag_s": _finite(lag.seconds),
            "lag_frames": lag.frames,
            "lag_frames_refined": _finite(lag.frames_refined),
            "lag_peak_corr": _finite(lag.peak_corr),
            "lag_convention": "positive: the prediction comes later than the human",
            "rms_error": _finite(rms),
            "human_mean": float(h.mean()),
            "pred_mean": float(p.mean()),
        },
        "latency": lat,
    }
    lo, hi = cfg.min_gain, cfg.max_gain
    verdicts = [
        Verdict(
            "non-finite predictions",
            float(invalid),
            "0: any stops the robot",
            invalid == 0,
            f"{h.size} finite",
            fmt="g",
        ),
        Verdict(
            "steering sign agreement",
            sign.fraction,
            f">= {cfg.min_sign_agreement:g}, |human| >= {cfg.deadband:g}",
            math.isfinite(sign.fraction) and sign.fraction >= cfg.min_sign_agreement,
            f"{sign.agreeing}/{sign.counted} counted, {sign.ignored} near zero ignored",
        ),
        Verdict(
            "steering gain (slope of predicted on human, lag removed)",
            gain.slope,
            f"{lo:g}..{hi:g}",
            math.isfinite(gain.slope) and lo <= gain.slope <= hi,
            "human steering constant: no slope"
            if not math.isfinite(gain.slope)
            else f"R^2 {gain.r2:.2f}, {gain_zero.slope:.3f} at zero lag",
        ),
        Verdict(
            "steering lag (s, > 0: prediction later than the human)",
            lag.seconds,
            f"-{cfg.max_lead_s:g} .. {cfg.max_lag_s:g} s",
            math.isfinite(lag.seconds) and -cfg.max_lead_s <= lag.seconds <= cfg.max_lag_s,
            f"{lag.frames:+d} frames of {dt * 1000:.1f} ms, peak r {lag.peak_corr:.2f}"
            if math.isfinite(lag.seconds)
            else "no correlation peak",
        ),
        Verdict("steering RMS error", rms, f"<= {cfg.max_rms:g}", rms <= cfg.max_rms),
        Verdict(
            "inference latency p95 (ms)",
            lat["p95_ms"],
            f"<= {cfg.max_latency_p95_ms:g} ms",
            math.isfinite(lat["p95_ms"]) and lat["p95_ms"] <= cfg.max_latency_p95_ms,
            f"median {lat['median_ms']:.2f} ms over {lat['n']} frames",
        ),
    ]
    curves: dict[str, Any] = {
        "t": t,
        "human": h,
        "pred": p,
        "lags": lag.lags,
        "corr": lag.corr,
        "dt": dt,
        "gain": gain,
        "lag": lag,
    }
    if human_throttle is not None and pred_throttle is not None:
        ht, pt = _pair(human_throttle, pred_throttle)
        if ht.shape != h.shape:
            raise ValueError("throttle signals must be paired like steering")
        tg = fit_gain(ht, pt)
        metrics["throttle"] = {
            "rms_error": rms_error(ht, pt),
            "gain_at_zero_lag": _finite(tg.slope),
            "human_mean": float(ht.mean()),
            "pred_mean": float(pt.mean()),
        }
        verdicts.append(
            Verdict(
                "throttle RMS error",
                metrics["throttle"]["rms_error"],
                f"<= {cfg.max_rms:g}",
                metrics["throttle"]["rms_error"] <= cfg.max_rms,
            )
        )
        curves.update(human_throttle=ht, pred_throttle=pt)
    return {
        "metrics": metrics,
        "verdicts": [asdict(v) | {"line": v.line()} for v in verdicts],
        "passed": all(v.passed for v in verdicts),
        "thresholds": cfg.model_dump(),
        "_curves": curves,
    }


# ------------------------------------------------------------------------------- the replay


@dataclass
class Replay:
    """A bag replayed through a pilot: the valid pairs and the count of every frame."""

    image_topic: str
    cmd_topic: str
    stamps: list[float] = field(default_factory=list)
    human_steering: list[float] = field(default_factory=list)
    human_throttle: list[float] = field(default_factory=list)
    pred_steering: list[float] = field(default_factory=list)
    pred_throttle: list[float] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    frames_in_bag: int = 0
    paired: int = 0
    invalid: int = 0
    unpaired: dict[str, int] = field(default_factory=dict)
    command_type: str = ""


def human_command(cmd: Any, cfg: PilotCheckConfig) -> tuple[float, float]:
    """(steering, throttle), normalised, of a recorded CarCommand or Twist (angular_z /
    max_angular, linear_x / max_linear)."""
    from edgedrive.types import CarCommand, Twist

    if isinstance(cmd, CarCommand):
        return float(cmd.steering), float(cmd.throttle)
    if isinstance(cmd, Twist):
        return float(cmd.angular_z) / cfg.max_angular, float(cmd.linear_x) / cfg.max_linear
    raise UserError(f"the command topic holds {type(cmd).__name__}; expected CarCommand or Twist")


def replay_bag(
    bag: str | Path,
    predict: Callable[[Any], Any],
    cfg: PilotCheckConfig | None = None,
    *,
    image_topic: str | None = None,
    cmd_topic: str | None = None,
    progress: Callable[[int], None] | None = None,
) -> Replay:
    """Pair frames and commands as ``dataset build --task drive`` does, and run ``predict``
    (an Image -> PilotOutput callable, e.g. ``PilotDriver.predict``) once per paired frame."""
    from edgedrive.data.bag import read_bag
    from edgedrive.data.build import plan_bags
    from edgedrive.data.dataset import Task
    from edgedrive.data.sync import ApproximateTimeSync, sync_messages

    cfg = cfg or PilotCheckConfig()
    (plan,) = plan_bags([bag], Task.DRIVE, image_topic, cmd_topic)
    rep = Replay(plan.image_topic, plan.partner, frames_in_bag=plan.frames)
    sync = ApproximateTimeSync([plan.image_topic, plan.partner], QUEUE_SIZE, SLOP_S)
    # Log times, as the drive dataset pairs them (a command has no header of its own).
    pairs = sync_messages(read_bag(plan.path, sync.topics), sync.topics, sync=sync, stamp="log")
    for pair in pairs:
        rep.paired += 1
        steer, thr = human_command(pair[plan.partner], cfg)
        rep.command_type = type(pair[plan.partner]).__name__
        out = predict(pair[plan.image_topic])
        if progress is not None:
            progress(rep.paired)
        if not out.valid:
            rep.invalid += 1
            continue
        rep.stamps.append(pair.stamp)
        rep.human_steering.append(steer)
        rep.human_throttle.append(thr)
        rep.pred_steering.append(out.steering)
        rep.pred_throttle.append(math.nan if out.throttle is None else out.throttle)
        rep.latencies_s.append(out.latency_s)
    rep.unpaired = {
        reason: n for reason, n in sync.stats()["dropped"][plan.image_topic].items() if n
    }
    return rep


def _plots(curves: dict[str, Any], folder: Path, title: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = curves["t"] - curves["t"][0]
    has_thr = "human_throttle" in curves
    fig, axes = plt.subplots(
        2 if has_thr else 1, 1, figsize=(10, 5 if has_thr else 3.2), sharex=True, squeeze=False
    )
    ax = axes[0][0]
    ax.plot(t, curves["human"], label="human", lw=1.2)
    ax.plot(t, curves["pred"], label="pilot", lw=1.0)
    ax.set_ylabel("steering (> 0 left)")
    ax.legend(loc="upper right")
    ax.set_title(title)
    if has_thr:
        ax = axes[1][0]
        ax.plot(t, curves["human_throttle"], label="human", lw=1.2)
        ax.plot(t, curves["pred_throttle"], label="pilot", lw=1.0)
        ax.set_ylabel("throttle")
    axes[-1][0].set_xlabel("time since the first pair (s)")
    fig.tight_layout()
    fig.savefig(folder / PLOT_FILES[0], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.scatter(curves["human"], curves["pred"], s=6, alpha=0.5)
    g = curves["gain"]
    xs = np.array([-1.0, 1.0])
    ax.plot(xs, xs, "k:", lw=0.8, label="slope 1")
    if math.isfinite(g.slope):
        ax.plot(xs, g.intercept + g.slope * xs, "r-", lw=1.2, label=f"fit: slope {g.slope:.2f}")
    ax.set_xlabel("human steering")
    ax.set_ylabel("pilot steering (lag removed for the fit)")
    ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(folder / PLOT_FILES[1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.2))
    lag = curves["lag"]
    ax.plot(curves["lags"] * curves["dt"], curves["corr"], "-")
    if math.isfinite(lag.seconds):
        ax.axvline(lag.seconds, color="r", lw=1, label=f"peak {lag.seconds:+.3f} s")
        ax.legend(loc="lower right")
    ax.set_xlabel("lag (s; > 0: pilot later than the human)")
    ax.set_ylabel("correlation r")
    fig.tight_layout()
    fig.savefig(folder / PLOT_FILES[2], dpi=100)
    plt.close(fig)
    return list(PLOT_FILES)


def check_pilot(
    model: str | Path,
    bag: str | Path,
    out: str | Path | None = None,
    cfg: PilotCheckConfig | None = None,
    *,
    image_topic: str | None = None,
    cmd_topic: str | None = None,
    threads: int = 1,
    driver: Any = None,
) -> dict[str, Any]:
    """Replay ``bag`` through ``model`` (a pilot ONNX file, or ``driver``: anything with
    ``predict`` and ``spec``) and score it; with ``out``, write report.json and the plots.

    Returns the report (JSON-ready): sources, frame counts, metrics, verdicts, passed.
    """
    cfg = cfg or PilotCheckConfig()
    if out is not None:
        from edgedrive.outputs import check_output_dir

        check_output_dir(out, sources=[bag])  # a bad --out fails now, not after the replay
    if driver is None:
        from edgedrive.perception.pilot import PilotDriver

        driver = PilotDriver(model, threads=threads)
    rep = replay_bag(bag, driver.predict, cfg, image_topic=image_topic, cmd_topic=cmd_topic)
    if len(rep.stamps) < 4:
        raise UserError(
            f"{bag}: only {len(rep.stamps)} of {rep.paired} paired frames gave a finite "
            f"prediction ({rep.invalid} non-finite, {rep.frames_in_bag} frames in the bag): "
            "too few to check a pilot"
        )
    has_thr = bool(getattr(driver.spec, "has_throttle", False)) and rep.command_type == "CarCommand"
    scored = score_signals(
        rep.stamps,
        rep.human_steering,
        rep.pred_steering,
        rep.latencies_s,
        cfg,
        invalid=rep.invalid,
        human_throttle=rep.human_throttle if has_thr else None,
        pred_throttle=rep.pred_throttle if has_thr else None,
    )
    curves = scored.pop("_curves")
    report = {
        "model": str(model),
        "bag": str(bag),
        "image_topic": rep.image_topic,
        "command_topic": rep.cmd_topic,
        "command_type": rep.command_type,
        "sync": {"queue_size": QUEUE_SIZE, "slop_s": SLOP_S, "stamp": "log time"},
        "frames": {
            "in_bag": rep.frames_in_bag,
            "paired": rep.paired,
            "scored": len(rep.stamps),
            "invalid_prediction": rep.invalid,
            "unpaired": rep.unpaired,
        },
        **scored,
    }
    if out is not None:
        from edgedrive.outputs import replaced_output

        with replaced_output(
            out, "edgedrive check pilot", sources=[bag], overwrite=True, relocate=True
        ) as work:
            try:
                report["plots"] = _plots(curves, work, f"{Path(model).name} on {Path(bag).name}")
            except ImportError as err:  # matplotlib is in the train extra, not the runtime
                report["plots"] = []
                report["plots_skipped"] = f"matplotlib is not installed ({err})"
            (work / REPORT_FILE).write_text(json.dumps(report, indent=2) + "\n")
    return report


def format_report(report: dict[str, Any]) -> str:
    """The verdict lines and frame counts of a :func:`check_pilot` report, for the terminal."""
    f = report["frames"]
    unpaired = ", ".join(f"{n} {r}" for r, n in f["unpaired"].items()) or "none"
    lines = [
        f"{report['model']} on {report['bag']} ({report['image_topic']} with "
        f"{report['command_topic']}, ApproximateTime queue {QUEUE_SIZE}, slop {SLOP_S:g} s)",
        f"frames: {f['in_bag']} in the bag, {f['paired']} paired, {f['scored']} scored, "
        f"{f['invalid_prediction']} non-finite predictions, unpaired: {unpaired}",
        *(v["line"] for v in report["verdicts"]),
        "verdict: " + ("PASS" if report["passed"] else "FAIL"),
    ]
    if report.get("plots_skipped"):
        lines.append(f"plots skipped: {report['plots_skipped']}")
    return "\n".join(lines)
