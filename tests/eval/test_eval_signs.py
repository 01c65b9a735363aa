"""``edgedrive eval signs``: offline on a labelled dataset, closed loop in a world."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.data.dataset import DatasetWriter
from edgedrive.eval import sign_scenarios as ss
from edgedrive.eval.signs_closed_loop import action_confusion, signs_in_line_order
from edgedrive.signs import SIGN_CLASSES, sign_index
from edgedrive.sim.world import load_world
from ultralytics_models import yolo_model, yolo_rows

NAMES = {0: "stop", 1: "bump", 2: "person"}


@pytest.fixture
def model(tmp_path) -> Path:
    """Finds a stop sign at (40, 40, 120, 120) of every 320x320 frame, score 0.9, and a weak
    bump (0.3) elsewhere."""
    raw = yolo_rows(
        [[40, 40, 120, 120], [200, 200, 260, 260]], [0, 1], [0.9, 0.3], len(NAMES), "v8"
    )
    return yolo_model(tmp_path / "yolo.onnx", raw, NAMES)


def _dataset(root: Path) -> Path:
    """Two val images: a stop sign where the model finds it; a bump where it finds none.
    The dataset's classes are in another order and include one the model lacks."""
    classes = ["bump", "cone", "stop"]
    img = np.full((320, 320, 3), 120, np.uint8)
    with DatasetWriter(root, "boxes", classes=classes, split_overrides={"s": "val"}) as w:
        w.add(img, {"boxes": [{"class_id": 2, "x1": 40, "y1": 40, "x2": 120, "y2": 120}]}, "s")
        w.add(
            img,
            {
                "boxes": [
                    {"class_id": 0, "x1": 10, "y1": 200, "x2": 60, "y2": 250},
                    {"class_id": 1, "x1": 150, "y1": 10, "x2": 170, "y2": 40},
                ]
            },
            "s",
        )
    return root


def test_offline_scores_a_dataset_by_class_name(tmp_path, model, capsys):
    data = _dataset(tmp_path / "ds")
    out = tmp_path / "eval"
    rc = main(["eval", "signs", "--model", str(model), "--data", str(data), "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr()
    assert "model classes that are not project signs" in printed.err and "person" in printed.err
    res = json.loads((out / "results.json").read_text())
    assert res["mode"] == "offline" and res["split"] == "val" and res["n_images"] == 2
    assert res["conf"] == 0.6
    stop, bump = res["per_class"]["stop"], res["per_class"]["bump"]
    # Found on the first image, a false alarm on the second (the tie keeps image order).
    assert stop["ap50"] == pytest.approx(1.0) and stop["precision"] == 0.5
    assert stop["recall"] == 1.0
    assert bump["n_gt"] == 1 and bump["recall"] == 0.0 and bump["ap50"] == 0.0
    assert res["dataset_classes_not_in_model"] == {"cone": 1}
    # The weak bump detection counts for AP but is below the operating confidence.
    labels = res["confusion"]["labels"]
    cm = np.array(res["confusion"]["matrix"])
    assert cm[labels.index("stop"), labels.index("stop")] == 1
    assert cm[labels.index("bump"), labels.index("background")] == 1
    assert cm[labels.index("background"), labels.index("stop")] == 1
    assert cm[labels.index("background")].sum() == 1
    assert (out / "confusion.png").stat().st_size > 0 and (out / "config.yaml").is_file()
    assert "mAP50" in printed.out


def test_the_demos_evaluation_takes_an_ultralytics_model(tmp_path, model):
    # evaluate_onnx (the signs demo's step 3) opens the file through open_sign_detector.
    from edgedrive.learn.signs.evaluate import evaluate_onnx

    img = np.full((320, 320, 3), 120, np.uint8)
    stop = sign_index("stop")
    root = tmp_path / "ds"
    with DatasetWriter(
        root, "boxes", classes=list(SIGN_CLASSES), split_overrides={"s": "test"}
    ) as w:
        w.add(img, {"boxes": [{"class_id": stop, "x1": 40, "y1": 40, "x2": 120, "y2": 120}]}, "s")
    res = evaluate_onnx(model, root, split="test")
    assert res["conf"] == 0.6 and res["n_images"] == 1
    assert res["per_class"]["stop"]["recall"] == 1.0
    assert res["per_class"]["stop"]["precision"] == 1.0


def test_offline_refuses_an_empty_split_and_a_wrong_mode(tmp_path, model, capsys):
    data = _dataset(tmp_path / "ds")
    args = ["eval", "signs", "--model", str(model), "--out", str(tmp_path / "e")]
    assert main([*args, "--data", str(data), "--split", "test"]) == 1
    assert "no samples in split 'test'" in capsys.readouterr().err
    assert main(args) == 1
    assert "give --data DATASET (offline) or --world WORLD" in capsys.readouterr().err


def test_signs_in_line_order_follow_the_course():
    world = load_world("signs_course")
    order = signs_in_line_order(world)
    assert order == [s.class_name for s in world.signs]


def test_action_confusion_pairs_actions_with_the_sign_expected_next():
    def result(acted):
        return ss.ScenarioResult(
            "x", "d", False, True, 0, 0, 0, 1.0, 0, 0, 0, 0.0, 0.0,
            [{"sign": a} for a in acted], [], [], {},
        )  # fmt: skip

    exp = [["left_turn", "stop", "bump"]]
    cm = action_confusion([result(["right_turn", "bump", "speed_10"])], exp)
    n = len(SIGN_CLASSES)
    i = sign_index
    assert cm[i("left_turn"), i("right_turn")] == 1  # misread
    assert cm[i("stop"), n] == 1  # skipped: missed
    assert cm[i("bump"), i("bump")] == 1
    assert cm[n, i("speed_10")] == 1  # nothing expected any more
    assert cm.sum() == 4


def test_closed_loop_on_a_world_file(tmp_path, model):
    world = tmp_path / "w.yaml"
    world.write_text(
        "name: one_stop\n"
        "floor: {size: [5.0, 3.4], texture: noise, color: [172, 172, 168]}\n"
        "line: {waypoints: [[-2.4, 0.0], [2.4, 0.0]], closed: false}\n"
        "start: {s: 0.9}\n"
        "signs:\n  - {class_name: stop, s: 2.4, offset: -0.3}\n"
    )
    out = tmp_path / "loop"
    rc = main(["eval", "signs", "--model", str(model), "--world", str(world), "--duration", "1.5",
               "--out", str(out)])  # fmt: skip
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["mode"] == "closed_loop" and doc["summary"]["scenarios"] == 1
    (sc,) = doc["scenarios"]
    assert sc["expected_signs"] == ["stop"] and sc["detector"] == "UltralyticsSignDetector"
    assert sc["time_s"] == pytest.approx(1.5, abs=0.1)
    for name in ("confusion.png", "tracks.png", "config.yaml"):
        assert (out / name).is_file(), name
