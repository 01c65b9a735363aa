"""`edgedrive eval line --data DATASET`: a line model scored offline on labelled frames.

One module fixture records two 2-s drives (nominal, dim), builds a line dataset, trains a line
model for one epoch and exports it to ONNX, all through the command line; the tests then
check the figures against a hand computation, the counts of the frames that cannot be
scored, the conversion of another camera's frames and ``--require``'s exit code.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from edgedrive.cli import main

THRESHOLD = 75.0  # a fixed grey level, so the hand computation needs no tuning


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    """(dataset folder, ONNX model) from a short recording and a one-epoch training."""
    pytest.importorskip("torch")  # only to make the model; the scoring needs none
    root = tmp_path_factory.mktemp("eval_line_data")
    rec = [
        "record", "--world", "oval", "--duration", "2", "--episodes", "1",
        "--episode-conditions", "nominal,dim", "--out", str(root / "bags"),
    ]  # fmt: skip
    assert main(rec) == 0
    bags = sorted(str(p) for p in (root / "bags").iterdir() if p.is_dir())
    assert len(bags) == 2
    assert main(["dataset", "build", *bags, "--task", "line", "--out", str(root / "ds")]) == 0
    run = root / "run"
    args = ["train", "line", "--data", str(root / "ds"), "--epochs", "1", "--out", str(run)]
    assert main(args) == 0
    model = root / "model.onnx"
    assert main(["export", "line", "--checkpoint", str(run / "model.pt"), "--out", str(model)]) == 0
    assert model.is_file()
    return root / "ds", model


def _samples(ds: Path) -> list[dict]:
    return [json.loads(x) for x in (ds / "samples.jsonl").read_text().splitlines()]


def _subset(src: Path, dst: Path, keep: list[dict]) -> Path:
    """A copy of dataset ``src`` whose index holds only ``keep`` (every image copied)."""
    shutil.copytree(src, dst)
    (dst / "samples.jsonl").write_text("".join(json.dumps(s) + "\n" for s in keep))
    return dst


def _pick(ds: Path, per_session: int) -> list[dict]:
    """The first ``per_session`` samples of each session."""
    out, seen = [], {}
    for s in _samples(ds):
        if seen.setdefault(s["session"], 0) < per_session:
            seen[s["session"]] += 1
            out.append(s)
    return out


def _eval(ds: Path, model: Path, out: Path, *extra: str) -> int:
    return main(["eval", "line", "--model", str(model), "--data", str(ds), "--split", "all",
                 "--threshold", str(THRESHOLD), "--out", str(out), *extra])  # fmt: skip


def _by_hand(ds: Path, keep: list[dict], model: Path) -> dict[str, list[float]]:
    """Per detector, each frame's error in frame px, computed without the scorer: the robot's
    detectors on the stored crop, the label moved down by the crop's 160 rows, a lost
    estimate at 480 px."""
    from edgedrive.perception.line import OnnxLineDetector, ThresholdLineDetector

    dets = {"onnx": OnnxLineDetector(model), "threshold": ThresholdLineDetector(THRESHOLD)}
    errs: dict[str, list[float]] = {k: [] for k in dets}
    for s in keep:
        img = cv2.imread(str(ds / s["image"]))
        lx, ly = s["label"]["x"], s["label"]["y"] + 160.0
        for k, d in dets.items():
            e = d.detect(img)
            errs[k].append(480.0 if e.lost else math.hypot(e.x_px - lx, e.y_px - ly))
    return errs


def test_figures_match_a_hand_computation(line, tmp_path, capsys):
    ds, model = line
    keep = _pick(ds, 3)
    sub = _subset(ds, tmp_path / "ds", keep)
    assert _eval(sub, model, tmp_path / "ev") == 0
    out = capsys.readouterr().out
    rep = json.loads((tmp_path / "ev" / "results.json").read_text())
    hand = _by_hand(sub, keep, model)
    assert rep["frames"]["scored"] == len(keep) == 9  # 3 of each of 3 sessions (one a -tail)
    onnx_m, thr = rep["models"]
    assert (onnx_m["baseline"], thr["baseline"], thr["model"]) == (False, True, "threshold")
    for m, key in ((onnx_m, "onnx"), (thr, "threshold")):
        e = np.array(hand[key])
        o = m["overall"]
        assert o["px_mean"] == pytest.approx(e.mean(), abs=1e-6)
        assert o["px_p95"] == pytest.approx(np.percentile(e, 95), abs=1e-6)
        assert o["px_max"] == pytest.approx(e.max(), abs=1e-6)
        assert o["lost"] == int(np.sum(e == 480.0))
        for session in {s["session"] for s in keep}:
            idx = [i for i, s in enumerate(keep) if s["session"] == session]
            assert m["per_session"][session]["px_mean"] == pytest.approx(e[idx].mean(), abs=1e-6)
        for cond in ("nominal", "dim"):
            idx = [i for i, s in enumerate(keep) if s["provenance"]["condition"] == cond]
            assert m["per_condition"][cond]["frames"] == len(idx) > 0
            assert m["per_condition"][cond]["px_max"] == pytest.approx(e[idx].max(), abs=1e-6)
        # The worst frame drawn is the frame with the largest error.
        assert m["worst"][0]["error_px"] == pytest.approx(e.max(), abs=1e-6)
        assert (tmp_path / "ev" / m["sheet"]).is_file()
    sheet = cv2.imread(str(tmp_path / "ev" / onnx_m["sheet"]))
    assert sheet is not None and sheet.shape[1] == 960  # two 480-px tiles a row
    # The printed table has the baseline beside the model, per session and per condition.
    assert "| all | 9 |" in out and "threshold mean / P95 / max px" in out
    n_dim = sum(s["provenance"]["condition"] == "dim" for s in keep)
    assert f"| condition dim | {n_dim} |" in out and "| session " in out


def test_unusable_frames_are_counted_never_dropped(line, tmp_path, capsys):
    ds, model = line
    keep = _pick(ds, 4)
    sub = _subset(ds, tmp_path / "ds", keep)
    session = keep[-1]["session"]  # the whole last session excluded, as a user does
    args = ["dataset", "exclude", str(sub), "--session", session, "--reason", "hit the wall"]
    assert main(args) == 0
    keep[1] = dict(keep[1], label={"x": 2000.0, "y": 112.0})  # outside the 960x224 image
    (sub / "samples.jsonl").write_text("".join(json.dumps(s) + "\n" for s in keep))
    (sub / keep[2]["image"]).write_bytes(b"not a jpeg")  # unreadable
    # The label app counts the frames it saved without a point in the header.
    header = json.loads((sub / "dataset.json").read_text())
    header["labelling"] = {"labelled": len(keep), "no_line": 3, "skipped": 1, "unlabelled": 0}
    (sub / "dataset.json").write_text(json.dumps(header))
    capsys.readouterr()
    rc = _eval(sub, model, tmp_path / "ev")
    out = capsys.readouterr().out
    assert rc == 0
    f = json.loads((tmp_path / "ev" / "results.json").read_text())["frames"]
    n_last = sum(s["session"] == session for s in keep)
    assert f["index_problems_any_split"] == {"label_outside_image": 1}
    assert f["not_scored"] == {"excluded: x1": n_last, "unreadable: corrupt_image": 1}
    assert f["scored"] == len(keep) - 1 - 1 - n_last
    assert f["in_split"] == len(keep) - 1  # the line with the bad label is in no split
    assert "not scored: unreadable: corrupt_image: 1" in out
    assert f["label_log_without_point"] == {"no_line": 3, "skipped": 1, "unlabelled": 0}
    assert "label_outside_image): 1" in out and "not scored: excluded: x1" in out
    assert "saved as no_line: 3" in out and "saved as skipped: 1" in out


def test_other_camera_frames_are_scored_in_contract_pixels(line, tmp_path):
    """The same frames as a half-size camera's line crops (480x112, labels halved) score the
    same labels in px of the 960-px frame, and nearly the same errors."""
    ds, model = line
    keep = _pick(ds, 2)
    full = _subset(ds, tmp_path / "full", keep)
    half = _subset(ds, tmp_path / "half", [])
    rows = []
    for s in keep:
        img = cv2.imread(str(ds / s["image"]))
        cv2.imwrite(str(half / s["image"]), cv2.resize(img, (480, 112), cv2.INTER_AREA))
        lab = {"x": s["label"]["x"] / 2, "y": s["label"]["y"] / 2}
        rows.append(dict(s, label=lab, width=480, height=112))
    (half / "samples.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    cam = tmp_path / "half_cam.yaml"
    cam.write_text("name: half\nwidth: 480\nheight: 272\nfx: 300\nfy: 300\nheight_m: 0.1\n"
                   "pitch_deg: 30\n")  # fmt: skip
    assert _eval(full, model, tmp_path / "ev_full") == 0
    assert _eval(half, model, tmp_path / "ev_half", "--camera", str(cam)) == 0
    a = json.loads((tmp_path / "ev_full" / "results.json").read_text())
    b = json.loads((tmp_path / "ev_half" / "results.json").read_text())
    assert b["frames"]["image_kinds"] == {"camera_crop": len(keep)}
    for ma, mb in zip(a["models"], b["models"], strict=True):
        la = {w["id"]: w["label"] for w in ma["worst"]}
        lb = {w["id"]: w["label"] for w in mb["worst"]}
        assert la.keys() == lb.keys()
        for k in la:
            assert lb[k] == pytest.approx(la[k], abs=1e-9)
    # A model sees the half-size crop through another resize: close, not identical.
    assert b["models"][0]["overall"]["px_mean"] == pytest.approx(
        a["models"][0]["overall"]["px_mean"], abs=15.0
    )


def test_camera_frames_score_as_their_crops(line, tmp_path):
    """The crops put back into 960x544 camera frames (labels in frame rows) score exactly as
    the crops: the line follower's own crop rows take them out again."""
    ds, model = line
    keep = _pick(ds, 2)
    crops = _subset(ds, tmp_path / "crops", keep)
    frames = _subset(ds, tmp_path / "frames", [])
    rows = []
    for s in keep:
        frame = np.full((544, 960, 3), 255, np.uint8)  # outside the crop: never read
        frame[160:384] = cv2.imread(str(ds / s["image"]))
        cv2.imwrite(str(frames / s["image"]).replace(".jpg", ".png"), frame)
        lab = {"x": s["label"]["x"], "y": s["label"]["y"] + 160}
        img = s["image"].replace(".jpg", ".png")
        rows.append(dict(s, image=img, label=lab, width=960, height=544))
    (frames / "samples.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert _eval(crops, model, tmp_path / "ev_crops") == 0
    assert _eval(frames, model, tmp_path / "ev_frames") == 0
    a = json.loads((tmp_path / "ev_crops" / "results.json").read_text())
    b = json.loads((tmp_path / "ev_frames" / "results.json").read_text())
    assert b["frames"]["image_kinds"] == {"camera": len(keep)}
    for ma, mb in zip(a["models"], b["models"], strict=True):
        assert mb["overall"] == pytest.approx(ma["overall"], abs=1e-9)


def test_require_and_flags(line, tmp_path, capsys):
    ds, model = line
    sub = _subset(ds, tmp_path / "ds", _pick(ds, 2))
    assert _eval(sub, model, tmp_path / "a", "--require", "px_max=100000,lost_frac=1") == 0
    assert "verdict: PASS" in capsys.readouterr().out
    assert _eval(sub, model, tmp_path / "b", "--require", "px_mean=0.001") == 1
    assert "verdict: FAIL (px_mean)" in capsys.readouterr().out
    # A closed-loop metric with --data, and --data with --world, are errors naming them.
    assert _eval(sub, model, tmp_path / "c", "--require", "laps=1") == 1
    assert "--require laps: not a metric of eval line --data" in capsys.readouterr().err
    assert _eval(sub, model, tmp_path / "d", "--world", "oval") == 1
    assert "--data and --world: give one" in capsys.readouterr().err
    # A checkpoint is refused before the dataset is read, with the export command.
    assert _eval(sub, model.parent / "run" / "model.pt", tmp_path / "e") == 1
    assert "PyTorch checkpoint" in capsys.readouterr().err


def test_scoring_imports_no_torch(line, tmp_path):
    ds, model = line
    sub = _subset(ds, tmp_path / "ds", _pick(ds, 1))
    code = (
        "import sys; from edgedrive.cli import main; "
        f"rc = main(['eval', 'line', '--model', {str(model)!r}, '--data', {str(sub)!r}, "
        f"'--split', 'all', '--out', {str(tmp_path / 'ev')!r}]); "
        "assert rc == 0, rc; assert 'torch' not in sys.modules, 'torch imported'"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
