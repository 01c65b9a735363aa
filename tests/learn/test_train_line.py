"""train_line's loss and model-architecture options, on tiny synthetic data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from edgedrive.learn import models  # noqa: E402
from edgedrive.learn.configs import TrainLineConfig  # noqa: E402
from edgedrive.learn.line import train as train_line  # noqa: E402
from edgedrive.runconfig import build_config  # noqa: E402

pytestmark = pytest.mark.train
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_line.write_synthetic_line_dataset(
        tmp_path_factory.mktemp("data"), n=24, seed=2, val_fraction=0.3
    )


def test_losses_are_the_documented_ones() -> None:
    assert set(train_line.LOSSES) == {"mse", "l1", "smooth_l1"}
    a, b = torch.zeros(1, 2), torch.tensor([[0.5, 0.0]])
    assert float(train_line.LOSSES["mse"]()(a, b)) == pytest.approx(0.125)
    assert float(train_line.LOSSES["l1"]()(a, b)) == pytest.approx(0.25)
    # Linear beyond beta = 0.01: 0.5 * (|d| - beta / 2) averaged over the two coordinates.
    assert float(train_line.LOSSES["smooth_l1"]()(a, b)) == pytest.approx(0.5 * (0.5 - 0.005))


@pytest.mark.parametrize("loss", ["smooth_l1", "mse"])
def test_training_with_a_loss_records_it_and_keeps_mse_for_validation(
    data_dir: Path, tmp_path: Path, loss: str
) -> None:
    cfg = TrainLineConfig(epochs=2, batch_size=8, loss=loss)
    m = train_line.train_line(data_dir, tmp_path, cfg, progress=False)
    assert m["loss"] == loss and m["arch"]["head"] == "heatmap"
    on_disk = json.loads(Path(m["metrics_path"]).read_text())
    assert on_disk["loss"] == loss
    net, spec, _ = models.load_checkpoint(m["checkpoint"])
    ds = train_line.LineTorchDataset(
        [s for s in train_line.read_line_samples(data_dir) if s.split == "val"], spec
    )
    pred = train_line.predict(
        net, torch.utils.data.DataLoader(ds, batch_size=8), torch.device("cpu")
    )
    # val_loss is the MSE whatever the training loss (the best checkpoint is by val P95).
    val_mse = float(np.mean((pred - ds.targets.numpy()) ** 2))
    assert val_mse == pytest.approx(m["best"]["val_loss"], rel=1e-4)


def test_unknown_loss_is_an_error_that_lists_the_choices(data_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="loss: expected one of mse, l1, smooth_l1"):
        build_config(TrainLineConfig, None, {"loss": "huber"})


def test_arch_option_trains_and_reloads_the_flat_head(data_dir: Path, tmp_path: Path) -> None:
    cfg = TrainLineConfig(epochs=1, batch_size=8, model_options={"head": "flat"})
    m = train_line.train_line(data_dir, tmp_path, cfg, progress=False)
    assert m["arch"] == {"head": "flat", "channels": [24, 32, 48, 64, 64]}
    net, _, ckpt = models.load_checkpoint(m["checkpoint"])
    assert isinstance(net, models.FlatLineCNN) and ckpt["arch"]["head"] == "flat"


def test_no_val_split_says_what_to_do(tmp_path: Path) -> None:
    from edgedrive.data.dataset import DatasetWriter

    with DatasetWriter(tmp_path / "ds", "line", val_fraction=0.0) as w:
        for i in range(2):
            w.add(np.zeros((224, 960, 3), np.uint8), {"x": 480, "y": 112}, "only", sample_id=f"{i}")
    with pytest.raises(ValueError, match=r"no val split .*Record a second session") as err:
        train_line.train_line(tmp_path / "ds", tmp_path / "run", TrainLineConfig(epochs=1))
    assert "--val-session" in str(err.value) and "edgedrive dataset build" in str(err.value)


def test_the_best_epoch_is_chosen_on_the_reported_p95_not_on_mse() -> None:
    # The case: epoch 2 has the lower MSE but the far worse P95.
    e1 = {"epoch": 1, "val_loss": 0.010, "val_px_p95": 10.9, "val_px_mean": 3.0}
    e2 = {"epoch": 2, "val_loss": 0.008, "val_px_p95": 22.3, "val_px_mean": 2.9}
    assert train_line.is_better(e1, None)
    assert not train_line.is_better(e2, e1)
    assert train_line.is_better(e1, e2)
    tie = {**e1, "epoch": 3, "val_px_mean": 2.5}
    assert train_line.is_better(tie, e1)  # equal P95: the lower mean wins


def test_metrics_say_what_the_best_epoch_is_chosen_on(data_dir: Path, tmp_path: Path) -> None:
    cfg = TrainLineConfig(epochs=3, batch_size=8)
    m = train_line.train_line(data_dir, tmp_path, cfg, progress=False)
    assert m["best_on"] == "val_px_p95"
    best_p95 = min(e["val_px_p95"] for e in m["epochs"])
    assert m["best"]["val_px_p95"] == best_p95


def test_a_lying_image_size_stops_training_before_it_starts(tmp_path: Path) -> None:
    """An index stating another size than the images' headers would misplace every label."""
    from edgedrive.data.dataset import SAMPLES_FILE, DatasetWriter, ImageFileError

    img = np.full((224, 960, 3), 90, np.uint8)
    with DatasetWriter(tmp_path / "ds", "line") as w:
        w.add(img, {"x": 400, "y": 112}, "s")
    path = tmp_path / "ds" / SAMPLES_FILE
    rec = json.loads(path.read_text())
    rec["width"], rec["height"] = 480, 112
    path.write_text(json.dumps(rec) + "\n")
    with pytest.raises(ImageFileError, match="wrong_size"):
        train_line.read_line_samples(tmp_path / "ds")


def test_a_run_saves_its_config_and_the_saved_file_repeats_it(
    data_dir: Path, tmp_path: Path
) -> None:
    cfg = TrainLineConfig(epochs=1, batch_size=8, lr_schedule="constant", loss="mse")
    train_line.train_line(data_dir, tmp_path, cfg, progress=False)
    assert build_config(TrainLineConfig, tmp_path / "config.yaml") == cfg


def test_the_config_defaults_are_the_cli_defaults() -> None:
    cfg = TrainLineConfig()
    assert (cfg.model, cfg.epochs, cfg.batch_size, cfg.lr) == ("fast", 15, 24, 1e-3)
    assert (cfg.lr_schedule, cfg.augment, cfg.loss, cfg.hflip) == (
        "cosine",
        "wide",
        "smooth_l1",
        False,
    )
