"""``edgedrive eval signs --world``: a sign detector driving the sign scenarios in closed loop.

``world`` picks the scenarios (:func:`scenarios_for`):

* ``scenarios``: the demo's set (:func:`edgedrive.eval.sign_scenarios.all_scenarios`: one
  sign of each class, a static and a crossing obstacle, a stale scan, the sign course);
* ``signs_route`` (the built-in course) or a copy of it: the sign course with its checkpoints;
* any other world name or YAML file: one drive from the world's start pose (``start`` in the
  file) for ``duration_s``, expecting the world's signs in the order they stand along its line
  from the start (or ``expect``), with no checkpoints. The robot drives straight and reacts to
  signs (the sign controller has no line follower), so a world whose signs do not lead it
  along its route ends early or with missed signs; the results say which.

Every scenario is scored by :func:`edgedrive.eval.sign_scenarios.run_scenario`. Writes
``results.json`` (a summary and every scenario's figures), ``confusion.png`` (sign actions:
rows the sign expected next, columns the sign acted on, "background" for none: a miss or an
action with nothing expected), ``tracks.png`` (top-down drives) and ``detections.png`` (a
frame with detections per scenario, when there is one).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgedrive.episodes import LOCAL, Placement, iter_episodes
from edgedrive.eval import sign_scenarios as ss
from edgedrive.geometry import wrap_angle
from edgedrive.signs import SIGN_CLASSES, sign_index

SCENARIO_SET = "scenarios"
RESULTS_FILE = "results.json"


def _start_pose(world: Any) -> tuple[float, float, float]:
    """The world's ``start`` (arc length, lateral offset, heading offset) as x, y m and yaw rad."""
    st = world.start
    path = world.path
    p = path.point_at(st.s)
    yaw = float(path.yaw_at(st.s))
    x = float(p[0] - st.lateral_offset * math.sin(yaw))
    y = float(p[1] + st.lateral_offset * math.cos(yaw))
    return x, y, wrap_angle(yaw + math.radians(st.yaw_offset_deg))


def signs_in_line_order(world: Any) -> list[str]:
    """The world's sign classes ordered by where they stand along its line from the start
    (projected onto the line; on an open line, signs behind the start are left out)."""
    from edgedrive.sim.objects import resolve_sign

    path = world.path
    s0 = world.start.s
    ahead: list[tuple[float, str]] = []
    for i, sg in enumerate(world.signs):
        placed = resolve_sign(world, i)
        s = path.project((placed.x, placed.y)).s - s0
        if world.line.closed:
            s %= path.length
        elif s < 0:
            continue
        ahead.append((s, sg.class_name))
    return [name for _, name in sorted(ahead, key=lambda t: t[0])]


def world_scenario(
    world: Any, duration_s: float = 60.0, expect: Sequence[str] | None = None
) -> ss.Scenario:
    """One drive on ``world`` (see the module docstring)."""
    expected = list(expect) if expect is not None else signs_in_line_order(world)
    for name in expected:
        sign_index(name)  # ValueError names the allowed classes
    return ss.Scenario(
        world.name,
        world,
        _start_pose(world),
        duration_s,
        expected_signs=expected,
        end_after_done_s=1.5 if expected else None,
        description=f"{world.name} from its start pose, expecting {', '.join(expected) or 'no sign'}",
    )


def scenarios_for(
    world: str, duration_s: float = 60.0, expect: Sequence[str] | None = None
) -> list[ss.Scenario]:
    """The scenarios ``--world`` names (see the module docstring); ConfigError for a bad world."""
    from edgedrive.sim.world import load_world

    if world == SCENARIO_SET:
        return ss.all_scenarios()
    spec = load_world(world)
    if spec.name == ss.COURSE_WORLD and expect is None:
        return [ss.course_scenario(spec)]
    return [world_scenario(spec, duration_s, expect)]


def action_confusion(results: Sequence[ss.ScenarioResult], expected: Sequence[Sequence[str]]):
    """(11, 11) counts: each sign action paired in order with the sign expected next.

    An action on the expected sign is on the diagonal; on another expected later sign, the ones
    skipped are misses (column background); on a sign not expected, it is paired with the
    expected one (a misread); with nothing expected left, row background.
    """
    n = len(SIGN_CLASSES)
    cm = np.zeros((n + 1, n + 1), dtype=np.int64)
    for r, exp in zip(results, expected, strict=True):
        i = 0
        for e in r.events:
            a = sign_index(e["sign"])
            rest = [sign_index(x) for x in exp[i:]]
            if a in rest:
                j = rest.index(a)
                for skipped in rest[:j]:
                    cm[skipped, n] += 1
                cm[a, a] += 1
                i += j + 1
            elif rest:
                cm[rest[0], a] += 1
                i += 1
            else:
                cm[n, a] += 1
        for missed in exp[i:]:
            cm[sign_index(missed), n] += 1
    return cm


