"""Pass/fail targets for the eval verbs: ``--require laps=1.0,cte_mean_cm=3``.

Each eval verb names its metrics with the direction that is better; a requirement is met when
the measured value is at least (higher is better) or at most (lower is better) the target.
:func:`verdict` gives the one line each eval verb ends with, and whether every target was met,
so a script can tell a run that missed its targets from one that met them by the exit code.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from edgedrive.errors import UserError


@dataclass(frozen=True)
class Metric:
    """A figure an eval verb reports: higher or lower is better, and what it is (with units)."""

    higher_is_better: bool
    description: str


LINE_METRICS: dict[str, Metric] = {
    "laps": Metric(True, "fraction of the attempted laps completed, over every run"),
    "cte_mean_cm": Metric(False, "mean cross-track error (cm) of the worst run"),
    "cte_max_cm": Metric(False, "largest cross-track error (cm) of any run"),
}

PILOT_METRICS: dict[str, Metric] = {
    "laps": Metric(True, "fraction of the target laps completed without take-over, worst model"),
    "autonomy_pct": Metric(True, "autonomy (%) of the worst model"),
    "interventions": Metric(False, "take-overs of the worst model"),
    "cte_mean_cm": Metric(False, "mean cross-track error (cm) of the worst model"),
    "cte_p95_cm": Metric(False, "P95 cross-track error (cm) of the worst model"),
}

SIGNS_OFFLINE_METRICS: dict[str, Metric] = {
    "map50": Metric(True, "mAP at IoU 0.5"),
    "recall_min": Metric(True, "the lowest per-class recall at the operating confidence"),
    "precision_min": Metric(True, "the lowest per-class precision at the operating confidence"),
}

SIGNS_CLOSED_LOOP_METRICS: dict[str, Metric] = {
    "scenarios": Metric(True, "fraction of the scenarios passed"),
    "collisions": Metric(False, "collisions, all scenarios"),
    "actions_wrong": Metric(False, "sign actions taken wrongly, all scenarios"),
    "actions_missed": Metric(False, "sign actions missed, all scenarios"),
}


def parse_requirements(text: str, metrics: Mapping[str, Metric]) -> dict[str, float]:
    """``name=value,...`` as a dict; an unknown name or a value that is not a finite number is
    a :class:`UserError` naming it and the known metrics."""
    out: dict[str, float] = {}
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, sep, value = part.partition("=")
        name = name.strip()
        if not sep or name not in metrics:
            known = ", ".join(f"{k} ({'>=' if m.higher_is_better else '<='})" for k, m in
                              metrics.items())  # fmt: skip
            what = f"unknown metric {name!r}" if sep else f"{part!r} is not NAME=VALUE"
            raise UserError(f"--require: {what}; known: {known}")
        try:
            target = float(value)
        except ValueError:
            target = math.nan
        if not math.isfinite(target):
            raise UserError(f"--require {name}: expected a number, got {value.strip()!r}")
        out[name] = target
    if not out:
        raise UserError("--require: expected NAME=VALUE[,NAME=VALUE...]")
    return out


def verdict(
    values: Mapping[str, float | None],
    required: Mapping[str, float] | None,
    metrics: Mapping[str, Metric],
) -> tuple[bool, str]:
    """(every requirement met, the verdict line). ``values`` holds what was measured (None:
    not measured, which fails a requirement on it); the line shows each value, and for each
    requirement its target and whether it was met."""
    shown = []
    failed = []
    for name in metrics:
        v = values.get(name)
        text = "-" if v is None else f"{v:.3g}"
        if required and name in required:
            target = required[name]
            better = metrics[name].higher_is_better
            ok = v is not None and math.isfinite(v) and (v >= target if better else v <= target)
            text += f" ({'>=' if better else '<='} {target:g}: {'ok' if ok else 'FAILED'})"
            if not ok:
                failed.append(name)
        shown.append(f"{name} {text}")
    if not required:
        return True, "verdict: " + ", ".join(shown)
    if failed:
        return False, f"verdict: FAIL ({', '.join(failed)}): " + ", ".join(shown)
    return True, "verdict: PASS: " + ", ".join(shown)
