"""End to end on small data: simulator drives of the Donkey car -> drive dataset -> `train
pilot` (fast, 2 epochs) -> `export pilot --int8` -> PilotDriver on a 640x480 frame; resume;
the INT8 gate failing loudly."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from edgedrive.cli import main
from edgedrive.data.build import BuildOptions, build_from_bags
from edgedrive.perception.pilot import PilotDriver
from edgedrive.sim.record import RecordConfig, record_sim


@pytest.fixture(scope="module")
def drive_ds(tmp_path_factory):
    root = tmp_path_factory.mktemp("pilot_e2e")
    bags = []
    for i, (world, cond) in enumerate([("oval", "nominal"), ("oval", "warm"), ("figure8", "dim")]):
        bag = root / "bags" / f"s{i}"
        cfg = RecordConfig(world=world, robot="donkey", camera="donkey_160x120",
                           driver="wander", duration_s=6.0, condition=cond, seed=i)  # fmt: skip
        record_sim(bag, cfg, progress=False)
        bags.append(bag)
    split = {"s0": "train", "s1": "val", "s2": "train"}
    build_from_bags(
        bags, root / "ds", options=BuildOptions(split_overrides=split), task="drive", progress=False
    )
    return root


def test_train_export_int8_and_drive(drive_ds, capsys):
    run = drive_ds / "run"
    ds = str(drive_ds / "ds")
    # 1 s of s0 excluded: training leaves those frames out and counts them.
    excl = ["dataset", "exclude", ds, "--session", "s0", "--from", "0", "--to", "1",
            "--reason", "test"]  # fmt: skip
    assert main(excl) == 0
    args = ["train", "pilot", "--data", str(drive_ds / "ds"), "--arch", "fast",
            "--outputs", "steering,throttle", "--epochs", "2", "--out", str(run)]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "2 train sessions" in out and "1 val sessions" in out
    m = json.loads((run / "metrics.json").read_text())
    assert m["train_sessions"] == 2 and m["val_sessions"] == 1
    assert 15 <= m["excluded"] <= 25  # 1 s at 20 Hz, both ends included
    assert m["n_train"] + m["excluded"] == sum(
        1 for line in (drive_ds / "ds" / "samples.jsonl").read_text().splitlines()
        if '"split": "train"' in line
    )  # fmt: skip
    assert len(m["epochs"]) == 2 and m["best_epoch"] in (1, 2)
    assert (run / "loss.png").stat().st_size > 0 and (run / "config.yaml").is_file()

    onnx_path = run / "pilot.onnx"
    assert main(["export", "pilot", "--run", str(run), "--int8", "--out", str(onnx_path)]) == 0
    out = capsys.readouterr().out
    assert "INT8 drift from FP32 steering P95" in out
    rep = json.loads((run / "pilot.export.json").read_text())
    assert rep["int8"]["passed"] and rep["int8"]["drift"]["steering"]["p95"] <= 0.05

    frame = cv2.imread(str(next((drive_ds / "ds" / "images").rglob("*.jpg"))))
    big = cv2.resize(frame, (640, 480), interpolation=cv2.INTER_LINEAR)
    for path in (onnx_path, run / "pilot.int8.onnx"):
        drv = PilotDriver(path)
        assert drv.spec.camera == "donkey_160x120"
        assert drv.spec.outputs == ("steering", "throttle")
        o = drv.predict(big)
        assert o.valid and -1 <= o.steering <= 1
        assert drv.spec.throttle_min <= o.throttle <= drv.spec.throttle_max


def test_resume_continues_from_last(drive_ds):
    run = drive_ds / "resume"
    base = ["train", "pilot", "--data", str(drive_ds / "ds"), "--outputs", "steering",
            "--out", str(run)]  # fmt: skip
    assert main([*base, "--epochs", "1"]) == 0
    assert main([*base, "--epochs", "2", "--resume"]) == 0
    m = json.loads((run / "metrics.json").read_text())
    assert [e["epoch"] for e in m["epochs"]] == [1, 2]
    assert any("resumed" in n for n in m["notes"])


@pytest.mark.parametrize("bound", ["GATE_P95_STEERING", "GATE_MAX_STEERING"])
def test_int8_gate_fails_loudly(drive_ds, monkeypatch, capsys, bound):
    import edgedrive.learn.pilot.quantize as q

    run = drive_ds / "resume"  # trained by the test above, or train it here
    if not (run / "model.pt").is_file():
        args = ["train", "pilot", "--data", str(drive_ds / "ds"), "--epochs", "1",
                "--out", str(run)]  # fmt: skip
        assert main(args) == 0
    monkeypatch.setattr(q, bound, -1.0)  # no model can pass this bound
    out = run / "gated.onnx"
    assert main(["export", "pilot", "--run", str(run), "--int8", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "INT8 REJECTED" in err and "steering P95" in err and "largest" in err
    assert (run / "gated.int8.rejected.onnx").is_file()
    assert not (run / "gated.int8.onnx").exists()
    assert np.isfinite(PilotDriver(out).predict(np.zeros((120, 160, 3), np.uint8)).steering)


def test_train_pilot_dagger_flag_runs_rounds_with_the_default_trainer(drive_ds, capsys):
    """`train pilot --dagger 1`: behaviour cloning, one DAgger round with the real trainer
    and exporter, each iteration evaluated in closed loop."""
    out = drive_ds / "dagger"
    args = ["train", "pilot", "--data", str(drive_ds / "ds"), "--epochs", "1", "--dagger", "1"]
    assert main([*args, "--out", str(out)]) == 0
    s = json.loads((out / "dagger.json").read_text())
    assert [row["iteration"] for row in s["iterations"]] == [0, 1]
    assert s["iterations"][1]["frames_added"] > 0
    assert (out / "dagger.md").is_file() and (out / "dagger.png").is_file()
    assert main([*args, "--resume", "--out", str(drive_ds / "dagger2")]) == 1
    assert "do not go together" in capsys.readouterr().err
