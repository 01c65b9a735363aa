"""Synthetic sign-detection data: sign faces composited onto floor-like scenes, exact boxes.

numpy and OpenCV only (no torch), so it runs anywhere. Images are the TurtleBot 4 sign camera's
size (:data:`SIGN_CAMERA`'s profile: 300x150 px).

Each sign is the face from :func:`edgedrive.sim.sign_faces.draw_sign_face`, warped by the
homography of a square plane seen by a pinhole camera: the plane is yawed about its vertical
axis by up to ``max_yaw_deg``, rolled slightly, and placed at a distance that gives a face height
in ``face_height_px``; a grey post is drawn under it. The scene then gets a lighting condition
(gain, colour tint, a directional shading gradient, gamma), optional blur and sensor noise, and is
saved as JPEG.

**Box rules** (image pixels, xyxy, x right, y down; class ids in ``SIGN_CLASSES`` order):

* A box is the bounding rectangle of the *visible* face pixels (alpha >= 50%): inside the image
  and not behind an occluder.
* *Truncated* by the image border: kept if >= ``min_inside_frac`` (0.60) of the face's area is
  inside the image, otherwise dropped.
* *Occluded* (a random box-like occluder drawn in front): kept if >= ``min_visible_frac`` (0.50)
  of the face's area is visible, otherwise dropped.
* *Tiny*: a kept box less than ``min_box_h_px`` (8 px) tall is dropped.

A dropped sign is still drawn (the camera would see it), and every drop is counted by reason in
:class:`SynthStats` (``dropped``), never silently. Signs do not overlap each other (a placement
that would overlap is re-drawn up to 20 times, then skipped and counted as ``placement_failed``).

**Held-out test data.** Splits are per session (``docs/dataset-format.md``). Train and val
sessions use the lighting conditions in ``TRAIN_LIGHTING``; test sessions use different scene
palettes (another seed stream) *and* the lighting in ``HELDOUT_LIGHTING``, which training never
sees.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import cv2
import numpy as np
from pydantic import Field

from edgedrive import __version__
from edgedrive.camera import load_camera
from edgedrive.config import StrictModel
from edgedrive.data.dataset import SAMPLES_FILE, DatasetWriter, Task
from edgedrive.data.dataset.boxes import SignBox
from edgedrive.outputs import record_in_marker
from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.sign_faces import draw_sign_face

#: The sign camera's profile, whose image size (px; 300 x 150) the detector trains at.
SIGN_CAMERA: Final = "turtlebot4_yolo"
_SIGN_CAMERA = load_camera(SIGN_CAMERA)
IMAGE_WIDTH: Final = _SIGN_CAMERA.width
IMAGE_HEIGHT: Final = _SIGN_CAMERA.height
STATS_FILE: Final = "synth_stats.json"


class Lighting(StrictModel):
    """A lighting condition: ranges sampled uniformly per image."""

    gain: tuple[float, float]  # overall brightness multiplier
    tint: tuple[float, float]  # blue-vs-red balance: <0 warm, >0 cool
    gradient: tuple[float, float]  # max relative shading across the image (directional light)
    gamma: tuple[float, float]


LIGHTING: Final[dict[str, Lighting]] = {
    "nominal": Lighting(
        gain=(0.85, 1.15), tint=(-0.05, 0.05), gradient=(0.0, 0.2), gamma=(0.9, 1.1)
    ),
    "dim": Lighting(gain=(0.45, 0.7), tint=(-0.05, 0.05), gradient=(0.0, 0.3), gamma=(1.0, 1.3)),
    "warm": Lighting(gain=(0.8, 1.1), tint=(-0.25, -0.1), gradient=(0.1, 0.4), gamma=(0.9, 1.1)),
    # Held out: never used for train/val.
    "bright_cool": Lighting(
        gain=(1.15, 1.45), tint=(0.1, 0.25), gradient=(0.1, 0.35), gamma=(0.75, 0.9)
    ),
    "dusk_side": Lighting(
        gain=(0.55, 0.8), tint=(-0.2, 0.15), gradient=(0.4, 0.6), gamma=(1.1, 1.4)
    ),
}
TRAIN_LIGHTING: Final = ("nominal", "dim", "warm")
HELDOUT_LIGHTING: Final = ("bright_cool", "dusk_side")

DROP_REASONS: Final = ("truncated", "occluded", "tiny")


class SynthConfig(StrictModel):
    """Compositor settings (YAML-loadable with ``edgedrive.config.load_model``)."""

    image_size: tuple[int, int] = (IMAGE_WIDTH, IMAGE_HEIGHT)  # width, height px
    signs_per_image: tuple[int, int] = (0, 5)  # inclusive range; 0 gives negatives
    face_height_px: tuple[float, float] = (10.0, 70.0)  # sampled log-uniformly
    max_yaw_deg: float = Field(50.0, ge=0.0, le=80.0)
    max_roll_deg: float = Field(6.0, ge=0.0, le=30.0)
    occlusion_prob: float = Field(0.15, ge=0.0, le=1.0)
    blur_prob: float = Field(0.3, ge=0.0, le=1.0)
    noise_sigma: tuple[float, float] = (0.0, 6.0)  # sensor noise, 8-bit levels
    min_inside_frac: float = Field(0.60, ge=0.0, le=1.0)
    min_visible_frac: float = Field(0.50, ge=0.0, le=1.0)
    min_box_h_px: float = Field(8.0, ge=0.0)
    jpeg_quality: int = Field(92, ge=50, le=100)
    images_per_session: int = Field(40, ge=1)


@dataclass
class SynthStats:
    """Counts from one generation run; ``dropped`` by reason (see module docstring)."""

    images: Counter = field(default_factory=Counter)  # by split
    boxes: Counter = field(default_factory=Counter)  # by class name
    dropped: Counter = field(default_factory=Counter)  # by reason
    placement_failed: int = 0

    def to_dict(self) -> dict:
        return {
            "images": dict(self.images),
            "boxes": dict(self.boxes),
            "dropped": {r: self.dropped.get(r, 0) for r in DROP_REASONS},
            "placement_failed": self.placement_failed,
        }


# ---------------------------------------------------------------- scene


def _background(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    """A wall above a horizon and a textured floor below it, with an optional guide line."""
    horizon = int(rng.uniform(0.15, 0.55) * h)
    wall = rng.uniform(60, 230, 3)
    floor = rng.uniform(40, 200, 3)
    img = np.empty((h, w, 3), np.float32)
    img[:horizon] = wall
    rows = np.arange(h - horizon, dtype=np.float32)[:, None, None] / max(1, h - horizon)
    img[horizon:] = floor * (0.85 + 0.3 * rows)
    # Low-frequency blotches: a floor is never flat.
    small = rng.normal(0, 1, (max(2, h // 16), max(2, w // 16), 1)).astype(np.float32)
    img += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)[..., None] * rng.uniform(4, 14)
    if rng.random() < 0.6:  # tile seams converging to a vanishing point
        vx = rng.uniform(0.2, 0.8) * w
        col = floor * rng.uniform(0.5, 0.8)
        for k in range(-6, 7):
            x_bot = vx + k * rng.uniform(40, 70)
            cv2.line(img, (int(vx), horizon), (int(x_bot), h), col.tolist(), 1, cv2.LINE_AA)
    if rng.random() < 0.5:  # a guide line like the line follower's track
        x0, x1 = rng.uniform(0.3, 0.7) * w, rng.uniform(0, 1) * w
        color = [rng.uniform(0, 40)] * 3 if rng.random() < 0.7 else [rng.uniform(200, 255)] * 3
        pts = np.array([[x0 - 2, horizon], [x0 + 2, horizon], [x1 + 12, h], [x1 - 12, h]], np.int32)
        cv2.fillConvexPoly(img, pts, color, cv2.LINE_AA)
    if rng.random() < 0.4:  # clutter: boxes and furniture-like blocks (distractors)
        for _ in range(int(rng.integers(1, 4))):
            x, y = rng.uniform(0, w), rng.uniform(0, h)
            bw, bh = rng.uniform(10, 60), rng.uniform(10, 50)
            cv2.rectangle(
                img,
                (int(x), int(y)),
                (int(x + bw), int(y + bh)),
                rng.uniform(0, 255, 3).tolist(),
                -1,
            )
    return np.clip(img, 0, 255)


def _face_quad(
    rng: np.random.Generator, cfg: SynthConfig, cx: float, cy: float, h_px: float
) -> np.ndarray:
    """Image corners (TL, TR, BR, BL) of a square face of height ~h_px centred at (cx, cy).

    Pinhole model in face-size units: corner (u, v) goes to camera X = u cos(yaw),
    Z = D + u sin(yaw), Y = v, projected with focal f = h_px * D, so the near edge looks taller.
    """
    yaw = math.radians(rng.uniform(-cfg.max_yaw_deg, cfg.max_yaw_deg))
    roll = math.radians(rng.uniform(-cfg.max_roll_deg, cfg.max_roll_deg))
    dist = rng.uniform(3.0, 12.0)  # distance in face sizes; closer = stronger perspective
    f = h_px * dist
    pts = []
    for u, v in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)):
        x, z = u * math.cos(yaw), dist + u * math.sin(yaw)
        px, py = f * x / z, f * v / z
        pts.append(
            (px * math.cos(roll) - py * math.sin(roll), px * math.sin(roll) + py * math.cos(roll))
        )
    return np.array(pts, np.float32) + np.array([cx, cy], np.float32)


def _apply_lighting(img: np.ndarray, rng: np.random.Generator, light: Lighting) -> np.ndarray:
    h, w = img.shape[:2]
    gain = rng.uniform(*light.gain)
    tint = rng.uniform(*light.tint)
    grad = rng.uniform(*light.gradient)
    gamma = rng.uniform(*light.gamma)
    ang = rng.uniform(0, 2 * math.pi)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    ramp = ((xx / w - 0.5) * math.cos(ang) + (yy / h - 0.5) * math.sin(ang)) * 2 * grad
    out = img * gain * (1.0 + ramp)[..., None]
    out *= np.array([1.0 + tint, 1.0, 1.0 - tint], np.float32)  # BGR: cool = more blue
    out = 255.0 * np.power(np.clip(out, 0, 255) / 255.0, gamma)
    return out


def label_from_alpha(
    inside: np.ndarray, visible: np.ndarray, total: float, cfg: SynthConfig
) -> tuple[tuple[float, float, float, float] | None, str | None]:
    """Apply the box rules (module docstring) to one sign.

    ``inside``: the face's alpha (0..1) over the image; ``visible``: the same with occluded
    pixels zeroed; ``total``: the face's whole alpha sum (inside the image or not). Returns
    (box xyxy px, None) when kept, (None, reason) when dropped.
    """
    if total <= 0:
        raise ValueError("label_from_alpha: total face area must be > 0")
    if float(inside.sum()) / total < cfg.min_inside_frac:
        return None, "truncated"
    if float(visible.sum()) / total < cfg.min_visible_frac:
        return None, "occluded"
    ys, xs = np.nonzero(visible >= 0.5)
    if len(xs) == 0:
        return None, "occluded"
    box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    if box[3] - box[1] < cfg.min_box_h_px:
        return None, "tiny"
    return box, None


def render_scene(
    rng: np.random.Generator, cfg: SynthConfig, lighting: Lighting, stats: SynthStats
) -> tuple[np.ndarray, list[SignBox]]:
    """One BGR uint8 image and its kept boxes; drops and failures are added to ``stats``."""
    w, h = cfg.image_size
    img = _background(rng, w, h)
    n_signs = int(rng.integers(cfg.signs_per_image[0], cfg.signs_per_image[1] + 1))
    pad = w  # faces may extend past the border; warp into a padded canvas to measure that
    placed: list[np.ndarray] = []  # full (padded-frame) face rectangles, to avoid overlaps
    boxes: list[SignBox] = []
    lo, hi = math.log(cfg.face_height_px[0]), math.log(cfg.face_height_px[1])
    for _ in range(n_signs):
        cls = int(rng.integers(len(SIGN_CLASSES)))
        h_px = math.exp(rng.uniform(lo, hi))
        for _attempt in range(20):
            cx = rng.uniform(-0.2 * h_px, w + 0.2 * h_px)
            cy = rng.uniform(0.1 * h, 0.85 * h)
            quad = _face_quad(rng, cfg, cx, cy, h_px)
            r = np.array([*quad.min(0), *quad.max(0)])
            if all(
                r[2] < p[0] - 2 or r[0] > p[2] + 2 or r[3] < p[1] - 2 or r[1] > p[3] + 2
                for p in placed
            ):
                break
        else:
            stats.placement_failed += 1
            continue
        placed.append(r)
        size = 128 if h_px > 40 else 64
        face = draw_sign_face(SIGN_CLASSES[cls], size)
        src = np.array([[0, 0], [size, 0], [size, size], [0, size]], np.float32)
        H = cv2.getPerspectiveTransform(src, quad + pad)
        canvas = (w + 2 * pad, h + 2 * pad)
        warped = cv2.warpPerspective(face, H, canvas, flags=cv2.INTER_LINEAR)
        alpha_full = warped[..., 3].astype(np.float32) / 255.0
        total = float(alpha_full.sum())
        if total <= 0:
            stats.placement_failed += 1
            continue
        wf = warped[pad : pad + h, pad : pad + w]
        alpha = alpha_full[pad : pad + h, pad : pad + w]
        # The post: under the face's bottom edge, to the bottom of the image band.
        bottom = quad[2:4].mean(0)
        post_w = max(1, int(0.08 * h_px))
        post_col = [float(v) for v in rng.uniform(90, 160, 1).repeat(3)]
        cv2.line(
            img,
            (int(bottom[0]), int(bottom[1])),
            (int(bottom[0]), int(bottom[1] + 2.5 * h_px)),
            post_col,
            post_w,
        )
        img = img * (1 - alpha[..., None]) + wf[..., :3].astype(np.float32) * alpha[..., None]
        visible = alpha.copy()
        if rng.random() < cfg.occlusion_prob:
            # An occluder in front: a block covering a random side of the face.
            x1, y1, x2, y2 = r
            fw, fh = x2 - x1, y2 - y1
            cover = rng.uniform(0.2, 0.7)
            side = int(rng.integers(4))
            ox1, oy1, ox2, oy2 = x1 - 5, y1 - 5, x2 + 5, y2 + 5
            if side == 0:
                ox2 = x1 + cover * fw
            elif side == 1:
                ox1 = x2 - cover * fw
            elif side == 2:
                oy1 = y2 - cover * fh
            else:
                oy2 = y1 + cover * fh
            color = rng.uniform(20, 220, 3).tolist()
            occ = np.zeros((h, w), np.uint8)
            cv2.rectangle(occ, (int(ox1), int(oy1)), (int(ox2), int(oy2)), 255, -1)
            img[occ > 0] = color
            visible[occ > 0] = 0.0
        box, reason = label_from_alpha(alpha, visible, total, cfg)
        if reason is not None:
            stats.dropped[reason] += 1
            continue
        assert box is not None
        boxes.append(SignBox(cls, *box))
    img = _apply_lighting(img, rng, lighting)
    if rng.random() < cfg.blur_prob:
        if rng.random() < 0.5:
            img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.2))
        else:  # horizontal motion blur: the robot turning
            k = int(rng.integers(3, 6))
            img = cv2.filter2D(img, -1, np.full((1, k), 1.0 / k, np.float32))
    sigma = rng.uniform(*cfg.noise_sigma)
    if sigma > 0:
        img = img + rng.normal(0, sigma, img.shape).astype(np.float32)
    return np.clip(img + 0.5, 0, 255).astype(np.uint8), boxes


# ---------------------------------------------------------------- dataset


def generate_sign_dataset(
    out_dir: str | Path,
    n_train: int = 1600,
    n_val: int = 200,
    n_test: int = 400,
    seed: int = 0,
    cfg: SynthConfig | None = None,
) -> SynthStats:
    """Write a ``boxes`` dataset (docs/dataset-format.md) of composited scenes to ``out_dir``.

    Sessions of ``cfg.images_per_session`` images each; a session's split is fixed by how it
    was generated (train/val: training lighting; test: held-out palettes and lighting), and
    its name says so (``synth-train-003``). Returns the counts; they are also written to
    ``synth_stats.json`` in ``out_dir``.
    """
    cfg = cfg or SynthConfig()
    out = Path(out_dir)
    if (out / SAMPLES_FILE).exists():
        raise FileExistsError(
            f"{out}: already holds a dataset ({SAMPLES_FILE}); choose an empty dir"
        )
    stats = SynthStats()
    # Separate seed streams per split: test scenes share no random draws with training.
    streams = {"train": 0, "val": 1, "test": 2}
    plan = [("train", n_train), ("val", n_val), ("test", n_test)]
    # Each session's split is fixed by how it is generated, not by the writer's hash.
    splits = {
        _session_name(split, s): split
        for split, n in plan
        for s in range(-(-n // cfg.images_per_session))
    }
    with DatasetWriter(
        out,
        Task.BOXES,
        classes=SIGN_CLASSES,
        image_size=cfg.image_size,
        jpeg_quality=cfg.jpeg_quality,
        split_overrides=splits,
        created_by=f"edgedrive {__version__} sign_synth",
        notes=f"sign_synth seed={seed}; test = held-out scenes and lighting",
    ) as writer:
        for split, n in plan:
            rng = np.random.default_rng([seed, streams[split]])
            names = HELDOUT_LIGHTING if split == "test" else TRAIN_LIGHTING
            for i in range(n):
                s_idx = i // cfg.images_per_session
                session = _session_name(split, s_idx)
                light_name = names[s_idx % len(names)]
                img, boxes = render_scene(rng, cfg, LIGHTING[light_name], stats)
                label = {
                    "boxes": [
                        {"class_id": b.class_id, "x1": b.x1, "y1": b.y1, "x2": b.x2, "y2": b.y2}
                        for b in boxes
                    ]
                }
                provenance = {"world": "sign_synth", "condition": light_name}
                sid = f"{session}-{i % cfg.images_per_session:04d}"
                writer.add(img, label, session, provenance, sample_id=sid)
                stats.images[split] += 1
                for b in boxes:
                    stats.boxes[SIGN_CLASSES[b.class_id]] += 1
    (out / STATS_FILE).write_text(json.dumps(stats.to_dict(), indent=2) + "\n", encoding="utf-8")
    record_in_marker(out, STATS_FILE)  # so that a rebuild may replace it
    return stats


def _session_name(split: str, index: int) -> str:
    return f"synth-{split}-{index:03d}"
