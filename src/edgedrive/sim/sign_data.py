"""Sign-detection datasets from the simulator: random sign scenes, exact boxes, counted skips.

Each *episode* is one random world built in code (:func:`random_sign_world`): a floor of a random
texture and colour, a tape line, signs of every class at random positions, heights, sizes and
yaws, and a few boxes and cylinders that occlude them. The robot (a TurtleBot 4 with
the ``turtlebot4_yolo`` camera, 300x150 px) is placed at random poses looking at one of the signs, from
0.3..2.4 m and up to 60 deg off the sign's normal, with the sign anywhere across the image
(sometimes cut by the border); a few frames look anywhere (negatives). One episode is one
session, so frames of one scene never straddle train and validation/test.

Splits: train and val sessions are separate scenes under the *training* conditions; test
sessions are scenes from a separate random stream under *held-out* conditions (see
:class:`SignDataConfig`). Splits are fixed per session with the writer's ``split_overrides``.

The box rule (:func:`classify_sign`, applied to a frame by :func:`label_signs`) is the one
place that decides what a sign in view is; the simulator's
:class:`~edgedrive.sim.objects.SignTruth` reports geometry only. Per sign:

1. the back of a sign (``facing`` false) shows no symbol: it is background (counted ``back``);
2. a box under ``min_height_px`` (default :data:`MIN_SIGN_HEIGHT_PX`, 16 px) tall or
   ``min_width_px`` wide is *tiny*: too small for its class to be read (below 16 px the speed
   digits blur together even in an ideal rendering), so not a label and not a reason to drop
   the frame (counted ``tiny``, its box listed in the sample's ``provenance.ignored``: an
   ignore region, where the metrics count a detection neither way and the one-class box stage
   of the detector may still learn "a sign is here");
3. in label view (:func:`in_label_view`: front seen within 75 deg, >= 50 % visible after
   occlusion and truncation, >= 8 px tall): a label box (the full, amodal box clipped to the
   image), unless its *legend* (``sign_faces.legend_box``: the speed signs' leading digit,
   the only part in which the three differ) cannot be read: less than ``min_legend_fraction``
   (default :data:`MIN_LEGEND_VISIBLE_FRACTION`, 0.75) of it is visible (cut by the border or
   hidden by an occluder, the sign shows "0" or less, which is every speed class), or the
   box is narrower than ``min_legend_width_px`` (default :data:`MIN_LEGEND_WIDTH_PX`, 12 px:
   seen obliquely, the digits merge; ``sign_faces.speed_legibility_sheet``). Such a sign is an
   ignore region like a tiny one (counted ``illegible``, the frame kept, the box stage may
   learn it as a sign);
4. otherwise (occluded, truncated or oblique): if less than ``hidden_below_fraction`` of the
   shape is visible it is background too (counted ``hidden``, listed as ignored); else the sign is
   recognisable but not a label: an ignore region counted and listed by its reason
   (``ignore_occluded``, ``ignore_truncated``, ``ignore_oblique``), the frame kept
   (``ignore_policy="keep"``, the default). ``edgedrive.learn.signs`` teaches its box stage
   that these are signs, so the frame teaches nothing wrong. For a trainer whose losses have
   no ignore regions (a frame's unlabeled pixels are all background to them, and it would
   learn that a half-visible stop sign is background), ``ignore_policy="drop"`` drops such
   frames instead, counted by reason (``frame_dropped_ignore_*``).

Frames whose pose would put the robot inside an obstacle or post are not rendered (counted
``pose_in_collision``). Nothing is dropped silently: :func:`build_sign_dataset` returns (and
writes to ``sign_data_stats.json``) every count by reason.

No horizontal-flip augmentation happens here (the trainer flips with the class swapped).
This module is robot-side: no torch.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from edgedrive.camera import load_camera
from edgedrive.config import StrictModel, load_model
from edgedrive.geometry import wrap_angle
from edgedrive.outputs import record_in_marker
from edgedrive.parallel import process_pool
from edgedrive.signs import MIN_SIGN_HEIGHT_PX, SIGN_CLASSES
from edgedrive.sim.objects import SignTruth
from edgedrive.sim.textures import FloorTexture
from edgedrive.sim.world import (
    BoxObstacleSpec,
    CylinderObstacleSpec,
    FloorSpec,
    LineSpec,
    SignSpec,
    WorldSpec,
)
from edgedrive.types import Detection

TRAIN_CONDITIONS: tuple[str, ...] = ("nominal", "warm", "cool", "textured", "noisy", "mixed")
HELD_OUT_CONDITIONS: tuple[str, ...] = ("dim", "bright", "shadows", "spotlight")
STATS_FILE = "sign_data_stats.json"
# The label rule's numbers, in one place (the box rule of the module docstring; docs/signs.md).
# A label's face is seen from the front within this angle (deg) of its normal ...
LABEL_MAX_VIEW_ANGLE_DEG = 75.0
# ... with at least this share of its shape visible (after occlusion and truncation) ...
LABEL_MIN_VISIBLE_FRACTION = 0.5
# ... and a box at least this tall (px): the least a face can be and still be a label at all.
# The datasets ask for more (min_height_px, MIN_SIGN_HEIGHT_PX: its class must be readable).
LABEL_MIN_HEIGHT_PX = 8.0
# A face with a legend is a label only with this share of the legend visible and a box at
# least this wide (px).
MIN_LEGEND_VISIBLE_FRACTION = 0.75
MIN_LEGEND_WIDTH_PX = 12.0
# The closed-loop scenarios' oracle detector reports the label-view signs from this height
# (px): about where a trained detector starts to fire (a sign ~1.9 m away, 300x150 camera).
DETECTABLE_MIN_HEIGHT_PX = 10.0

_FLOOR_SIZE_M = 4.0
_SIGN_AREA_M = 1.5  # signs stand within +-this of the origin, m


class SignDataConfig(StrictModel):
    """How much sign data, from which conditions, and the box rules (px, m, deg)."""

    camera: str = "turtlebot4_yolo"
    robot: str = "turtlebot4"
    train_episodes: Annotated[int, Field(ge=1)] = 320
    val_episodes: Annotated[int, Field(ge=0)] = 20
    test_episodes: Annotated[int, Field(ge=0)] = 48
    frames_per_episode: Annotated[int, Field(ge=1, le=1000)] = 20
    train_conditions: list[str] = Field(default_factory=lambda: list(TRAIN_CONDITIONS))
    test_conditions: list[str] = Field(default_factory=lambda: list(HELD_OUT_CONDITIONS))
    signs_per_world: tuple[Annotated[int, Field(ge=1)], Annotated[int, Field(ge=1)]] = (8, 14)
    obstacles_per_world: tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]] = (1, 4)
    distance_m: tuple[Annotated[float, Field(gt=0.1)], Annotated[float, Field(gt=0.1)]] = (
        0.3,
        1.8,
    )
    max_approach_deg: Annotated[float, Field(ge=0, le=85)] = 60.0
    negative_fraction: Annotated[float, Field(ge=0, le=1)] = 0.08
    min_height_px: Annotated[float, Field(ge=1)] = MIN_SIGN_HEIGHT_PX
    min_width_px: Annotated[float, Field(ge=1)] = 5.0
    hidden_below_fraction: Annotated[float, Field(ge=0, le=1)] = 0.2
    min_legend_fraction: Annotated[float, Field(ge=0, le=1)] = MIN_LEGEND_VISIBLE_FRACTION
    min_legend_width_px: Annotated[float, Field(ge=0)] = MIN_LEGEND_WIDTH_PX
    ignore_policy: Literal["drop", "keep"] = "keep"
    texture_resolution_m: Annotated[float, Field(gt=0.0005, le=0.02)] = 0.004
    jpeg_quality: Annotated[int, Field(ge=50, le=100)] = 95

    @classmethod
    def quick(cls) -> SignDataConfig:
        """The tiny set the quick demo and its end-to-end test use."""
        return cls(train_episodes=16, val_episodes=2, test_episodes=4, frames_per_episode=12)


def load_sign_data_config(path: str | Path) -> SignDataConfig:
    """A :class:`SignDataConfig` from YAML (errors name the file and the field)."""
    return load_model(SignDataConfig, path)


# ----------------------------------------------------------------------------- box rule


@dataclass
class FrameLabel:
    """What :func:`label_signs` made of one frame's signs."""

    boxes: list[dict[str, float | int]]  # label boxes (class_id, x1, y1, x2, y2), px
    ignored: list[dict[str, Any]]  # boxes that are neither labels nor reasons to drop
    counts: Counter[str] = field(default_factory=Counter)  # per sign, by rule
    drop_reason: str | None = None  # set when the frame must be dropped (policy "drop")


