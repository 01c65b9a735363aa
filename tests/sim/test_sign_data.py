"""Sign-detection data from the simulator: the box rule, random scenes, splits and counts."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from edgedrive.config import ConfigError
from edgedrive.data.dataset import Dataset
from edgedrive.signs import SIGN_CLASSES, SIGN_IGNORE_REASONS
from edgedrive.sim.objects import SignTruth
from edgedrive.sim.sign_data import (
    HELD_OUT_CONDITIONS,
    STATS_FILE,
    TRAIN_CONDITIONS,
    SignDataConfig,
    build_sign_dataset,
    in_label_view,
    label_signs,
    load_sign_data_config,
    plan_episodes,
    random_sign_world,
)


def _t(h=20.0, w=20.0, label=True, facing=True, vis=1.0, view=10.0, trunc=False, cls=3,
       legend=None):  # fmt: skip
    t = SignTruth(
        index=0, class_id=cls, class_name=SIGN_CLASSES[cls], box_xyxy=(5.0, 6.0, 5.0 + w, 6.0 + h),
        visible_fraction=vis, distance_m=1.0, depth_m=1.0, facing=facing, view_angle_deg=view,
        truncated=trunc, legend_visible_fraction=legend,
    )  # fmt: skip
    # ``label``: what the geometry says under the label rule (the fixtures state it).
    assert in_label_view(t) == label, t
    return t


def test_label_rule_keeps_labels_and_counts_the_rest():
    fl = label_signs([_t(), _t(facing=False, label=False), _t(h=6, label=False), _t(h=9, w=4)])
    assert fl.boxes == [{"class_id": 3, "x1": 5.0, "y1": 6.0, "x2": 25.0, "y2": 26.0}]
    assert fl.counts == {"label": 1, "back": 1, "tiny": 2}
    assert [i["reason"] for i in fl.ignored] == ["tiny", "tiny"]
    assert fl.drop_reason is None


def test_a_speed_sign_whose_number_cannot_be_read_is_an_ignore_region():
    speed = SIGN_CLASSES.index("speed_30")
    cut = _t(cls=speed, vis=0.6, trunc=True, legend=0.4)
    fl = label_signs([cut, _t(cls=speed, legend=0.9), _t()])
    assert [b["class_id"] for b in fl.boxes] == [speed, 3]
    assert fl.counts == {"illegible": 1, "label": 2}
    assert fl.ignored == [{"class_id": speed, "x1": 5.0, "y1": 6.0, "x2": 25.0, "y2": 26.0,
                           "reason": "illegible"}]  # fmt: skip
    assert fl.drop_reason is None  # the frame is kept
    assert label_signs([cut], min_legend_fraction=0.3).counts == {"label": 1}
    # Squeezed by an oblique view under 12 px wide, the digits merge; other faces stay labels.
    narrow = [_t(cls=speed, w=10.0, legend=1.0), _t(w=10.0)]
    assert label_signs(narrow).counts == {"illegible": 1, "label": 1}
    assert label_signs(narrow, min_legend_width_px=8.0).counts == {"label": 2}
    # Only labels are tested: a non-label keeps its own reason.
    other = label_signs([_t(label=False, vis=0.4, trunc=True, legend=0.0)])
    assert other.counts == {"ignore_truncated": 1}


def test_every_ignore_reason_but_hidden_is_a_sign_reason():
    signs = [_t(h=6, label=False), _t(cls=SIGN_CLASSES.index("speed_10"), legend=0.1),
             _t(label=False, vis=0.4, trunc=True), _t(label=False, vis=0.35),
             _t(label=False, vis=0.9, view=80.0), _t(label=False, vis=0.1)]  # fmt: skip
    reasons = {i["reason"] for i in label_signs(signs).ignored}
    assert reasons == {*SIGN_IGNORE_REASONS, "hidden"}


def test_recognisable_non_labels_drop_the_frame_unless_kept():
    occluded = _t(label=False, vis=0.35)
    truncated = _t(label=False, vis=0.4, trunc=True)
    oblique = _t(label=False, vis=0.9, view=80.0)
    hidden = _t(label=False, vis=0.1)
    drop = {"ignore_policy": "drop"}
    assert label_signs([hidden], **drop).drop_reason is None
    assert label_signs([hidden], **drop).counts["hidden"] == 1
    assert label_signs([_t(), occluded], **drop).drop_reason == "ignore_occluded"
    assert label_signs([truncated], **drop).drop_reason == "ignore_truncated"
    assert label_signs([oblique], **drop).drop_reason == "ignore_oblique"
    kept = label_signs([_t(), occluded])  # the default: keep
    assert kept.drop_reason is None and len(kept.boxes) == 1
    assert kept.ignored[0]["reason"] == "ignore_occluded"


def test_random_world_has_every_class_and_is_seeded():
    a = random_sign_world(np.random.default_rng(5))
    b = random_sign_world(np.random.default_rng(5))
    assert a == b
    assert {s.class_name for s in a.signs} == set(SIGN_CLASSES)
    assert a.obstacles  # occluders


def test_plan_holds_out_test_conditions():
    cfg = SignDataConfig(train_episodes=7, val_episodes=2, test_episodes=4)
    plan = plan_episodes(cfg, seed=1)
    by = {sp: {j.condition for j in plan if j.split == sp} for sp in ("train", "val", "test")}
    assert by["train"] <= set(TRAIN_CONDITIONS) and by["val"] <= set(TRAIN_CONDITIONS)
    assert by["test"] == set(HELD_OUT_CONDITIONS)
    assert len({j.session for j in plan}) == len(plan)
    assert len({j.seed for j in plan}) == len(plan)  # separate scenes everywhere


def test_config_errors_name_the_field(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("frames_per_episode: 0\n")
    with pytest.raises(ConfigError, match="frames_per_episode"):
        load_sign_data_config(p)


def test_build_small_dataset(tmp_path):
    cfg = SignDataConfig(train_episodes=2, val_episodes=1, test_episodes=1, frames_per_episode=5)
    out = tmp_path / "ds"
    stats = build_sign_dataset(out, cfg, seed=3, yolo_dir=tmp_path / "yolo")
    ds = Dataset.open(out)
    assert ds.classes == list(SIGN_CLASSES) and ds.image_size == (300, 150)
    assert stats["samples"] == {"train": 10, "val": 5, "test": 5}
    c = stats["counts"]
    dropped = sum(v for k, v in c.items() if k.startswith("frame_dropped_"))
    assert c["frames_rendered"] == c["frames_kept"] + dropped
    assert c["frames_kept"] == len(ds) == 20
    assert c["boxes"] == sum(len(s.boxes()) for s in ds) > 0
    for s in ds:
        split_of_session = s.session.split("_")[1]
        assert s.split == split_of_session
        cond = s.session.rsplit("_", 1)[1]
        assert cond in (HELD_OUT_CONDITIONS if s.split == "test" else TRAIN_CONDITIONS)
        for _, x1, y1, x2, y2 in s.boxes():
            assert 0 <= x1 < x2 <= 300 and 0 <= y1 < y2 <= 150 and y2 - y1 >= cfg.min_height_px
    assert json.loads((out / STATS_FILE).read_text())["counts"] == c
    assert stats["yolo"]["exported"] == 20
    assert len(list((tmp_path / "yolo" / "labels" / "test").glob("*.txt"))) == 5


def test_robot_side_modules_do_not_import_torch():
    code = (
        "import sys, edgedrive.sim.sign_data, edgedrive.eval.sign_scenarios; "
        "sys.exit(1 if 'torch' in sys.modules else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
