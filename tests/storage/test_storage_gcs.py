"""gs:// against gcp-storage-emulator on 127.0.0.1 (gcsfs honours STORAGE_EMULATOR_HOST): a
folder round trip, a dataset shard read back through the cache, a missing bucket."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

# gcsfs reads this when imported: its bucket-type probe speaks gRPC, which the emulator lacks.
os.environ.setdefault("GCSFS_EXPERIMENTAL_ZB_HNS_SUPPORT", "false")
gcsfs = pytest.importorskip("gcsfs")
pytest.importorskip("gcp_storage_emulator")

from edgedrive.storage import (  # noqa: E402
    ContentCache,
    StorageError,
    download_tree,
    open_dataset,
    upload_tree,
    write_shard,
)
from storage_servers import gcs_emulator  # noqa: E402


@pytest.fixture
def gs(monkeypatch, tmp_path):
    import fsspec

    with gcs_emulator() as host:
        monkeypatch.setenv("STORAGE_EMULATOR_HOST", host)
        monkeypatch.setenv("EDGEDRIVE_CACHE", str(tmp_path / "cache"))
        # The emulator takes anonymous requests; real runs use the standard credentials.
        monkeypatch.setitem(fsspec.config.conf, "gs", {"token": "anon", "project": "test"})
        gcsfs.GCSFileSystem(token="anon", project="test", skip_instance_cache=True).mkdir("fleet")
        yield "gs://fleet"


def test_folder_round_trip_and_missing_bucket(gs, tmp_path) -> None:
    src = tmp_path / "run"
    src.mkdir()
    rng = np.random.default_rng(1)
    for name in ("model.pt", "metrics.json"):
        (src / name).write_bytes(rng.bytes(2048))
    r = upload_tree(src, f"{gs}/runs/r1")
    assert sorted(r.sent) == ["metrics.json", "model.pt"]
    download_tree(f"{gs}/runs/r1", tmp_path / "back")
    assert (tmp_path / "back" / "model.pt").read_bytes() == (src / "model.pt").read_bytes()
    with pytest.raises(StorageError, match="bucket 'nobucket' does not exist"):
        upload_tree(src, "gs://nobucket/runs/r1")


def test_dataset_shard_through_the_cache(gs, tmp_path) -> None:
    pytest.importorskip("torch")
    from edgedrive.data.dataset import Dataset
    from edgedrive.learn.line.train import write_synthetic_line_dataset

    ds = write_synthetic_line_dataset(tmp_path / "ds", n=8)
    write_shard(ds, f"{gs}/datasets/line", writer="robot1")
    cache = ContentCache(tmp_path / "c")
    back = Dataset.open(open_dataset(f"{gs}/datasets/line", cache))
    assert len(back) == 8 and cache.fetched == 1


def test_a_split_recording_uploads_its_files_as_it_goes(gs, tmp_path) -> None:
    from edgedrive.data.bag import BagRecorder, bag_info
    from edgedrive.storage import remote
    from edgedrive.storage.paths import output_recording
    from edgedrive.types import Image

    url = f"{gs}/bags/g1"
    loc = remote(url)
    seen_early: set[str] = set()
    with output_recording(url) as dest:
        rec = BagRecorder(dest.path, split_seconds=1.0, chunk_seconds=0.5, on_file=dest.on_file)
        for i in range(40):
            data = np.random.default_rng(i).integers(0, 255, (40, 60, 3), dtype=np.uint8)
            rec.write_image(i * 0.1, Image(stamp=i * 0.1, data=data))
        for _ in range(100):  # the finished files arrive while the bag is still open
            loc.fs.invalidate_cache()
            if loc.fs.exists(loc.path):
                seen_early = {n for n in loc.fs.ls(loc.path, detail=False) if "mcap" in n}
            if len(seen_early) >= 2:
                break
            time.sleep(0.1)
        rec.close()
    assert len(seen_early) >= 2
    download_tree(url, tmp_path / "back")
    assert bag_info(tmp_path / "back")["topics"]["/image_raw"]["count"] == 40