def in_label_view(t: SignTruth, min_height_px: float = LABEL_MIN_HEIGHT_PX) -> bool:
    """Whether a sign is seen well enough to be a label: its front within
    :data:`LABEL_MAX_VIEW_ANGLE_DEG`, at least :data:`LABEL_MIN_VISIBLE_FRACTION` visible and
    its box at least ``min_height_px`` (and :data:`LABEL_MIN_HEIGHT_PX`) tall."""
    return (
        t.facing
        and t.view_angle_deg <= LABEL_MAX_VIEW_ANGLE_DEG
        and t.visible_fraction >= LABEL_MIN_VISIBLE_FRACTION
        and t.height_px >= max(min_height_px, LABEL_MIN_HEIGHT_PX)
    )


class OracleDetector:
    """Ground-truth sign labels as detections (confidence 1.0), for tests without a model.

    Takes the simulator's :class:`SignTruth` list; keeps the signs in label view
    (:func:`~edgedrive.sim.sign_data.in_label_view`) with a box at least ``min_height_px``
    tall (default :data:`~edgedrive.sim.sign_data.DETECTABLE_MIN_HEIGHT_PX`).
    """

    def __init__(self, min_height_px: float = DETECTABLE_MIN_HEIGHT_PX):
        self.min_height_px = min_height_px

    def from_truth(self, signs: Sequence[SignTruth]) -> list[Detection]:
        out = []
        for t in signs:
            if in_label_view(t, self.min_height_px):
                x1, y1, x2, y2 = t.box_xyxy
                out.append(Detection(t.class_id, 1.0, x1, y1, x2, y2, SIGN_CLASSES[t.class_id]))
        return out


