"""Sign data compositor, ONNX Runtime detector and the torch detector (training, export)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from edgedrive.data.dataset.boxes import read_boxes_dataset
from edgedrive.learn.signs.synth import (
    HELDOUT_LIGHTING,
    IMAGE_HEIGHT,
    IMAGE_WIDTH,
    LIGHTING,
    SynthConfig,
    SynthStats,
    generate_sign_dataset,
    label_from_alpha,
    render_scene,
)
from edgedrive.perception.detector import OnnxSignDetector, nms_numpy
from edgedrive.signs import MIN_SIGN_HEIGHT_PX, SIGN_CLASSES, sign_index
from edgedrive.types import Detection

# ---------------------------------------------------------------- compositor


def _mask(h=150, w=300, box=(100, 40, 140, 80)):
    m = np.zeros((h, w), np.float32)
    x1, y1, x2, y2 = box
    m[y1:y2, x1:x2] = 1.0
    return m


def test_label_rules_keep_a_whole_face():
    m = _mask()
    box, reason = label_from_alpha(m, m, float(m.sum()), SynthConfig())
    assert reason is None
    assert box == (100.0, 40.0, 140.0, 80.0)


def test_label_rules_truncation_at_60_percent():
    m = _mask()
    total = float(m.sum())
    cut = m.copy()
    cut[:, 100:117] = 0  # 17 of 40 columns outside: 57.5% inside -> dropped
    assert label_from_alpha(cut, cut, total, SynthConfig()) == (None, "truncated")
    cut = m.copy()
    cut[:, 100:114] = 0  # 65% inside -> kept, box is the visible part
    box, reason = label_from_alpha(cut, cut, total, SynthConfig())
    assert reason is None and box[0] == 114.0


def test_label_rules_occlusion_at_50_percent_and_tiny():
    m = _mask()
    total = float(m.sum())
    vis = m.copy()
    vis[40:62] = 0  # 22 of 40 rows hidden: 45% visible -> dropped
    assert label_from_alpha(m, vis, total, SynthConfig()) == (None, "occluded")
    small = _mask(box=(10, 10, 20, 17))  # 7 px tall
    assert label_from_alpha(small, small, float(small.sum()), SynthConfig()) == (None, "tiny")


def test_scene_boxes_are_inside_and_tall_enough():
    rng = np.random.default_rng(3)
    stats = SynthStats()
    cfg = SynthConfig(signs_per_image=(3, 4))
    n_boxes = 0
    for _ in range(6):
        img, boxes = render_scene(rng, cfg, LIGHTING["nominal"], stats)
        assert img.shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 3) and img.dtype == np.uint8
        for b in boxes:
            assert 0 <= b.x1 < b.x2 <= IMAGE_WIDTH and 0 <= b.y1 < b.y2 <= IMAGE_HEIGHT
            assert b.y2 - b.y1 >= cfg.min_box_h_px
            assert 0 <= b.class_id < len(SIGN_CLASSES)
        n_boxes += len(boxes)
    # Every sign asked for is either a box, a counted drop or a counted placement failure.
    assert n_boxes + sum(stats.dropped.values()) + stats.placement_failed >= 18


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("signs")
    generate_sign_dataset(
        out, n_train=6, n_val=2, n_test=4, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    return out


def test_dataset_format(tiny_dataset):
    head = json.loads((tiny_dataset / "dataset.json").read_text())
    assert head["format"] == "edgedrive-dataset" and head["task"] == "boxes"
    assert head["classes"] == list(SIGN_CLASSES)
    assert head["image_size"] == [IMAGE_WIDTH, IMAGE_HEIGHT]
    lines = [json.loads(x) for x in (tiny_dataset / "samples.jsonl").read_text().splitlines()]
    assert len(lines) == 12
    split_of: dict[str, str] = {}
    for d in lines:
        assert split_of.setdefault(d["session"], d["split"]) == d["split"]  # split per session
        img = cv2.imread(str(tiny_dataset / d["image"]))
        assert img.shape == (IMAGE_HEIGHT, IMAGE_WIDTH, 3)
        if d["split"] == "test":
            assert d["provenance"]["condition"] in HELDOUT_LIGHTING
        else:
            assert d["provenance"]["condition"] not in HELDOUT_LIGHTING
    stats = json.loads((tiny_dataset / "synth_stats.json").read_text())
    assert sum(stats["boxes"].values()) == sum(len(d["label"]["boxes"]) for d in lines)
    assert stats["images"] == {"train": 6, "val": 2, "test": 4}
    classes, samples = read_boxes_dataset(tiny_dataset)
    assert classes == list(SIGN_CLASSES) and len(samples) == 12


def test_generation_is_deterministic(tmp_path):
    cfg = SynthConfig(images_per_session=2)
    generate_sign_dataset(tmp_path / "a", 2, 0, 0, seed=9, cfg=cfg)
    generate_sign_dataset(tmp_path / "b", 2, 0, 0, seed=9, cfg=cfg)
    assert (tmp_path / "a/samples.jsonl").read_text() == (tmp_path / "b/samples.jsonl").read_text()
    with pytest.raises(FileExistsError):
        generate_sign_dataset(tmp_path / "a", 1, 0, 0)


def test_read_errors_name_file_line_and_field(tiny_dataset, tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "dataset.json").write_text((tiny_dataset / "dataset.json").read_text())
    good = (tiny_dataset / "samples.jsonl").read_text().splitlines()[0]
    d = json.loads(good)
    d["label"]["boxes"] = [{"class_id": 12, "x1": 0, "y1": 0, "x2": 5, "y2": 5}]
    (bad / "samples.jsonl").write_text(good + "\n" + json.dumps(d) + "\n")
    with pytest.raises(ValueError, match=r"samples.jsonl:2: label.boxes\[0\].class_id"):
        read_boxes_dataset(bad)


def test_ignored_boxes_are_read_and_checked(tiny_dataset, tmp_path):
    bad = tmp_path / "ign"
    bad.mkdir()
    (bad / "dataset.json").write_text((tiny_dataset / "dataset.json").read_text())
    d = json.loads((tiny_dataset / "samples.jsonl").read_text().splitlines()[0])
    ok = {"class_id": 3, "x1": 5, "y1": 6, "x2": 9, "y2": 14, "reason": "tiny"}
    # A sign clipped to nothing by the border keeps a zero-width box: allowed here.
    empty = {"class_id": 3, "x1": 0, "y1": 6, "x2": 0, "y2": 14, "reason": "tiny"}
    d["provenance"]["ignored"] = [ok, empty]
    (bad / "samples.jsonl").write_text(json.dumps(d) + "\n")
    _, (s,) = read_boxes_dataset(bad)
    assert [g.reason for g in s.ignored] == ["tiny", "tiny"]
    assert (s.ignored[0].box.x1, s.ignored[0].box.y2) == (5.0, 14.0)
    d["provenance"]["ignored"] = [{**ok, "reason": None}]
    (bad / "samples.jsonl").write_text(json.dumps(d) + "\n")
    with pytest.raises(ValueError, match=r"samples.jsonl:1: provenance.ignored\[0\].reason"):
        read_boxes_dataset(bad)


# ---------------------------------------------------------------- ONNX Runtime detector


def _const_model(path: Path, boxes, scores, labels, size=(300, 150)) -> Path:
    """A graph that ignores its input and returns fixed detections (tests pre/post-processing)."""
    w, h = size
    b = np.asarray(boxes, np.float32).reshape(-1, 4)
    nodes = [
        helper.make_node(
            "Constant",
            [],
            ["boxes"],
            value=helper.make_tensor("b", TensorProto.FLOAT, b.shape, b.ravel()),
        ),
        helper.make_node(
            "Constant",
            [],
            ["scores"],
            value=helper.make_tensor("s", TensorProto.FLOAT, [len(scores)], scores),
        ),
        helper.make_node(
            "Constant",
            [],
            ["labels"],
            value=helper.make_tensor("l", TensorProto.INT64, [len(labels)], labels),
        ),
    ]
    graph = helper.make_graph(
        nodes,
        "const",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, [1, 3, h, w])],
        [
            helper.make_tensor_value_info("boxes", TensorProto.FLOAT, [None, 4]),
            helper.make_tensor_value_info("scores", TensorProto.FLOAT, [None]),
            helper.make_tensor_value_info("labels", TensorProto.INT64, [None]),
        ],
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    for k, v in {
        "classes": json.dumps(list(SIGN_CLASSES)),
        "image_size": json.dumps([w, h]),
        "label_offset": "1",
    }.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))
    return path


def test_onnx_detector_postprocessing(tmp_path):
    lu, ru, stop = sign_index("left_Uturn"), sign_index("right_Uturn"), sign_index("stop")
    model = _const_model(
        tmp_path / "m.onnx",
        boxes=[[10, 10, 40, 40], [11, 10, 41, 40], [100, 20, 130, 60], [200, 5, 220, 25]],
        scores=[0.80, 0.70, 0.90, 0.30],
        labels=[lu + 1, ru + 1, stop + 1, 1],
    )
    det = OnnxSignDetector(model, conf=0.6)
    out = det.detect(np.zeros((150, 300, 3), np.uint8))
    assert all(isinstance(d, Detection) for d in out)
    # Below conf dropped; the overlapping right_Uturn loses to left_Uturn; most confident first.
    assert [d.label for d in out] == ["stop", "left_Uturn"]
    assert out[0].confidence == pytest.approx(0.9)
    assert (out[1].x1, out[1].y2) == (10.0, 40.0)
    # Without the class-agnostic NMS both U-turn boxes come out.
    assert (
        len(
            OnnxSignDetector(model, conf=0.6, agnostic_iou=None).detect(
                np.zeros((150, 300, 3), np.uint8)
            )
        )
        == 3
    )
    # A frame of another size: boxes come back in that frame's pixels.
    big = det.detect(np.zeros((300, 600, 3), np.uint8))
    assert (big[0].x1, big[0].y1, big[0].x2, big[0].y2) == (200.0, 40.0, 260.0, 120.0)


def test_onnx_detector_reports_no_sign_below_the_label_height(tmp_path):
    model = _const_model(
        tmp_path / "m.onnx",
        boxes=[[10, 10, 30, 26], [100, 10, 112, 25.9], [200, 10, 208, 18]],  # 16, 15.9, 8 px
        scores=[0.9, 0.9, 0.3],
        labels=[1, 2, 3],
    )
    assert OnnxSignDetector(model).min_height_px == 0.0  # off unless asked
    det = OnnxSignDetector(model, conf=0.6, min_height_px=MIN_SIGN_HEIGHT_PX)
    frame = np.zeros((150, 300, 3), np.uint8)
    assert [d.x1 for d in det.detect(frame)] == [10.0]
    assert det.dropped_small == 1  # counted; the 8 px one fell under conf first
    # In the model's pixels: a frame twice as tall has the same boxes, scaled after the check.
    assert [d.y2 for d in det.detect(np.zeros((300, 600, 3), np.uint8))] == [52.0]
    assert len(OnnxSignDetector(model, conf=0.6, min_height_px=0).detect(frame)) == 2
    with pytest.raises(ValueError, match="min_height_px"):
        OnnxSignDetector(model, min_height_px=-1)


def test_onnx_detector_errors(tmp_path):
    model = _const_model(tmp_path / "m.onnx", [[0, 0, 1, 1]], [0.9], [1])
    det = OnnxSignDetector(model)
    with pytest.raises(ValueError, match="HxWx3 uint8"):
        det.detect(np.zeros((150, 300), np.uint8))
    with pytest.raises(FileNotFoundError):
        OnnxSignDetector(tmp_path / "missing.onnx")
    m = onnx.load(str(model))
    del m.metadata_props[:]
    onnx.save(m, str(tmp_path / "nometa.onnx"))
    with pytest.raises(ValueError, match="metadata"):
        OnnxSignDetector(tmp_path / "nometa.onnx")


def test_nms_numpy():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30]], np.float32)
    keep = nms_numpy(boxes, np.array([0.5, 0.9, 0.4]), 0.5)
    assert keep.tolist() == [1, 2]


# ---------------------------------------------------------------- torch side

torch = pytest.importorskip("torch")


def _cfg(**kw):
    """A detector training config for the tiny dataset: epochs only, one thread."""
    from edgedrive.learn.configs import TrainDetectorConfig

    return TrainDetectorConfig(**{"time_budget_s": None, "threads": 1, "seed": 0, **kw})


@pytest.mark.train
def test_flip_swaps_direction_classes(tiny_dataset):
    from edgedrive.data.dataset.boxes import BoxSample, SignBox
    from edgedrive.learn.signs.augment import flippable, to_target

    s = BoxSample(
        "x", Path("x.jpg"), "train", "s", (SignBox(sign_index("left_turn"), 10, 5, 30, 25),)
    )
    t = to_target(s, 300, flip=True)
    assert t["labels"].tolist() == [sign_index("right_turn") + 1]
    assert t["boxes"].tolist() == [[270.0, 5.0, 290.0, 25.0]]
    assert to_target(s, 300, flip=False)["labels"].tolist() == [sign_index("left_turn") + 1]
    assert flippable(s, SIGN_CLASSES)
    text = BoxSample(
        "y", Path("y.jpg"), "train", "s", (SignBox(sign_index("speed_10"), 1, 1, 9, 9),)
    )
    assert not flippable(text, SIGN_CLASSES)


@pytest.mark.train
def test_one_class_targets_count_tiny_ignored_signs():
    from edgedrive.data.dataset.boxes import BoxSample, IgnoredBox, SignBox
    from edgedrive.learn.signs.augment import to_target

    s = BoxSample(
        "x", Path("x.jpg"), "train", "s", (SignBox(sign_index("stop"), 10, 5, 30, 25),),
        (
            IgnoredBox(SignBox(0, 100, 40, 104, 48), "tiny"),
            IgnoredBox(SignBox(0, 0, 40, 0, 48), "tiny"),  # no area: not a target
            IgnoredBox(SignBox(1, 200, 40, 220, 60), "hidden"),
        ),
    )  # fmt: skip
    t = to_target(s, 300, flip=True, one_class=True, sign_reasons=("tiny",))
    assert t["labels"].tolist() == [0, 0]
    assert t["boxes"].tolist() == [[270.0, 5.0, 290.0, 25.0], [196.0, 40.0, 200.0, 48.0]]
    # Ten-class targets and an empty reason list use the labels only.
    assert len(to_target(s, 300, flip=False, sign_reasons=("tiny",))["labels"]) == 1
    assert len(to_target(s, 300, flip=False, one_class=True)["labels"]) == 1


@pytest.mark.train
def test_augment_batch_flips_image_and_swaps_class(tmp_path):
    from edgedrive.data.dataset.boxes import BoxSample, SignBox
    from edgedrive.learn.signs.augment import Augment

    rgb = np.zeros((150, 300, 3), np.uint8)
    rgb[:, :10] = 200  # a bright stripe on the left edge
    s = BoxSample(
        "x", Path("x.jpg"), "train", "s", (SignBox(sign_index("left_Uturn"), 10, 5, 30, 25),)
    )
    aug = Augment(SIGN_CLASSES, flip_prob=1.0, rng=np.random.default_rng(0), photometric=False)
    imgs, tgts = aug.batch([s, s], [rgb, rgb])
    assert imgs[0].shape == (3, 150, 300) and imgs[0].dtype == torch.float32
    assert float(imgs[0][:, :, -10:].mean()) == pytest.approx(200 / 255, abs=1e-5)  # now right
    assert float(imgs[0][:, :, :10].mean()) == 0.0
    assert tgts[1]["labels"].tolist() == [sign_index("right_Uturn") + 1]
    assert rgb[0, 0, 0] == 200  # the cached image is not modified
    text = BoxSample("y", Path("y.jpg"), "train", "s", (SignBox(sign_index("stop"), 1, 1, 9, 9),))
    imgs, tgts = aug.batch([text], [rgb])
    assert float(imgs[0][:, :, :10].mean()) > 0.7  # text sign: never flipped
    assert tgts[0]["labels"].tolist() == [sign_index("stop") + 1]


@pytest.mark.train
def test_photometric_ranges_and_determinism():
    from edgedrive.learn.signs.augment import Photometric

    x = torch.rand(8, 3, 30, 60, generator=torch.Generator().manual_seed(0))
    a = Photometric(np.random.default_rng(1))(x.clone())
    b = Photometric(np.random.default_rng(1))(x.clone())
    assert torch.equal(a, b) and a.shape == x.shape
    assert float(a.min()) >= 0.0 and float(a.max()) <= 1.0
    per_image_change = (a - x).abs().mean(dim=(1, 2, 3))
    assert int((per_image_change > 1e-3).sum()) >= 6  # p=0.8 per effect: almost all change
    off = Photometric(np.random.default_rng(1), p=0.0, noise_p=0.0)
    assert torch.allclose(off(x.clone()), x, atol=1e-6)  # neutral factors are the identity
    dark = Photometric(np.random.default_rng(2), p=0.0, noise_p=0.0, gain=(0.5, 0.5))
    dark.p = 1.0
    dark.contrast = dark.saturation = (1.0, 1.0)
    dark.tint = dark.ramp = (0.0, 0.0)
    dark.gamma = (1.0, 1.0)
    assert torch.allclose(dark(x.clone()), x * 0.5, atol=1e-6)
    with pytest.raises(ValueError, match="B, 3, H, W"):
        Photometric(np.random.default_rng(0))(x[0])


@pytest.mark.train
def test_tiny_backbone_levels_and_builder_errors():
    from edgedrive.learn.signs.model import ARCHS, DEFAULT_ARCH, TinyFPNBackbone, build_detector

    bb = TinyFPNBackbone().eval()
    with torch.no_grad():
        feats = bb(torch.rand(1, 3, 160, 320))
    assert bb.strides == (8, 16, 32)
    assert [tuple(f.shape[-2:]) for f in feats.values()] == [(20, 40), (10, 20), (5, 10)]
    assert all(f.shape[1] == bb.out_channels for f in feats.values())
    assert DEFAULT_ARCH == "fcos_cls" and set(ARCHS) >= {"fcos_cls", "fcos_tiny", "ssdlite"}
    with pytest.raises(ValueError, match="unknown detector arch"):
        build_detector("yolo")  # type: ignore[arg-type]
    n_params = sum(p.numel() for p in build_detector().parameters())
    assert n_params < 1_000_000  # small enough to train for many epochs on a CPU


@pytest.mark.train
@pytest.mark.parametrize("arch", ["fcos_cls", "fcos_tiny"])
def test_checkpoint_round_trip(tmp_path, arch):
    from edgedrive.learn.signs.model import (
        build_detector,
        load_detector_checkpoint,
        save_detector_checkpoint,
    )

    torch.manual_seed(0)
    m = build_detector(arch).eval()
    meta = {
        "arch": arch,
        "classes": list(SIGN_CLASSES),
        "input_size": [300, 150],
        "image_size": [300, 150],
        "label_offset": 1,
    }
    p = save_detector_checkpoint(tmp_path / "d.pt", m, meta)
    torch.load(p, weights_only=True)  # must not need pickle of arbitrary objects
    m2, meta2 = load_detector_checkpoint(p)
    assert meta2 == meta
    sd, sd2 = m.state_dict(), m2.state_dict()
    assert sd.keys() == sd2.keys()
    assert all(torch.equal(sd[k], sd2[k]) for k in sd)


@pytest.mark.slow
@pytest.mark.train
@pytest.mark.parametrize("arch", ["fcos_cls", "fcos_tiny"])
def test_train_export_and_onnx_matches_torch(tiny_dataset, tmp_path, arch):
    from edgedrive.learn.signs.evaluate import evaluate_onnx
    from edgedrive.learn.signs.model import box_stage, load_detector_checkpoint
    from edgedrive.learn.signs.onnx_export import export_detector_onnx
    from edgedrive.learn.signs.train import train_detector

    torch.set_num_threads(1)
    metrics = train_detector(tiny_dataset, tmp_path, _cfg(epochs=1, batch_size=6, arch=arch))
    assert metrics["steps"] == 1 and metrics["epochs_completed"] == 1
    assert metrics["arch"] == arch and metrics["images_seen"] == 6
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["test"]["n_images"] == 4
    assert (tmp_path / "confusion_test.png").is_file()
    # An untrained model's scores are near-ties, so top-k and NMS may keep different boxes
    # in torch and ONNX Runtime: compare with no suppression and no top-k cut instead.
    limits = {"nms_iou": 1.0, "max_detections": 100_000, "topk_candidates": 100_000}
    onnx_path = export_detector_onnx(
        tmp_path / "detector.pt", tmp_path / "d.onnx", score_thresh=0.0, **limits
    )
    model, _ = load_detector_checkpoint(tmp_path / "detector.pt")
    boxer = box_stage(model)
    boxer.score_thresh, boxer.nms_thresh = 0.0, 1.0
    boxer.detections_per_img = boxer.topk_candidates = 100_000
    if arch == "fcos_cls":
        model.max_crops = 100_000
    _, samples = read_boxes_dataset(tiny_dataset)
    bgr = cv2.imread(str(samples[0].image))
    x = torch.from_numpy(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)).permute(2, 0, 1).float() / 255
    with torch.no_grad():
        ref = model([x])[0]
    det = OnnxSignDetector(onnx_path, conf=0.0, agnostic_iou=None)
    out = det.detect(bgr)
    # FCOS keeps a logit for network label 0 (background): the runtime drops and counts those.
    # The two-stage model's labels come from its classifier's sign classes: all >= 1.
    sign = ref["labels"] >= 1
    assert len(out) == int(sign.sum()) > 1000
    assert det.dropped_bad_label == int((~sign).sum())
    assert (det.dropped_bad_label > 0) == (arch == "fcos_tiny")
    got = np.array(sorted(d.confidence for d in out))
    assert np.allclose(got, np.sort(ref["scores"][sign].numpy()), atol=1e-4)
    exported = export_detector_onnx(tmp_path / "detector.pt", tmp_path / "e.onnx")
    rep = evaluate_onnx(exported, tiny_dataset, split="test")
    assert rep["n_images"] == 4
    _check_detector_selfcheck(exported, tiny_dataset, tmp_path)


def _check_detector_selfcheck(onnx_path: Path, data: Path, tmp_path: Path) -> None:
    """The stored reference passes here; one confident detection the model does not make fails."""
    from edgedrive.learn.export import DETECTOR_SELFCHECK_FLOOR, embed_detector_selfcheck
    from edgedrive.perception import selfcheck

    assert embed_detector_selfcheck(onnx_path, data, split="test") == 4
    r = OnnxSignDetector(onnx_path).selfcheck
    assert r is not None and r.passed and r.identical and r.kind == "detections"
    proto = onnx.load(str(onnx_path))
    prop = next(p for p in proto.metadata_props if p.key == selfcheck.METADATA_KEY)
    ref = selfcheck.decode_reference(prop.value)
    extra = np.array([[0, 10, 10, 40, 40, DETECTOR_SELFCHECK_FLOOR + 0.5, 99]], np.float32)
    prop.value = selfcheck.encode_reference(
        dataclasses.replace(ref, outputs=np.concatenate([ref.outputs, extra]))
    )
    onnx.save(proto, str(tmp_path / "bad.onnx"))
    with pytest.raises(selfcheck.SelfCheckError, match="1 confident detections unmatched"):
        OnnxSignDetector(tmp_path / "bad.onnx")


@pytest.mark.slow
@pytest.mark.train
def test_training_reduces_the_loss(tiny_dataset, tmp_path):
    from edgedrive.learn.signs.train import train_detector

    m = train_detector(tiny_dataset, tmp_path, _cfg(epochs=12, batch_size=6, log_every=1, lr=2e-3))
    losses = [h["loss"] for h in m["history"]]
    assert len(losses) == 12
    assert np.mean(losses[-3:]) < 0.8 * np.mean(losses[:3])


# Checkpoint metadata of a two-stage model, as train_detector writes it (less the stored options).
TWO_STAGE_META = {
    "arch": "fcos_cls",
    "classes": list(SIGN_CLASSES),
    "input_size": [300, 150],
    "image_size": [300, 150],
    "label_offset": 1,
}


@pytest.mark.train
def test_two_stage_checkpoint_keeps_its_fpn_levels(tmp_path):
    from edgedrive.learn.signs.model import (
        BOX_LEVELS,
        build_detector,
        load_detector_checkpoint,
        save_detector_checkpoint,
    )

    other = (2, 3, 4)
    assert tuple(BOX_LEVELS) != other
    m = build_detector("fcos_cls", box_levels=other)
    # Stored in the metadata, and inferred from the weights when a checkpoint lacks it.
    for name, extra in (("with.pt", {"box_levels": list(other)}), ("without.pt", {})):
        save_detector_checkpoint(tmp_path / name, m, {**TWO_STAGE_META, **extra})
        m2, _ = load_detector_checkpoint(tmp_path / name)
        assert m2.detector.backbone.levels == other


def _assigned_strides(model, box: list[float]) -> set[int]:
    """The strides (px) of the FCOS levels whose locations train on ``box`` (xyxy px)."""
    fcos = model.detector
    seen: dict[str, torch.Tensor] = {}
    real = fcos.head.compute_loss

    def spy(targets, head_outputs, anchors, matched_idxs):
        seen["anchors"], seen["matched"] = anchors[0], matched_idxs[0]
        return real(targets, head_outputs, anchors, matched_idxs)

    fcos.head.compute_loss = spy
    fcos.train()
    fcos([torch.rand(3, 150, 300)], [{"boxes": torch.tensor([box]), "labels": torch.tensor([0])}])
    a = seen["anchors"][seen["matched"] >= 0]
    sizes = (a[:, 2] - a[:, 0]).tolist()
    scale = fcos.anchor_generator.sizes[0][0] / fcos.backbone.strides[0]
    return {round(s / scale) for s in sizes}


@pytest.mark.parametrize(
    ("scale", "expected"),
    [(1.0, [{4}, {4}, {8}]), (0.5, [{4}, {8}, {16}])],
)
def test_box_anchor_scale_spreads_signs_over_the_fpn_levels(scale, expected):
    from edgedrive.learn.signs.model import build_detector

    torch.manual_seed(0)
    m = build_detector("fcos_cls", box_anchor_scale=scale)
    # Square signs 16, 30 and 60 px tall, centred on a grid point of every level.
    got = [
        _assigned_strides(m, [150 - h / 2, 64 - h / 2, 150 + h / 2, 64 + h / 2])
        for h in (16, 30, 60)
    ]
    assert got == expected


def test_box_anchor_scale_must_give_even_anchor_sizes():
    from edgedrive.learn.signs.model import build_detector

    with pytest.raises(ValueError, match="even integer"):
        build_detector("fcos_cls", box_anchor_scale=0.3)


@pytest.mark.train
def test_two_stage_checkpoint_keeps_its_anchor_scale_and_classifier_norm(tmp_path):
    from edgedrive.learn.signs.model import (
        BOX_ANCHOR_SCALE,
        build_detector,
        load_detector_checkpoint,
        save_detector_checkpoint,
    )

    assert BOX_ANCHOR_SCALE != 1.0
    m = build_detector("fcos_cls")
    # A checkpoint without the keys predates them: anchors were the strides, scaling fixed.
    for name, extra, scale, norm in (
        ("with.pt", {"box_anchor_scale": BOX_ANCHOR_SCALE, "classifier_norm": "crop"},
         BOX_ANCHOR_SCALE, "crop"),
        ("without.pt", {}, 1.0, "fixed"),
    ):  # fmt: skip
        save_detector_checkpoint(tmp_path / name, m, {**TWO_STAGE_META, **extra})
        m2, _ = load_detector_checkpoint(tmp_path / name)
        fcos = m2.detector
        assert fcos.anchor_generator.sizes[0][0] == fcos.backbone.strides[0] * scale
        assert m2.classifier.norm == norm


@pytest.mark.train
@pytest.mark.parametrize("bf16", [False, True])
def test_classifier_trains_in_either_precision_and_keeps_float32_weights(tiny_dataset, bf16):
    from edgedrive.learn.signs.classifier import SignClassifier
    from edgedrive.learn.signs.schedule import Limit
    from edgedrive.learn.signs.train_classifier import (
        ClassifierRecipe,
        classifier_bf16_default,
        fit_classifier,
    )

    torch.set_num_threads(1)
    torch.manual_seed(0)
    _, samples = read_boxes_dataset(tiny_dataset)
    train = [s for s in samples if s.split == "train"]
    clf = SignClassifier(len(SIGN_CLASSES))
    conv = clf.features[0][0]
    dtypes: set[torch.dtype] = set()
    conv.register_forward_hook(lambda _m, _i, out: dtypes.add(out.dtype))
    before = clf.fc.weight.detach().clone()
    stats = fit_classifier(
        clf, train, [], None, SIGN_CLASSES, np.random.default_rng(0), torch.device("cpu"),
        Limit(epochs=1, budget_s=None), ClassifierRecipe(batch_size=16, bf16=bf16),
    )  # fmt: skip
    assert stats["steps"] >= 1 and stats["bf16"] is bf16
    # Autocast ran the convolutions in bf16; the weights the checkpoint gets stay float32,
    # in the default memory layout, and were trained.
    assert dtypes == {torch.bfloat16 if bf16 else torch.float32}
    assert conv.weight.dtype == clf.fc.weight.dtype == torch.float32
    assert conv.weight.is_contiguous()
    assert not torch.equal(before, clf.fc.weight)
    assert not clf.training
    # GPUs train the classifier in float32 by default (the bf16 speed-up is measured on CPU).
    assert classifier_bf16_default(torch.device("cuda")) is False


@pytest.mark.train
@pytest.mark.parametrize("arch", ["ssd_tiny", "ssdlite", "fcos", "retinanet"])
def test_the_comparison_architectures_still_build_and_detect(arch):
    """The alternatives docs/detector.md measures against: built, run, and give boxes."""
    from edgedrive.learn.signs.alternatives import ALTERNATIVE_INPUT_SIZES
    from edgedrive.learn.signs.model import INPUT_SIZES, build_detector

    assert INPUT_SIZES[arch] == ALTERNATIVE_INPUT_SIZES[arch]
    torch.manual_seed(0)
    m = build_detector(arch).eval()
    with torch.no_grad():
        (d,) = m([torch.rand(3, 150, 300)])
    assert d["boxes"].shape[1] == 4 and len(d["scores"]) == len(d["labels"])
