"""``edgedrive detect`` over images, folders, videos and bags, and ``eval`` as a verb group."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.data.bag import BagRecorder
from edgedrive.types import Image
from ultralytics_models import yolo_model, yolo_rows

NAMES = {0: "stop", 1: "bump"}


@pytest.fixture
def model(tmp_path) -> Path:
    """A v8 model finding one stop sign at (40, 40, 120, 120) of its 320x320 input."""
    raw = yolo_rows([[40, 40, 120, 120]], [0], [0.9], len(NAMES), "v8")
    return yolo_model(tmp_path / "yolo.onnx", raw, NAMES)


def _photo(path: Path, size=(320, 320)) -> Path:
    h, w = size
    img = np.full((h, w, 3), 128, np.uint8)
    cv2.rectangle(img, (10, 10), (60, 60), (0, 0, 255), -1)
    assert cv2.imwrite(str(path), img)
    return path


def test_images_and_a_folder_give_pngs_and_json(tmp_path, model, capsys):
    folder = tmp_path / "photos"
    (folder / "sub").mkdir(parents=True)
    _photo(folder / "a.jpg")
    _photo(folder / "sub" / "b.png", size=(640, 640))
    (folder / "broken.jpg").write_bytes(b"\xff\xd8 not a jpeg")
    (folder / "labels.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    single = _photo(tmp_path / "single.png")
    out = tmp_path / "out"
    assert main(["detect", "--model", str(model), str(folder), str(single), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "3 frames, 3 detections" in captured.out and "1 files" in captured.out
    assert "1 frames could not be decoded" in captured.err and "broken.jpg" in captured.err
    doc = json.loads((out / "detections.json").read_text())
    assert doc["frames"] == 3 and doc["undecoded_frames"] == 1 and doc["other_files_skipped"] == 1
    assert doc["undecoded"][0]["source"].endswith("broken.jpg")
    by_name = {Path(r["source"]).name: r for r in doc["per_frame"]}
    big = by_name["b.png"]
    assert (big["width"], big["height"]) == (640, 640)
    (d,) = big["detections"]
    assert d["class"] == "stop" and d["score"] == pytest.approx(0.9)
    assert d["box_xyxy_px"] == pytest.approx([80, 80, 240, 240])
    for rec in doc["per_frame"]:
        assert (out / rec["drawn"]).is_file()
    assert (out / "single.png").is_file() and (out / "photos" / "sub" / "b.png").is_file()
    assert (out / "config.yaml").is_file()


def _video(path: Path, n: int = 5) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 240))
    assert w.isOpened()
    for k in range(n):
        w.write(np.full((240, 320, 3), 40 * k, np.uint8))
    w.release()
    return path


def test_a_video_gives_an_animation_and_stamped_frames(tmp_path, model):
    video = _video(tmp_path / "drive.mp4")
    out = tmp_path / "out"
    assert main(["detect", "--model", str(model), str(video), "--format", "gif", "--every", "2",
                 "--out", str(out)]) == 0  # fmt: skip
    doc = json.loads((out / "detections.json").read_text())
    assert [r["frame"] for r in doc["per_frame"]] == [0, 2, 4]
    assert [r["stamp_s"] for r in doc["per_frame"]] == pytest.approx([0.0, 0.2, 0.4])
    assert (out / "drive.mp4.gif").is_file()
    out2 = tmp_path / "out2"
    assert main(["detect", "--model", str(model), str(video), "--out", str(out2)]) == 0
    cap = cv2.VideoCapture(str(out2 / "drive.mp4.mp4"))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    cap.release()


def test_a_bag_is_read_on_its_image_topic(tmp_path, model):
    bag = tmp_path / "bag"
    with BagRecorder(bag, image_format="jpeg") as rec:
        for k in range(4):
            t = 1.0 + k / 10
            rec.write_image(t, Image(t, np.full((150, 300, 3), 30 * k, np.uint8)))
    out = tmp_path / "out"
    assert main(["detect", "--model", str(model), str(bag), "--out", str(out)]) == 0
    doc = json.loads((out / "detections.json").read_text())
    assert doc["frames"] == 4 and doc["undecoded_frames"] == 0
    first = doc["per_frame"][0]
    assert first["topic"] == "/image_raw/compressed" and first["stamp_s"] == pytest.approx(1.0)
    assert (first["width"], first["height"]) == (300, 150)
    assert (out / "bag.mp4").is_file()
    assert main(["detect", "--model", str(model), str(bag), "--topic", "/cam", "--out",
                 str(tmp_path / "o3")]) == 1  # fmt: skip


def test_nothing_decodable_is_an_error_and_bad_inputs_are_named(tmp_path, model, capsys):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"junk")
    assert main(["detect", "--model", str(model), str(bad), "--out", str(tmp_path / "o")]) == 1
    assert "no frame could be decoded" in capsys.readouterr().err
    doc = tmp_path / "notes.docx"
    doc.write_text("x")
    assert main(["detect", "--model", str(model), str(doc), "--out", str(tmp_path / "o2")]) == 1
    assert "notes.docx: not an image" in capsys.readouterr().err


def test_eval_is_a_group_and_the_old_form_still_means_eval_line(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    out = capsys.readouterr().out
    assert "line " in out and "signs " in out
    with pytest.raises(SystemExit) as exit_:
        main(["eval", "--model", "threshold", "--laps", "0"])
    assert exit_.value.code == 2
    assert "--laps: must be an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["eval", "signs", "--help"])
    assert "--world" in capsys.readouterr().out