# The box rule's thresholds default to SignDataConfig's, the one place they are set.
_RULE = SignDataConfig()


def classify_sign(
    t: SignTruth,
    *,
    min_height_px: float = _RULE.min_height_px,
    min_width_px: float = _RULE.min_width_px,
    hidden_below_fraction: float = _RULE.hidden_below_fraction,
    min_legend_fraction: float = _RULE.min_legend_fraction,
    min_legend_width_px: float = _RULE.min_legend_width_px,
) -> str:
    """The box rule for one sign in view: ``"label"``, ``"back"`` (background), or the reason
    of an ignore region (``"tiny"``, ``"illegible"``, ``"hidden"``, ``"ignore_oblique"``,
    ``"ignore_truncated"``, ``"ignore_occluded"``; the last three may drop a frame)."""
    if not t.facing:
        return "back"
    if t.height_px < min_height_px or t.width_px < min_width_px:
        return "tiny"
    if in_label_view(t):
        legend = t.legend_visible_fraction
        if legend is not None and (
            legend < min_legend_fraction or t.width_px < min_legend_width_px
        ):
            return "illegible"
        return "label"
    if t.visible_fraction < hidden_below_fraction:
        return "hidden"
    if (
        t.view_angle_deg > LABEL_MAX_VIEW_ANGLE_DEG
        and t.visible_fraction >= LABEL_MIN_VISIBLE_FRACTION
    ):
        return "ignore_oblique"
    if t.truncated:
        return "ignore_truncated"
    return "ignore_occluded"


def _box_dict(t: SignTruth) -> dict[str, float | int]:
    x1, y1, x2, y2 = t.box_xyxy
    return {"class_id": int(t.class_id), "x1": x1, "y1": y1, "x2": x2, "y2": y2}


def label_signs(
    signs: Sequence[SignTruth],
    *,
    min_height_px: float = _RULE.min_height_px,
    min_width_px: float = _RULE.min_width_px,
    hidden_below_fraction: float = _RULE.hidden_below_fraction,
    ignore_policy: Literal["drop", "keep"] = _RULE.ignore_policy,
    min_legend_fraction: float = _RULE.min_legend_fraction,
    min_legend_width_px: float = _RULE.min_legend_width_px,
) -> FrameLabel:
    """Apply the box rule of the module docstring to one frame's sign ground truth."""
    out = FrameLabel([], [])
    for t in signs:
        why = classify_sign(
            t,
            min_height_px=min_height_px,
            min_width_px=min_width_px,
            hidden_below_fraction=hidden_below_fraction,
            min_legend_fraction=min_legend_fraction,
            min_legend_width_px=min_legend_width_px,
        )
        out.counts[why] += 1
        if why == "back":
            continue
        if why == "label":
            out.boxes.append(_box_dict(t))
            continue
        out.ignored.append({**_box_dict(t), "reason": why})
        if why.startswith("ignore_") and ignore_policy == "drop" and out.drop_reason is None:
            out.drop_reason = why
    return out


