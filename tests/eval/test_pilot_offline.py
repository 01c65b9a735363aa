"""``eval pilot --data``: offline scores of a pilot ONNX on recorded drives, and ``train pilot``
with several weighted ``--data`` (each source's val error apart)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from edgedrive.cli.pilot import data_with_weight
from edgedrive.config import ConfigError
from edgedrive.data.dataset import DatasetWriter
from edgedrive.errors import UserError
from edgedrive.eval.pilot_offline import score_offline, verdict_values
from edgedrive.learn.pilot.config import TrainPilotConfig
from edgedrive.runconfig import build_config

C_STEER, C_THR = 0.25, 0.4


class _Constant(torch.nn.Module):
    """Always (C_STEER, C_THR), whatever the frame (0 x the input keeps the batch axis)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = x.mean(dim=(1, 2, 3)).unsqueeze(1) * 0.0
        return torch.cat([z + C_STEER, z + C_THR], dim=1)


def _constant_pilot(path):
    from edgedrive.learn.pilot.export import export_pilot_onnx
    from edgedrive.perception.pilot import PilotSpec

    spec = PilotSpec(
        camera_width=160, camera_height=120, camera="custom", crop_top=0, crop_bottom=120,
        input_width=32, input_height=24, outputs=("steering", "throttle"), color="rgb",
        mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), throttle_min=-1.0, throttle_max=1.0,
        arch="fast", created_at="2026-01-01T00:00:00Z",
    )  # fmt: skip
    return export_pilot_onnx(_Constant(), spec, path)


def _drive(path, labels: dict[str, list[float]], splits: dict[str, str]):
    rng = np.random.default_rng(0)
    with DatasetWriter(path, "drive", split_overrides=splits, overwrite=True) as w:
        for session, steer in labels.items():
            for i, s in enumerate(steer):
                img = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
                w.add(img, {"steering": s, "throttle": 0.3}, session=session,
                      sample_id=f"{session}-{i:03d}")  # fmt: skip
    return path


def test_offline_scores_against_the_constant_and_the_worst_stretch(tmp_path):
    model = _constant_pilot(tmp_path / "c.onnx")
    # val session v: straight, then a hard right (frames 10..17), straight again.
    v = [0.0] * 10 + [-1.0] * 8 + [0.0] * 12
    train = [0.5] * 10 + [-0.5] * 10  # mean 0.0: the constant baseline
    ds = _drive(tmp_path / "ds", {"t": train, "v": v}, {"t": "train", "v": "val"})
    rep = score_offline([model], ds, tmp_path / "out", window=5, worst=2)
    o = rep["models"][0]["overall"]
    lab = np.array(v)
    assert o["frames"] == len(v)
    assert o["steering_mae"] == pytest.approx(np.abs(lab - C_STEER).mean(), abs=1e-6)
    assert o["throttle_mae"] == pytest.approx(abs(0.3 - C_THR), abs=1e-6)
    assert rep["constant"]["steering"] == pytest.approx(0.0)
    assert "train split" in rep["constant"]["from"]
    assert o["constant_steering_mae"] == pytest.approx(np.abs(lab).mean())
    assert o["steering_mae_ratio"] == pytest.approx(o["steering_mae"] / o["constant_steering_mae"])
    assert o["steering_sign_agreement"] == 0.0  # it steers left where the label turns right
    assert set(rep["models"][0]["per_session"]) == {"v"}
    worst = rep["models"][0]["worst"]
    assert [w["session"] for w in worst] == ["v", "v"]
    assert 10 <= worst[0]["first"] <= 13  # a window inside the hard right
    assert abs(worst[0]["first"] - worst[1]["first"]) >= 5  # never overlapping
    assert worst[0]["steering_mae"] == pytest.approx(1.0 + C_STEER)
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["models"][0]["overall"]["frames"] == len(v)
    rows = (tmp_path / "out" / "predictions_c.csv").read_text().splitlines()
    assert len(rows) == 1 + len(v)
    values = verdict_values(rep)
    assert values["steering_mae"] == pytest.approx(o["steering_mae"])


