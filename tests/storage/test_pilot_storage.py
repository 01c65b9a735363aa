"""`train pilot` and `export pilot` on s3:// URLs against a moto server on 127.0.0.1: the
dataset read from the bucket, the run written back, exported from the bucket into the bucket;
the refusals (an export into a folder that holds an upload, --dagger or --resume with URLs)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")
torch = pytest.importorskip("torch")

from edgedrive.cli import main  # noqa: E402
from edgedrive.storage import input_file, remote, write_shard  # noqa: E402
from storage_servers import TEST_KEY_ID, TEST_SECRET, moto_bucket  # noqa: E402


@pytest.fixture
def bucket(monkeypatch, tmp_path):
    with moto_bucket(monkeypatch, tmp_path, "fleet") as (srv, url):
        yield url


def _names(url: str) -> set[str]:
    loc = remote(url)
    return {n.rsplit("/", 1)[-1] for n in loc.fs.ls(loc.path, detail=False)}


def test_train_and_export_pilot_through_the_bucket(bucket, tmp_path, capsys) -> None:
    from edgedrive.learn.pilot.train import write_synthetic_drive_dataset

    ds_url = f"{bucket}/datasets/drive"
    write_shard(write_synthetic_drive_dataset(tmp_path / "drive", n=24), ds_url)
    run_url = f"{bucket}/runs/pilot1"
    argv = ["train", "pilot", "--data", ds_url, "--out", run_url, "--epochs", "1"]
    assert main([*argv, "--batch-size", "8"]) == 0
    assert {"model.pt", "last.pt", "metrics.json", "config.yaml", "loss.png"} <= _names(run_url)
    ckpt = torch.load(input_file(f"{run_url}/model.pt"), map_location="cpu", weights_only=True)
    assert ckpt["format"] == "edgedrive-pilot-checkpoint" and ckpt["state_dict"]
    # The run names the dataset by its URL, so export reads it again on any machine.
    cfg = input_file(f"{run_url}/config.yaml").read_text()
    assert ds_url in cfg and TEST_SECRET not in cfg and TEST_KEY_ID not in cfg

    # The export may not go into the run's folder: its manifest would lose the run's files.
    code = main(["export", "pilot", "--run", run_url, "--out", f"{run_url}/pilot.onnx"])
    assert code == 1 and "already holds an upload" in capsys.readouterr().err
    assert "model.pt" in _names(run_url)
    model_url = f"{bucket}/models/pilot1/pilot.onnx"
    assert main(["export", "pilot", "--run", run_url, "--out", model_url]) == 0
    assert {"pilot.onnx", "pilot.export.json", ".edgedrive-upload.json"} <= _names(
        f"{bucket}/models/pilot1"
    )
    from edgedrive.perception.pilot import PilotDriver

    driver = PilotDriver(input_file(model_url))
    assert driver.spec.arch == "fast"
    report = json.loads(input_file(f"{bucket}/models/pilot1/pilot.export.json").read_text())
    assert report["fp32"].endswith("pilot.onnx") and report["best"]["epoch"] == 1
    out = capsys.readouterr()
    assert TEST_SECRET not in out.out + out.err and TEST_KEY_ID not in out.out + out.err
    staging = Path(tmp_path / "cache" / "staging")
    assert not staging.exists() or not any(staging.iterdir())


def test_dagger_and_resume_refuse_urls(bucket, tmp_path, capsys) -> None:
    base = ["train", "pilot", "--data", str(tmp_path / "ds"), "--epochs", "1"]
    assert main([*base, "--out", f"{bucket}/runs/d", "--dagger", "1"]) == 1
    assert "--dagger takes local folders only" in capsys.readouterr().err
    assert main([*base, "--out", f"{bucket}/runs/r", "--resume"]) == 1
    assert "--resume with a URL --out" in capsys.readouterr().err