# ----------------------------------------------------------------------------- scenes


def _rgb(rng: np.random.Generator, lo: int = 0, hi: int = 256) -> tuple[int, int, int]:
    return tuple(int(v) for v in rng.integers(lo, hi, 3))  # type: ignore[return-value]


def random_sign_world(rng: np.random.Generator, name: str = "sign_scene") -> WorldSpec:
    """A random 4x4 m world with signs of every class, a tape line and a few occluders."""
    n_signs = int(rng.integers(8, 15))
    return _random_world(rng, name, n_signs, int(rng.integers(1, 5)))


def _random_world(rng: np.random.Generator, name: str, n_signs: int, n_obst: int) -> WorldSpec:
    half = _FLOOR_SIZE_M / 2
    textures = list(FloorTexture)
    floor = FloorSpec(
        size=(_FLOOR_SIZE_M, _FLOOR_SIZE_M),
        texture=textures[int(rng.integers(len(textures)))],
        color=_rgb(rng, 60, 235),
        texture_scale=float(rng.uniform(0.5, 2.0)),
        wall_color=_rgb(rng, 120, 250),
        beyond_color=_rgb(rng, 40, 160),
    )
    a = rng.uniform(0, math.pi)
    d = np.array([math.cos(a), math.sin(a)]) * (half - 0.2)
    mid = rng.uniform(-0.5, 0.5, 2)
    line = LineSpec(
        waypoints=[tuple(map(float, -d)), tuple(map(float, mid)), tuple(map(float, d))],
        closed=False,
        width=float(rng.uniform(0.015, 0.03)),
        color=_rgb(rng, 0, 60) if rng.random() < 0.8 else _rgb(rng, 150, 255),
    )
    # Every class at least once per scene (then random ones), so classes stay balanced.
    classes = list(rng.permutation(len(SIGN_CLASSES)))
    classes += list(rng.integers(0, len(SIGN_CLASSES), max(0, n_signs - len(classes))))
    classes = classes[: max(n_signs, 1)]
    placed: list[tuple[float, float]] = []
    signs = []
    for c in classes:
        for _ in range(30):
            x, y = rng.uniform(-_SIGN_AREA_M, _SIGN_AREA_M, 2)
            if all(math.hypot(x - px, y - py) > 0.3 for px, py in placed):
                break
        placed.append((float(x), float(y)))
        signs.append(
            SignSpec(
                class_name=SIGN_CLASSES[int(c)],
                x=float(x),
                y=float(y),
                yaw_deg=float(rng.uniform(-180, 180)),
                size=float(rng.uniform(0.085, 0.12)),
                post_height=float(rng.uniform(0.05, 0.16)),
                post_color=_rgb(rng, 90, 200),
                back_color=_rgb(rng, 120, 210),
            )
        )
    obstacles: list[BoxObstacleSpec | CylinderObstacleSpec] = []
    for _ in range(n_obst):
        cx, cy = (float(v) for v in rng.uniform(-_SIGN_AREA_M, _SIGN_AREA_M, 2))
        if min(math.hypot(cx - px, cy - py) for px, py in placed) < 0.15:
            continue
        if rng.random() < 0.6:
            sx, sy, sz = rng.uniform(0.06, 0.2, 3)
            obstacles.append(
                BoxObstacleSpec(
                    type="box",
                    center=(cx, cy),
                    size=(float(sx), float(sy), float(sz) + 0.05),
                    yaw_deg=float(rng.uniform(0, 90)),
                    color=_rgb(rng, 30, 230),
                )
            )
        else:
            obstacles.append(
                CylinderObstacleSpec(
                    type="cylinder",
                    center=(cx, cy),
                    radius=float(rng.uniform(0.03, 0.08)),
                    height=float(rng.uniform(0.1, 0.3)),
                    color=_rgb(rng, 30, 230),
                )
            )
    return WorldSpec(
        name=name,
        floor=floor,
        line=line,
        signs=signs,
        obstacles=obstacles,  # type: ignore[arg-type]
    )


