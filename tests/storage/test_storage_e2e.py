"""The CLI on s3:// URLs against a moto server on 127.0.0.1: a bag recorded to the bucket, a
dataset built from it into the bucket, `train line` reading it from there and writing its
model back; no credential in anything the run wrote."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")
torch = pytest.importorskip("torch")

from edgedrive.cli import main  # noqa: E402
from edgedrive.storage import input_file, input_folder, read_commits, remote  # noqa: E402
from storage_servers import TEST_KEY_ID, TEST_SECRET, moto_bucket  # noqa: E402


@pytest.fixture
def bucket(monkeypatch, tmp_path):
    with moto_bucket(monkeypatch, tmp_path, "fleet") as (srv, url):
        yield url


def test_record_build_train_through_the_bucket(bucket, tmp_path, capsys) -> None:
    bag_url = f"{bucket}/bags/oval1"
    assert main(["record", "--world", "oval", "--duration", "3", "--out", bag_url]) == 0
    # The bag is in the bucket, whole, and readable after a round trip.
    local_bag = input_folder(bag_url)
    assert (local_bag / "metadata.yaml").is_file() and local_bag.name == "oval1"
    from edgedrive.data.bag import bag_info

    info = bag_info(local_bag)
    assert not info["damaged"] and info["messages"] > 100

    ds_url = f"{bucket}/datasets/line"
    # A pattern, as no shell expands it for a bucket.
    bags = f"{bucket}/bags/oval*"
    assert main(["dataset", "build", bags, "--out", ds_url, "--val-fraction", "0.3"]) == 0
    assert len(read_commits(ds_url)) == 1

    run_url = f"{bucket}/runs/line1"
    argv = ["train", "line", "--data", ds_url, "--out", run_url, "--epochs", "1"]
    assert main([*argv, "--batch-size", "8"]) == 0
    loc = remote(run_url)
    names = {n.rsplit("/", 1)[-1] for n in loc.fs.ls(loc.path, detail=False)}
    assert {"model.pt", "metrics.json", "config.yaml", "loss.png"} <= names
    model = input_file(f"{run_url}/model.pt")
    ckpt = torch.load(model, map_location="cpu", weights_only=True)
    assert ckpt["format"] == "edgedrive-line-checkpoint" and ckpt["state_dict"]

    # Credentials are never written into what a run stores, nor printed.
    out = capsys.readouterr()
    for name in ("config.yaml", "metrics.json", ".edgedrive-upload.json"):
        text = loc.fs.cat_file(loc.child(name).path).decode()
        assert TEST_SECRET not in text and TEST_KEY_ID not in text, name
    assert TEST_SECRET not in out.out + out.err and TEST_KEY_ID not in out.out + out.err
    # Nothing staged is left behind on this machine.
    staging = Path(tmp_path / "cache" / "staging")
    assert not staging.exists() or not any(staging.iterdir())


def test_build_into_a_missing_bucket_fails_before_the_work(bucket, tmp_path, capsys) -> None:
    code = main(["dataset", "build", str(tmp_path / "nobag"), "--out", "s3://no-such/ds"])
    err = capsys.readouterr().err
    assert code == 1 and "bucket 'no-such' does not exist" in err
