"""Detection metrics on hand-made boxes whose values follow from the definitions by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edgedrive.detection_metrics import (
    ImageBoxes,
    average_precision,
    box_iou,
    confusion_matrix,
    evaluate_detections,
    ignored_predictions,
    recall_by_height,
    save_confusion_png,
)

NAMES = ["a", "b", "c", "d"]


def gt(boxes, classes):
    return ImageBoxes.make(boxes, classes)


def pr(boxes, classes, scores):
    return ImageBoxes.make(boxes, classes, scores)


def test_iou_by_hand():
    iou = box_iou(np.array([[0, 0, 10, 10]]), np.array([[5, 0, 15, 10], [20, 20, 30, 30]]))
    assert iou[0, 0] == pytest.approx(50 / 150)
    assert iou[0, 1] == 0.0


def test_perfect_predictions_score_one():
    gts = [gt([[10, 10, 40, 40], [50, 5, 80, 30]], [0, 1]), gt([[5, 5, 20, 25]], [2])]
    preds = [pr(g.boxes, g.classes, [0.9] * len(g.classes)) for g in gts]
    rep = evaluate_detections(gts, preds, NAMES)
    assert rep.map50 == pytest.approx(1.0)
    assert rep.map50_95 == pytest.approx(1.0)
    assert rep.recall[:3] == [1.0, 1.0, 1.0]
    assert rep.precision[:3] == [1.0, 1.0, 1.0]
    # Class "d" has no ground truth: NaN, and left out of the mean.
    assert np.isnan(rep.ap50[3])
    assert np.trace(rep.confusion) == 3
    assert rep.confusion.sum() == 3


def test_one_missed_box_halves_recall():
    gts = [gt([[0, 0, 10, 10]], [0]), gt([[0, 0, 10, 10]], [0])]
    preds = [pr([[0, 0, 10, 10]], [0], [0.9]), pr([], [], [])]
    rep = evaluate_detections(gts, preds, NAMES)
    assert rep.recall[0] == pytest.approx(0.5)
    assert rep.precision[0] == pytest.approx(1.0)
    # Precision 1 up to recall 0.5, then nothing: 51 of the 101 recall points (0 .. 0.50).
    assert rep.ap50[0] == pytest.approx(51 / 101)
    assert rep.confusion[0, len(NAMES)] == 1  # a miss counts as predicted background


def test_low_confidence_false_alarm_lowers_precision_not_ap():
    gts = [gt([[0, 0, 10, 10]], [0])]
    preds = [pr([[0, 0, 10, 10], [30, 30, 40, 40]], [0, 0], [0.9, 0.7])]
    rep = evaluate_detections(gts, preds, NAMES, conf=0.6)
    assert rep.ap50[0] == pytest.approx(1.0)  # the TP ranks first: recall 1 at precision 1
    assert rep.precision[0] == pytest.approx(0.5)
    assert rep.confusion[len(NAMES), 0] == 1  # a false alarm is "true background"
    # Raise the operating point above the false alarm: precision recovers.
    assert evaluate_detections(gts, preds, NAMES, conf=0.8).precision[0] == pytest.approx(1.0)


def test_iou_thresholds_in_map50_95():
    # IoU 0.62: a match at 0.50, 0.55, 0.60 only, so AP50-95 = 3/10.
    gts = [gt([[0, 0, 10, 10]], [1])]
    preds = [pr([[0, 0, 10, 6.2]], [1], [0.95])]
    rep = evaluate_detections(gts, preds, NAMES)
    assert rep.ap50[1] == pytest.approx(1.0)
    assert rep.ap50_95[1] == pytest.approx(0.3)


def test_class_swap_shows_in_confusion_matrix():
    gts = [gt([[0, 0, 20, 20], [30, 0, 50, 20]], [1, 2])]
    preds = [pr([[0, 0, 20, 20], [30, 0, 50, 20]], [3, 2], [0.9, 0.9])]
    cm = confusion_matrix(gts, preds, len(NAMES), conf=0.6)
    assert cm[1, 3] == 1
    assert cm[2, 2] == 1
    assert cm[1, 1] == 0
    rep = evaluate_detections(gts, preds, NAMES)
    assert rep.recall[1] == 0.0
    assert rep.precision[3] == 0.0


def test_ap_of_interleaved_ranking():
    # Ranking TP, FP, TP with 2 GT: precision envelope 1 to r=0.5, 2/3 to r=1.
    tp = np.array([True, False, True])
    expected = (51 * 1.0 + 50 * (2 / 3)) / 101
    assert average_precision(tp, 2) == pytest.approx(expected)


def test_report_json_and_png(tmp_path):
    gts = [gt([[0, 0, 20, 20]], [0])]
    preds = [pr([[0, 0, 20, 20]], [1], [0.9])]
    rep = evaluate_detections(gts, preds, NAMES)
    d = json.loads(json.dumps(rep.to_dict()))
    assert d["per_class"]["a"]["recall"] == 0.0
    assert d["per_class"]["d"]["ap50"] is None
    assert d["confusion"]["matrix"][0][1] == 1
    png = save_confusion_png(rep.confusion, NAMES, tmp_path / "cm.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bad_input_is_an_error():
    with pytest.raises(ValueError, match="scores"):
        evaluate_detections([gt([[0, 0, 1, 1]], [0])], [gt([[0, 0, 1, 1]], [0])], NAMES)
    with pytest.raises(ValueError, match="out of range"):
        evaluate_detections([gt([[0, 0, 1, 1]], [7])], [pr([], [], [])], NAMES)
    with pytest.raises(ValueError, match="2 boxes but 1 classes"):
        ImageBoxes.make([[0, 0, 1, 1], [0, 0, 2, 2]], [0])


def test_recall_by_height_counts_each_box_in_its_bin():
    # Boxes 10, 20 and 60 px tall; the 20 px one is found with the wrong class, the 60 px
    # one below the confidence, so only the 10 px one is found at conf 0.5.
    g = gt([[0, 0, 10, 10], [20, 0, 40, 20], [50, 0, 110, 60]], [0, 1, 2])
    p = pr([[0, 0, 10, 10], [20, 0, 40, 20], [50, 0, 110, 60]], [0, 0, 2], [0.9, 0.9, 0.3])
    rows = recall_by_height([g], [p], conf=0.5, bins=(0, 16, 32, float("inf")))
    assert [(r["boxes"], r["recall"]) for r in rows] == [(1, 1.0), (1, 0.0), (1, 0.0)]
    assert rows[-1]["max_px"] is None
    rows = recall_by_height([g], [p], conf=0.2, bins=(0, 16, 32, float("inf")))
    assert [r["recall"] for r in rows] == [1.0, 0.0, 1.0]
    # One prediction finds one box only, even if it overlaps two.
    two = gt([[0, 0, 10, 10], [0, 0, 10, 10]], [0, 0])
    one = pr([[0, 0, 10, 10]], [0], [0.9])
    assert recall_by_height([two], [one], bins=(0, 100))[0]["recall"] == 0.5


def test_predictions_on_ignore_regions_count_nowhere():
    # One labelled box and one "don't care" region (a sign too small to label).
    g = ImageBoxes.make([[10, 10, 40, 40]], [0], ignore=[[100, 10, 108, 18]])
    hit, on_ignored, false_alarm = [10, 10, 40, 40], [100, 10, 108, 18], [200, 50, 230, 80]
    p = pr([hit, on_ignored, false_alarm], [0, 1, 0], [0.9, 0.95, 0.3])
    assert ignored_predictions(g, p.boxes).tolist() == [False, True, False]
    rep = evaluate_detections([g], [p], NAMES, conf=0.6)
    assert rep.n_ignored == 1
    assert rep.precision[0] == 1.0 and np.isnan(rep.precision[1])  # class 1: nothing left
    assert rep.ap50[0] == pytest.approx(1.0)  # the false alarm ranks below the hit
    assert rep.confusion[-1].sum() == 0  # no false alarm at conf 0.6
    # Without the region, the same prediction is a false alarm of class 1.
    plain = evaluate_detections([gt(g.boxes, g.classes)], [p], NAMES, conf=0.6)
    assert plain.n_ignored == 0 and plain.confusion[-1, 1] == 1
    assert rep.to_dict()["ignored_predictions"] == 1


def test_a_prediction_closer_to_a_label_than_to_an_ignore_region_is_kept():
    # An ignore region overlapping a labelled box: the better overlap decides.
    g = ImageBoxes.make([[10, 10, 30, 30]], [0], ignore=[[12, 10, 32, 30]])
    assert ignored_predictions(g, np.array([[10, 10, 30, 30]])).tolist() == [False]
    assert ignored_predictions(g, np.array([[12, 10, 32, 30]])).tolist() == [True]
    assert ignored_predictions(g, np.array([[12, 10, 32, 30]]), iou_thr=1.01).tolist() == [False]
    with pytest.raises(ValueError, match="expected \\(N, 4\\)"):
        ImageBoxes.make([[1, 2, 3, 4]], [0], ignore=[1, 2, 3, 4])


def test_image_boxes_from_detections():
    from edgedrive.types import Detection

    dets = [
        Detection(3, 0.9, 1.0, 2.0, 11.0, 12.0, "right_turn"),
        Detection(8, 0.4, 0, 0, 5, 5, "stop"),
    ]
    p = ImageBoxes.from_detections(dets)
    assert p.boxes.tolist() == [[1.0, 2.0, 11.0, 12.0], [0.0, 0.0, 5.0, 5.0]]
    assert p.classes.tolist() == [3, 8] and p.scores.tolist() == [0.9, 0.4]
    assert len(ImageBoxes.from_detections([]).boxes) == 0