def test_offline_refusals(tmp_path):
    model = _constant_pilot(tmp_path / "c.onnx")
    ds = _drive(tmp_path / "ds", {"t": [0.1, 0.2]}, {"t": "train"})
    with pytest.raises(UserError, match="no frames in split 'val'"):
        score_offline([model], ds, tmp_path / "out")
    rep = score_offline([model], ds, tmp_path / "out", split="all")
    assert "scored frames themselves" in rep["constant"]["from"]
    with pytest.raises(UserError, match="--split"):
        score_offline([model], ds, tmp_path / "out", split="everything")


def test_eval_pilot_data_cli_verdict(tmp_path, capsys):
    from edgedrive.cli import main

    model = _constant_pilot(tmp_path / "c.onnx")
    ds = _drive(tmp_path / "ds", {"t": [0.0] * 4, "v": [0.0] * 6}, {"t": "train", "v": "val"})
    args = ["eval", "pilot", "--model", str(model), "--data", str(ds), "--out",
            str(tmp_path / "o")]  # fmt: skip
    assert main([*args, "--require", "steering_mae=0.3"]) == 0  # MAE 0.25
    assert "verdict: PASS" in capsys.readouterr().out
    assert main([*args, "--require", "steering_mae=0.2"]) == 1
    assert "verdict: FAIL" in capsys.readouterr().out
    assert main([*args, "--require", "laps=1"]) != 0  # a closed-loop metric
    assert "not a metric of eval pilot --data" in capsys.readouterr().err


def test_data_weight_parsing(tmp_path):
    assert data_with_weight("runs/real:3") == ("runs/real", 3.0)
    assert data_with_weight("runs/real") == ("runs/real", None)
    assert data_with_weight("s3://bucket/ds") == ("s3://bucket/ds", None)
    assert data_with_weight("s3://bucket/ds:0.5") == ("s3://bucket/ds", 0.5)
    odd = tmp_path / "ds:2"
    odd.mkdir()
    assert data_with_weight(str(odd)) == (str(odd), None)  # an existing path stays a path
    with pytest.raises(UserError, match="weight"):
        data_with_weight("runs/real:0")
    with pytest.raises(ConfigError, match="one weight per dataset"):
        build_config(TrainPilotConfig, None, {"data": ["a", "b"], "data_weights": [1.0]})
    with pytest.raises(ConfigError, match="data_weights"):
        build_config(TrainPilotConfig, None, {"data": ["a"], "data_weights": [-1.0]})


def test_weighted_sources_draw_and_report_apart(tmp_path):
    from edgedrive.learn.pilot.train import train_pilot

    rare = _drive(tmp_path / "real", {"r": [0.5] * 4, "rv": [0.5] * 3}, {"r": "train",
                                                                          "rv": "val"})  # fmt: skip
    sim = _drive(tmp_path / "sim", {"s": [-0.5] * 40, "sv": [-0.5] * 5}, {"s": "train",
                                                                           "sv": "val"})  # fmt: skip
    cfg = TrainPilotConfig(data=[str(rare), str(sim)], data_weights=[10.0, 1.0], arch="fast",
                           epochs=1, batch_size=8, input_size=(32, 16))  # fmt: skip
    m = train_pilot(cfg, tmp_path / "run", progress=False)
    assert m["n_train_by_source"] == {"real": 4, "sim": 40}
    by = m["best"]["val_by_source"]
    assert by["real"]["frames"] == 3 and by["sim"]["frames"] == 5
    assert m["data_weights"] == [10.0, 1.0]


def test_epoch_order_draws_by_weight():
    from edgedrive.learn.pilot.train import epoch_order

    gen = torch.Generator().manual_seed(0)
    assert sorted(epoch_order(44, None, gen).tolist()) == list(range(44))  # once each
    # Weight 10 on 4 frames against 1 on 40: half the draws are those 4 frames.
    p = torch.tensor([10.0] * 4 + [1.0] * 40, dtype=torch.float64)
    draws = torch.cat([epoch_order(44, p, gen) for _ in range(100)])
    assert len(draws) == 4400
    assert 0.45 < float((draws < 4).double().mean()) < 0.55
