"""Pilot training's pieces: config errors, the per-session split, early stopping, the
categorical head (the augmentation is in test_pilot_augment.py)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from edgedrive.config import ConfigError
from edgedrive.data.dataset import DatasetWriter
from edgedrive.errors import UserError
from edgedrive.learn.pilot.config import PILOT_ARCHS, TrainPilotConfig
from edgedrive.learn.pilot.data import read_drive_data
from edgedrive.learn.pilot.models import ARCHS, arch_info, build_pilot, steering_bin
from edgedrive.learn.pilot.train import EarlyStopping
from edgedrive.runconfig import build_config


def _drive_ds(path, sessions: dict[str, str], n: int = 3, size=(160, 120)):
    rng = np.random.default_rng(0)
    with DatasetWriter(path, "drive", split_overrides=sessions, overwrite=True) as w:
        for s in sessions:
            for i in range(n):
                img = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
                w.add(img, {"steering": 0.1 * i, "throttle": 0.3}, session=s,
                      sample_id=f"{s}-{i}")  # fmt: skip
    return path


def test_config_unknown_key_and_bad_arch(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("arch: fast\nepochz: 3\n")
    with pytest.raises(ConfigError, match="epochz"):
        build_config(TrainPilotConfig, f)
    with pytest.raises(ConfigError, match="fast, donkey, donkey_categorical, pilotnet, resnet18"):
        build_config(TrainPilotConfig, None, {"arch": "resnet"})
    with pytest.raises(ConfigError, match="steering,throttle"):
        build_config(TrainPilotConfig, None, {"outputs": "throttle"})
    cfg = build_config(TrainPilotConfig, None, {"outputs": "steering"})
    assert cfg.outputs == ("steering",)
    assert tuple(ARCHS) == PILOT_ARCHS


def test_old_arch_name_seed_reads_as_resnet18(tmp_path):
    """Configs, flags and checkpoints written before the rename say ``arch: seed``."""
    from edgedrive.cli import build_parser
    from edgedrive.cli.common import config_from_args

    f = tmp_path / "old.yaml"
    f.write_text("arch: seed\nepochs: 2\n")
    assert build_config(TrainPilotConfig, f).arch == "resnet18"
    assert TrainPilotConfig(arch="seed") == TrainPilotConfig(arch="resnet18")
    assert "seed" not in PILOT_ARCHS and "seed" not in ARCHS
    # The command line's --arch takes the old name and gives the new one.
    for given in ("seed", "resnet18"):
        a = build_parser().parse_args(["train", "pilot", "--out", "r", "--arch", given])
        assert config_from_args(TrainPilotConfig, a).arch == "resnet18"
    # A checkpoint's arch goes through arch_info (load_pilot_checkpoint builds with it).
    assert arch_info("seed") is arch_info("resnet18") is ARCHS["resnet18"]


def test_split_is_the_datasets_per_session_split(tmp_path):
    ds = _drive_ds(tmp_path / "a", {"s1": "train", "s2": "train", "s3": "val"})
    ds2 = _drive_ds(tmp_path / "b", {"s1": "val"})  # same session name, another dataset
    data = read_drive_data([ds, ds2])
    by_session: dict[str, set[str]] = {}
    for s in data.samples:
        by_session.setdefault(s.session, set()).add(s.split)
    assert all(len(v) == 1 for v in by_session.values())  # no session on both sides
    assert data.summary()["train"] == {"frames": 6, "sessions": 2}
    assert data.summary()["val"] == {"frames": 6, "sessions": 2}  # a/s3 and b/s1 kept apart
    assert data.frame_size == (160, 120)


def test_drive_data_refusals(tmp_path):
    with pytest.raises(UserError, match="no drive dataset"):
        read_drive_data([])
    a = _drive_ds(tmp_path / "a", {"s1": "train"})
    b = _drive_ds(tmp_path / "b", {"s1": "train"}, size=(200, 120))
    with pytest.raises(UserError, match="aspect ratio"):
        read_drive_data([a, b])
    with DatasetWriter(tmp_path / "tw", "drive", overwrite=True) as w:
        w.add(np.zeros((120, 160, 3), np.uint8), {"linear_x": 0.1, "angular_z": 0.0},
              session="s")  # fmt: skip
    with pytest.raises(UserError, match="no steering/throttle label"):
        read_drive_data([tmp_path / "tw"])


def test_early_stopping():
    es = EarlyStopping(patience=2, min_delta=0.01)
    assert es.step(1.0) and not es.should_stop
    assert not es.step(0.995)  # within min_delta: not an improvement
    assert not es.should_stop
    assert not es.step(0.999)
    assert es.should_stop
    never = EarlyStopping(patience=0, min_delta=0.0)
    for v in (1.0, 2.0, 3.0):
        never.step(v)
    assert not never.should_stop


def test_categorical_head_exports_the_expected_bin():
    torch.manual_seed(0)
    m = build_pilot("donkey_categorical", (160, 120), 2, bins=15).eval()
    x = torch.zeros(2, 3, 120, 160)
    out = m(x)
    assert out.shape == (2, 2) and torch.all(out[:, 0].abs() <= 1)
    assert steering_bin(torch.tensor([-1.0, 0.0, 1.0, 0.07]), 15).tolist() == [0, 7, 14, 7]


@pytest.mark.parametrize("arch", ["donkey", "donkey_categorical", "pilotnet"])
def test_unnormalised_pilots_tell_frames_apart_at_init(arch):
    """Without batch norm, PyTorch's default init gave every frame nearly the same output
    (std across frames 5e-4 and 7e-5), and donkey_categorical never left the bins' prior on a
    real tub: He init keeps the signal through the ReLUs."""
    torch.manual_seed(0)
    w, h = ARCHS[arch].input_size
    m = build_pilot(arch, (w, h), 2).eval()
    x = torch.randn(32, 3, h, w)
    with torch.no_grad():
        out = m.logits(x)[0] if arch == "donkey_categorical" else m(x)
    assert float(out.std(0).mean()) > 0.05


@pytest.mark.parametrize("arch", ["fast", "donkey", "pilotnet"])
def test_archs_take_their_inputs(arch):
    w, h = ARCHS[arch].input_size
    out = build_pilot(arch, (w, h), 1).eval()(torch.zeros(1, 3, h, w))
    assert out.shape == (1, 1)


def test_a_global_batch_smaller_than_the_process_count_is_refused(tmp_path):
    """Under torchrun --batch-size is split over the processes: fewer frames than processes
    would leave a rank with nothing to train at every step."""
    from edgedrive.learn.distributed import DistContext
    from edgedrive.learn.pilot.train import _train_pilot

    ctx = DistContext(
        rank=0, world_size=4, local_rank=0, device=torch.device("cpu"), backend="gloo"
    )
    cfg = TrainPilotConfig(data=[str(tmp_path / "ds")], batch_size=3)
    with pytest.raises(UserError, match="batch_size 3 is the global batch, split over 4"):
        _train_pilot(cfg, tmp_path / "run", ctx, resume=False, progress=False)
