"""The pilot trainer's default recipe learns on real frames (issue 30, section 4).

Reads the real DonkeyCar tub in ../shared/data/donkey-tub-carpet in place (CI has it; the
test skips, saying so, when it is absent): the first catalogs' frames in time order, the
first 75 % train, a 5 % gap, the last 20 % val, every 8th frame (549 train, 147 val). With
the old recipe (flip on, smooth L1) pilots stayed at the constant (their val error never fell
below always predicting the mean); the default must take the fast pilot below it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

TUB = Path(__file__).resolve().parents[3] / "shared" / "data" / "donkey-tub-carpet" / "data"
pytestmark = pytest.mark.skipif(
    not (TUB / "manifest.json").is_file(),
    reason="the real DonkeyCar tub ../shared/data/donkey-tub-carpet is absent",
)


def real_subset(out: Path, catalogs: int = 6, stride: int = 8) -> Path:
    """A drive dataset of the tub's first ``catalogs`` catalogs (1000 records each): records
    whose image exists, in time order, steering = -angle (Donkey's +1 is right), split 75 %
    train / 5 % gap / 20 % val by position, every ``stride``-th frame."""
    from edgedrive.data.dataset import DatasetWriter

    recs = []
    for k in range(catalogs):
        for line in (TUB / f"catalog_{k}.catalog").read_text(encoding="utf-8").splitlines():
            r = json.loads(line)
            img = TUB / "images" / r["cam/image_array"]
            if img.is_file():
                recs.append((r["_timestamp_ms"], img, r))
    recs.sort(key=lambda t: t[0])
    n = len(recs)
    parts = {"real": recs[: int(0.75 * n)], "real-tail": recs[int(0.8 * n) :]}
    splits = {"real": "train", "real-tail": "val"}
    with DatasetWriter(out, "drive", split_overrides=splits, overwrite=True) as w:
        for session, rows in parts.items():
            for stamp, img, r in rows[::stride]:
                label = {"steering": -float(r["user/angle"]), "throttle": float(r["user/throttle"])}
                w.add_file(img, label, session, {"stamp": stamp / 1000.0},
                           sample_id=f"{session}-{r['_index']}", size=(160, 120))  # fmt: skip
    return out


def test_the_default_recipe_learns_on_real_frames(tmp_path):
    from edgedrive.learn.pilot.config import TrainPilotConfig
    from edgedrive.learn.pilot.train import train_pilot

    ds = real_subset(tmp_path / "real")
    rows = [json.loads(x) for x in (ds / "samples.jsonl").read_text().splitlines()]
    train = np.array([r["label"]["steering"] for r in rows if r["split"] == "train"])
    val = np.array([r["label"]["steering"] for r in rows if r["split"] == "val"])
    const_mse = float(np.mean((val - train.mean()) ** 2))
    cfg = TrainPilotConfig(data=[str(ds)], outputs=("steering",), epochs=4, patience=0)
    m = train_pilot(cfg, tmp_path / "run", progress=False)
    # Measured: the default ends at 0.90 of the constant's val MSE; the old recipe (flip on,
    # smooth L1) at 1.14, never below it (its best epoch 1.14 too).
    assert m["best"]["val_mse"] < const_mse, (const_mse, [e["val_mse"] for e in m["epochs"]])


def test_the_categorical_pilot_learns_more_than_the_bins_prior(tmp_path):
    """donkey_categorical, started from PyTorch's default init, sat at the bins' prior on this
    tub for 20 epochs (docs/pilot.md, "Why donkey_categorical learned only the prior")."""
    from edgedrive.learn.pilot.config import TrainPilotConfig
    from edgedrive.learn.pilot.train import train_pilot

    ds = real_subset(tmp_path / "real", stride=4)  # 1098 train, 293 val frames
    rows = [json.loads(x) for x in (ds / "samples.jsonl").read_text().splitlines()]
    train = np.array([r["label"]["steering"] for r in rows if r["split"] == "train"])
    val = np.array([r["label"]["steering"] for r in rows if r["split"] == "val"])
    const_mse = float(np.mean((val - train.mean()) ** 2))
    cfg = TrainPilotConfig(
        data=[str(ds)], arch="donkey_categorical", outputs=("steering",), epochs=6, patience=0
    )
    m = train_pilot(cfg, tmp_path / "run", progress=False)
    # Measured (AMD EPYC Zen 4): He init ends at 0.91 of the constant's val MSE, falling every
    # epoch; the old init at 0.998-1.0 over all six epochs, the prior's.
    assert m["best"]["val_mse"] < 0.95 * const_mse, (
        const_mse, [e["val_mse"] for e in m["epochs"]],
    )  # fmt: skip