def _random_pose(
    rng: np.random.Generator, world_signs, cfg: SignDataConfig, half_fov: float
) -> tuple[float, float, float]:
    """A robot pose (x, y, yaw; m, rad) looking at a random sign, or anywhere (negatives)."""
    lim = _FLOOR_SIZE_M / 2 - 0.25
    if rng.random() < cfg.negative_fraction:
        x, y = rng.uniform(-lim, lim, 2)
        return float(x), float(y), float(rng.uniform(-math.pi, math.pi))
    s = world_signs[int(rng.integers(len(world_signs)))]
    lo, hi = cfg.distance_m
    dist = math.exp(rng.uniform(math.log(lo), math.log(hi)))  # log-uniform: as many near as far
    app = s.yaw + math.radians(rng.uniform(-cfg.max_approach_deg, cfg.max_approach_deg))
    x = float(np.clip(s.x + dist * math.cos(app), -lim, lim))
    y = float(np.clip(s.y + dist * math.sin(app), -lim, lim))
    bearing = math.atan2(s.y - y, s.x - x)
    # The sign anywhere across the image, a little beyond its edges now and then.
    yaw = bearing + rng.uniform(-1.08, 1.08) * half_fov
    return x, y, float(wrap_angle(yaw))


@dataclass(frozen=True)
class EpisodeJob:
    """One episode to render: its session name, split, condition and seed."""

    session: str
    split: str
    condition: str
    seed: int


def render_episode(job: EpisodeJob, cfg: SignDataConfig) -> dict[str, Any]:
    """Render one episode; returns its frames (BGR, label, provenance) and counts."""
    from edgedrive.sim.simulator import Simulator

    rng = np.random.default_rng([job.seed, 0x5167])
    lo, hi = cfg.signs_per_world
    olo, ohi = cfg.obstacles_per_world
    world = _random_world(
        rng, job.session, int(rng.integers(lo, hi + 1)), int(rng.integers(olo, ohi + 1))
    )
    cam = load_camera(cfg.camera)
    half_fov = math.atan2(cam.width / 2, cam.fx)
    sim = Simulator(
        world,
        robot=cfg.robot,
        camera=cam,
        condition=job.condition,
        seed=job.seed,
        texture_resolution=cfg.texture_resolution_m,
    )
    counts: Counter[str] = Counter()
    frames = []
    attempts = 0
    while len(frames) < cfg.frames_per_episode and attempts < cfg.frames_per_episode * 8:
        attempts += 1
        pose = _random_pose(rng, sim.objects.signs, cfg, half_fov)
        if sim.objects.clearance(pose[0], pose[1], sim.robot_spec.footprint_radius) <= 0.0:
            counts["pose_in_collision"] += 1
            continue
        obs = sim.reset(pose=pose, rebuild_scene=False)
        counts["frames_rendered"] += 1
        fl = label_signs(
            obs.signs,
            min_height_px=cfg.min_height_px,
            min_width_px=cfg.min_width_px,
            hidden_below_fraction=cfg.hidden_below_fraction,
            ignore_policy=cfg.ignore_policy,
            min_legend_fraction=cfg.min_legend_fraction,
            min_legend_width_px=cfg.min_legend_width_px,
        )
        counts.update({f"sign_{k}": v for k, v in fl.counts.items()})
        if fl.drop_reason is not None:
            counts[f"frame_dropped_{fl.drop_reason}"] += 1
            continue
        assert obs.image is not None
        prov = {
            "stamp": None,
            "world": job.session,
            "condition": job.condition,
            "pose": [round(v, 4) for v in pose],
            "ignored": fl.ignored,
            "source": "edgedrive.sim.sign_data",
        }
        frames.append((obs.image.data, {"boxes": fl.boxes}, prov))
        counts["frames_kept"] += 1
        counts["boxes"] += len(fl.boxes)
        if not fl.boxes:
            counts["frames_negative"] += 1
    if len(frames) < cfg.frames_per_episode:
        counts["frames_short"] += cfg.frames_per_episode - len(frames)
    return {"job": job, "frames": frames, "counts": counts}


def plan_episodes(cfg: SignDataConfig, seed: int = 0) -> list[EpisodeJob]:
    """Sessions: train/val scenes under training conditions, test scenes (another seed
    stream) under held-out conditions. Conditions cycle so each gets a fair share."""
    jobs = []
    for split, n, conds, base in (
        ("train", cfg.train_episodes, cfg.train_conditions, 1_000_000),
        ("val", cfg.val_episodes, cfg.train_conditions, 2_000_000),
        ("test", cfg.test_episodes, cfg.test_conditions, 3_000_000),
    ):
        if n and not conds:
            raise ValueError(f"sign data: {split} needs at least one condition")
        for i in range(n):
            cond = conds[i % len(conds)]
            jobs.append(
                EpisodeJob(f"sim_{split}_{i:04d}_{cond}", split, cond, base + seed * 10_000 + i)
            )
    return jobs


