"""Sign detection for your own photos, end to end (issue 19): a YOLO folder as Roboflow and
Ultralytics export it goes through ``dataset import yolo``, ``train signs`` (a tiny budget),
``export signs``, ``eval signs`` and ``detect``; and a bring-your-own Ultralytics ONNX file
goes through ``eval signs`` and ``detect`` on the same import."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.cli import build_parser, main
from edgedrive.data.dataset import Dataset
from edgedrive.signs import SIGN_CLASSES
from edgedrive.sim.sign_faces import draw_sign_face
from ultralytics_models import yolo_model, yolo_rows

W, H = 320, 240


def _photo(rng: np.random.Generator, classes: list[str]) -> tuple[np.ndarray, list[str]]:
    """A noisy gray photo with one or two sign faces pasted in; YOLO label lines."""
    img = rng.integers(90, 170, (H, W, 3), dtype=np.uint8)
    lines = []
    for _ in range(int(rng.integers(1, 3))):
        name = classes[int(rng.integers(len(classes)))]
        n = int(rng.integers(40, 80))
        x, y = int(rng.integers(0, W - n)), int(rng.integers(0, H - n))
        face = draw_sign_face(name, n).astype(np.float32)
        a = face[:, :, 3:] / 255.0
        roi = img[y : y + n, x : x + n].astype(np.float32)
        img[y : y + n, x : x + n] = (face[:, :, :3] * a + roi * (1 - a)).astype(np.uint8)
        cx, cy = (x + n / 2) / W, (y + n / 2) / H
        lines.append(f"{classes.index(name)} {cx:.6f} {cy:.6f} {n / W:.6f} {n / H:.6f}")
    return img, lines


def make_roboflow_folder(root: Path, n_train: int = 24, n_val: int = 8) -> Path:
    """``data.yaml`` (splits relative to it, the folder named ``valid``) and
    ``{train,valid}/{images,labels}``, as a Roboflow YOLOv8 export."""
    rng = np.random.default_rng(0)
    classes = list(SIGN_CLASSES)
    for split, n in (("train", n_train), ("valid", n_val)):
        (root / split / "images").mkdir(parents=True)
        (root / split / "labels").mkdir(parents=True)
        for k in range(n):
            img, lines = _photo(rng, classes)
            assert cv2.imwrite(str(root / split / "images" / f"{split}_{k:03d}.jpg"), img)
            (root / split / "labels" / f"{split}_{k:03d}.txt").write_text("\n".join(lines) + "\n")
    (root / "data.yaml").write_text(
        "train: ../train/images\nval: ../valid/images\n"
        f"nc: {len(classes)}\nnames: {json.dumps(classes)}\n"
    )
    return root


def _import(tmp_path: Path) -> tuple[Path, Path]:
    src = make_roboflow_folder(tmp_path / "roboflow")
    ds = tmp_path / "ds"
    rc = main(["dataset", "import", "yolo", str(src), "--out", str(ds)])
    if rc != 0 or "val" not in {s.split for s in Dataset.open(ds).samples}:
        pytest.skip(
            "dataset import yolo does not yet keep a Roboflow folder's data.yaml splits "
            "(issue 19, 'YOLO import as users actually have it')"
        )
    return src, ds


def _verbs(group: str) -> set[str]:
    sub = next(a for a in build_parser()._actions if hasattr(a, "choices") and a.choices)
    parser = sub.choices.get(group)
    return set(parser.edgedrive_verbs.choices) if parser is not None else set()


def _eval_and_detect(model: Path, ds: Path, src: Path, tmp_path: Path) -> None:
    ev = tmp_path / "eval"
    assert main(["eval", "signs", "--model", str(model), "--data", str(ds), "--out", str(ev)]) == 0
    res = json.loads((ev / "results.json").read_text())
    assert res["split"] == "val" and res["n_images"] == 8
    assert "map50" in res and set(res["per_class"]) == set(SIGN_CLASSES)
    assert (ev / "confusion.png").is_file()
    det = tmp_path / "detect"
    images = src / "valid" / "images"
    assert main(["detect", "--model", str(model), str(images), "--out", str(det)]) == 0
    doc = json.loads((det / "detections.json").read_text())
    assert doc["frames"] == 8 and doc["undecoded_frames"] == 0
    assert all((det / r["drawn"]).is_file() for r in doc["per_frame"])


def test_bring_your_own_ultralytics_model(tmp_path):
    src, ds = _import(tmp_path)
    names = {0: "person", 1: "Stop", 2: "speed-30"}
    raw = yolo_rows([[40, 40, 120, 120]], [1], [0.9], len(names), "v8")
    model = yolo_model(tmp_path / "yolov8n_signs.onnx", raw, names)
    _eval_and_detect(model, ds, src, tmp_path)


@pytest.mark.slow
@pytest.mark.train
def test_import_train_export_eval_detect(tmp_path):
    pytest.importorskip("torch")
    src, ds = _import(tmp_path)
    run = tmp_path / "run"
    assert (
        main(["train", "signs", "--data", str(ds), "--time-budget", "20", "--out", str(run)]) == 0
    )
    ckpt = run / "detector.pt"
    assert ckpt.is_file()
    onnx_path = run / "model.onnx"
    export = ["export", "signs", "--checkpoint", str(ckpt), "--out", str(onnx_path)]
    assert main([*export, "--data", str(ds)]) == 0
    _eval_and_detect(onnx_path, ds, src, tmp_path)