def _pictures(out: Path, scenarios, results) -> dict[str, str]:
    from edgedrive.media import contact_sheet, write_png
    from edgedrive.sim.objects import WorldObjects
    from edgedrive.sim.topdown import draw_topdown

    pics: dict[str, str] = {}
    tiles = []
    for sc, r in zip(scenarios, results, strict=True):
        posts = [(np.array([s.x, s.y]), (200, 0, 0)) for s in WorldObjects(sc.world).signs]
        cps = [(np.array(c), (0, 140, 255)) for c in sc.checkpoints]
        track = np.column_stack([r.trace["x"], r.trace["y"]])
        img = draw_topdown(
            sc.world, [(r.detector, track, (0, 0, 230))], px_per_m=60.0, markers=posts + cps
        )
        tiles.append((f"{r.name}: {'passed' if r.passed else 'FAILED'}", img))
    if tiles:
        write_png(out / "tracks.png", contact_sheet(tiles, columns=min(3, len(tiles)), width=360))
        pics["tracks"] = "tracks.png"
    snaps = [(r.name, r.snapshot) for r in results if r.snapshot is not None]
    if snaps:
        write_png(
            out / "detections.png",
            contact_sheet(snaps[:12], columns=min(3, len(snaps)), width=360),
        )
        pics["detections"] = "detections.png"
    return pics


@dataclass(frozen=True)
class DetectorSpec:
    """How a task opens the detector itself: the ONNX file, its confidence and threads, and
    the URL it came from (fetched on a machine that lacks the file)."""

    path: str
    conf: float
    threads: int = 1
    source: str | None = None

    def open(self) -> Any:
        from edgedrive.perception.yolo_onnx import open_sign_detector
        from edgedrive.storage.paths import local_copy

        path = local_copy(self.path, self.source)
        return open_sign_detector(path, conf=self.conf, threads=self.threads)


@dataclass(frozen=True)
class ScenarioJob:
    """One scenario as a task (a pool worker or a Ray task)."""

    scenario: Any
    detector: DetectorSpec
    sign_profile: str
    detect_every: int
    seed: int


def run_scenario_task(job: ScenarioJob) -> ss.ScenarioResult:
    """Open the detector and drive one scenario: what the serial loop does for each."""
    return ss.run_scenario(
        job.scenario, job.detector.open(), sign_profile=job.sign_profile,
        detect_every=job.detect_every, seed=job.seed,
    )  # fmt: skip


def run_closed_loop(
    detector: Any,
    world: str,
    out: str | Path,
    duration_s: float = 60.0,
    expect: Sequence[str] | None = None,
    seed: int = 0,
    detect_every: int = 1,
    sign_profile: str = "camera",
    model: str = "",
    progress: bool = True,
    *,
    placement: Placement = LOCAL,
    detector_spec: DetectorSpec | None = None,
) -> dict[str, Any]:
    """Drive the scenarios of ``world`` with ``detector``; write the results and pictures.

    By default the scenarios run one after another with ``detector``. Placed elsewhere
    (``placement``: ``jobs`` > 1 or ``engine="ray"``) each scenario is a task (:func:`edgedrive.episodes.iter_episodes`) that
    opens its own detector from ``detector_spec``; a scenario is a pure function of its
    world, seed and detector, so the results are the same.
    """
    from edgedrive.detection_metrics import save_confusion_png
    from edgedrive.progress import progress_bar

    scenarios = scenarios_for(world, duration_s, expect)
    results = []
    bar = progress_bar(total=len(scenarios), desc="scenarios", unit="run", disable=not progress)
    if placement.in_process:
        for sc in scenarios:
            results.append(
                ss.run_scenario(
                    sc, detector, sign_profile=sign_profile, detect_every=detect_every, seed=seed
                )
            )
            bar.update(1)
    else:
        if detector_spec is None:
            raise ValueError("run_closed_loop: tasks need a detector_spec to open the detector")
        tasks = [ScenarioJob(sc, detector_spec, sign_profile, detect_every, seed)
                 for sc in scenarios]  # fmt: skip
        for r in iter_episodes(run_scenario_task, tasks, placement):
            results.append(r)
            bar.update(1)
    bar.close()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cm = action_confusion(results, [sc.expected_signs for sc in scenarios])
    save_confusion_png(cm, SIGN_CLASSES, out / "confusion.png")
    pictures = {"confusion": "confusion.png", **_pictures(out, scenarios, results)}
    doc = {
        "mode": "closed_loop",
        "model": model,
        "detector": type(detector).__name__,
        "world": world,
        "seed": seed,
        "detect_every": detect_every,
        "sign_profile": sign_profile,
        "summary": ss.summarize(results),
        "scenarios": [
            {**r.to_dict(), "expected_signs": sc.expected_signs, "description": sc.description}
            for sc, r in zip(scenarios, results, strict=True)
        ],
        "action_confusion": {
            "rows": "sign expected next (last = background: nothing expected)",
            "cols": "sign acted on (last = background: missed)",
            "labels": [*SIGN_CLASSES, "background"],
            "matrix": cm.tolist(),
        },
        "pictures": pictures,
    }
    (out / RESULTS_FILE).write_text(json.dumps(doc, indent=1, default=str) + "\n", "utf-8")
    return doc


def format_closed_loop(doc: dict[str, Any]) -> str:
    """One line per scenario and the totals."""
    lines = []
    for r in doc["scenarios"]:
        failed = [c["name"] for c in r["checks"] if not c["ok"]]
        lines.append(
            f"  {r['name']:<20} {'passed' if r['passed'] else 'FAILED':<7} sign actions "
            f"{r['actions_correct']} correct, {r['actions_wrong']} wrong, {r['actions_missed']} "
            f"missed; collisions {r['collisions']}"
            + (f"; failed checks: {', '.join(failed)}" if failed else "")
        )
    s = doc["summary"]
    lines.append(f"{s['passed']}/{s['scenarios']} scenarios passed, {s['collisions']} collisions")
    return "\n".join(lines)