def _render_star(args: tuple[EpisodeJob, SignDataConfig]) -> dict[str, Any]:
    return render_episode(*args)


def build_sign_dataset(
    out_dir: str | Path,
    cfg: SignDataConfig | None = None,
    seed: int = 0,
    jobs: int = 1,
    yolo_dir: str | Path | None = None,
    overwrite: bool = True,
    progress: bool = False,
) -> dict[str, Any]:
    """Render every episode of ``cfg`` and write a ``boxes`` dataset to ``out_dir``.

    Returns (and writes to ``out_dir/sign_data_stats.json``) the counts by reason, samples and
    boxes per split and class, and the time taken. With ``yolo_dir`` the dataset is also
    exported to YOLO format there (:func:`edgedrive.data.exporters.export_yolo`).
    """
    from edgedrive.data.dataset import DatasetWriter

    cfg = cfg or SignDataConfig()
    cam = load_camera(cfg.camera)
    plan = plan_episodes(cfg, seed)
    t0 = time.perf_counter()
    writer = DatasetWriter(
        out_dir,
        "boxes",
        classes=list(SIGN_CLASSES),
        image_size=(cam.width, cam.height),
        split_overrides={j.session: j.split for j in plan},
        jpeg_quality=cfg.jpeg_quality,
        overwrite=overwrite,
        created_by="edgedrive.sim.sign_data",
        notes="simulator sign scenes; box rule in edgedrive.sim.sign_data",
    )
    counts: Counter[str] = Counter()
    per_class: dict[str, Counter[str]] = {s: Counter() for s in ("train", "val", "test")}
    conditions: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    args = [(j, cfg) for j in plan]
    with writer:  # a failure deletes the half-written dataset; out_dir stays as it was
        if jobs > 1:
            with process_pool(jobs) as pool:
                results = pool.map(_render_star, args, chunksize=2)
                done = _write_all(
                    writer, results, counts, per_class, conditions, progress, len(plan)
                )
        else:
            results = map(_render_star, args)
            done = _write_all(writer, results, counts, per_class, conditions, progress, len(plan))
    stats: dict[str, Any] = {
        "episodes": done,
        "samples": writer.split_counts,
        "counts": dict(sorted(counts.items())),
        "boxes_per_class": {
            sp: {SIGN_CLASSES[int(k)]: v for k, v in sorted(c.items())}
            for sp, c in per_class.items()
        },
        "conditions": {sp: sorted(set(c)) for sp, c in conditions.items()},
        "rules": {
            "min_height_px": cfg.min_height_px,
            "min_width_px": cfg.min_width_px,
            "hidden_below_fraction": cfg.hidden_below_fraction,
            "min_legend_fraction": cfg.min_legend_fraction,
            "min_legend_width_px": cfg.min_legend_width_px,
            "ignore_policy": cfg.ignore_policy,
        },
        "config": cfg.model_dump(mode="json"),
        "seed": seed,
        "time_s": round(time.perf_counter() - t0, 1),
    }
    if yolo_dir is not None:
        from edgedrive.data.exporters import export_yolo

        rep = export_yolo(out_dir, yolo_dir, overwrite=True)
        stats["yolo"] = {
            "dir": str(yolo_dir),
            "exported": rep.exported,
            "problems": len(rep.problems),
        }
    Path(out_dir, STATS_FILE).write_text(json.dumps(stats, indent=2) + "\n", encoding="utf-8")
    record_in_marker(out_dir, STATS_FILE)  # so that a rebuild may replace it
    return stats


def _write_all(writer, results, counts, per_class, conditions, progress, total) -> int:
    done = 0
    for res in results:
        job: EpisodeJob = res["job"]
        counts.update(res["counts"])
        conditions[job.split].append(job.condition)
        for k, (img, label, prov) in enumerate(res["frames"]):
            writer.add(img, label, job.session, prov, sample_id=f"{job.session}-{k:04d}")
            per_class[job.split].update(int(b["class_id"]) for b in label["boxes"])
        done += 1
        if progress and (done % 10 == 0 or done == total):
            print(f"      sign data: {done}/{total} episodes", flush=True)
    return done
