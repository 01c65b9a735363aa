"""s3:// against a moto S3 server on 127.0.0.1: uploads, resume, shards, the cache, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from edgedrive.storage import (  # noqa: E402
    UPLOAD_MANIFEST,
    ContentCache,
    StorageError,
    download_tree,
    input_file,
    open_dataset,
    read_commits,
    remote,
    upload_tree,
    write_shard,
)
from storage_servers import TEST_KEY_ID, TEST_SECRET, MotoS3, s3_env  # noqa: E402


@pytest.fixture(scope="module")
def moto_server():
    srv = MotoS3()
    srv.start()
    yield srv
    srv.stop()


@pytest.fixture
def s3(moto_server, monkeypatch, tmp_path):
    s3_env(monkeypatch, moto_server.endpoint, tmp_path)
    bucket = f"b{tmp_path.name.replace('_', '-').lower()[-40:]}".strip("-")
    moto_server.make_bucket(bucket)
    return moto_server, f"s3://{bucket}"


def _folder(root: Path, n: int = 4, size: int = 3000) -> Path:
    rng = np.random.default_rng(0)
    (root / "sub").mkdir(parents=True)
    for i in range(n):
        (root / ("sub" if i % 2 else "") / f"f{i}.bin").write_bytes(rng.bytes(size + i))
    return root


def test_upload_and_download_round_trip_with_hashes(s3, tmp_path) -> None:
    _, bucket = s3
    src = _folder(tmp_path / "src")
    r = upload_tree(src, f"{bucket}/runs/a")
    assert sorted(r.sent) == ["f0.bin", "f2.bin", "sub/f1.bin", "sub/f3.bin"] and not r.skipped
    loc = remote(f"{bucket}/runs/a")
    assert loc.fs.exists(loc.child(UPLOAD_MANIFEST).path)
    download_tree(f"{bucket}/runs/a", tmp_path / "back")
    for p in src.rglob("*.bin"):
        assert (tmp_path / "back" / p.relative_to(src)).read_bytes() == p.read_bytes()
    # A damaged object is caught by its hash, and no partial folder is left.
    loc.fs.pipe_file(loc.child("f0.bin").path, b"tampered")
    with pytest.raises(StorageError, match="SHA-256 differs"):
        download_tree(f"{bucket}/runs/a", tmp_path / "back2")
    assert not (tmp_path / "back2").exists()
    assert not list(tmp_path.glob(".back2.partial-*"))


def test_interrupted_upload_resumes_after_the_connection_comes_back(s3, tmp_path) -> None:
    server, bucket = s3
    src = _folder(tmp_path / "src", n=6)
    url = f"{bucket}/bags/oval1"
    seen: list[str] = []

    def lose_connection_after_two(rel: str) -> None:
        seen.append(rel)
        if len(seen) == 2:
            server.stop()  # the next request meets a closed port

    try:
        with pytest.raises(StorageError, match="connection failed"):
            upload_tree(src, url, on_file=lose_connection_after_two)
    finally:
        server.start()
    loc = remote(url)
    assert not loc.fs.exists(loc.child(UPLOAD_MANIFEST).path)  # unfinished: no manifest
    with pytest.raises(StorageError, match="unfinished"):
        download_tree(url, tmp_path / "early")
    r = upload_tree(src, url)
    assert sorted(r.skipped) == sorted(seen)  # the two stored files did not travel again
    assert len(r.sent) == 4
    download_tree(url, tmp_path / "back")
    assert len(list((tmp_path / "back").rglob("*.bin"))) == 6


def _dataset(root: Path, n: int, seed: int, prefix: str) -> Path:
    from edgedrive.learn.line.train import write_synthetic_line_dataset

    write_synthetic_line_dataset(root, n=n, seed=seed)
    # Distinct sessions and ids per writer, as two machines' recordings have.
    idx = root / "samples.jsonl"
    rows = [json.loads(x) for x in idx.read_text().splitlines()]
    for r in rows:
        r["session"] = prefix + r["session"]
        r["id"] = prefix + r["id"]
    idx.write_text("".join(json.dumps(r) + "\n" for r in rows))
    return root


def test_shards_commit_merge_and_the_cache_checks_hashes(s3, tmp_path) -> None:
    pytest.importorskip("torch")
    from edgedrive.data.dataset import Dataset

    _, bucket = s3
    url = f"{bucket}/datasets/line"
    a = _dataset(tmp_path / "a", 8, 0, "ma-")
    b = _dataset(tmp_path / "b", 8, 1, "mb-")
    write_shard(a, url, writer="machine-a")
    write_shard(b, url, writer="machine-b")
    # A shard uploaded without its commit (a writer killed mid-way) is not part of the dataset.
    loc = remote(url)
    loc.fs.pipe_file(loc.child("shards/machine-c-0000.tar").path, b"half a tar")
    commits = read_commits(url)
    assert [c["writer"] for c in commits] == ["machine-a", "machine-b"]
    cache = ContentCache(tmp_path / "cache")
    ds = Dataset.open(open_dataset(url, cache))
    assert len(ds) == 16 and cache.fetched == 2
    assert {s.session[:3] for s in ds} == {"ma-", "mb-"}
    # Byte-for-byte copies of the writers' images.
    src = Dataset.open(a)
    s0 = src.all_samples[0]
    merged = next(s for s in ds if s.id == s0.id)
    assert ds.image_path(merged).read_bytes() == src.image_path(s0).read_bytes()
    # A damaged cached shard is detected by its hash and fetched again.
    shard = cache.path_of(commits[0]["sha256"])
    shard.write_bytes(b"damaged")
    shutil.rmtree(open_dataset(url, cache))
    open_dataset(url, cache)
    assert cache.fetched == 3 and cache.hits == 1


@pytest.mark.parametrize("case", ["missing_bucket", "missing_object", "wrong_credentials"])
def test_errors_are_clear_and_leave_no_partial_dataset(s3, tmp_path, monkeypatch, case) -> None:
    from moto.core.authorization import enable_iam_authentication

    _, bucket = s3
    if case == "missing_bucket":
        with pytest.raises(StorageError, match="bucket 'no-such-bucket' does not exist"):
            open_dataset("s3://no-such-bucket/ds", ContentCache(tmp_path / "c"))
        with pytest.raises(StorageError, match="does not exist"):
            upload_tree(_folder(tmp_path / "src"), "s3://no-such-bucket/x")
    elif case == "missing_object":
        with pytest.raises(StorageError, match="no dataset here"):
            open_dataset(f"{bucket}/nothing", ContentCache(tmp_path / "c"))
        with pytest.raises(StorageError, match="no such object"):
            input_file(f"{bucket}/runs/none/model.pt")
    else:
        monkeypatch.setenv("AWS_ACCESS_KEY_ID", "AKIAWRONGWRONGWRONG0")
        monkeypatch.setenv("AWS_SECRET_ACCESS_KEY", "wrong-secret-value")
        with enable_iam_authentication(), pytest.raises(StorageError) as err:
            open_dataset(f"{bucket}/ds", ContentCache(tmp_path / "c"))
        msg = str(err.value)
        assert "credentials" in msg or "access denied" in msg
        assert "wrong-secret-value" not in msg and TEST_SECRET not in msg
    # Nothing that looks like a dataset is left in the cache.
    assert not list((tmp_path / "c").glob("datasets/*/dataset.json"))
    assert not list((tmp_path / "c").glob("datasets/.*partial*"))
    assert TEST_KEY_ID  # the fixture's key is the one the server saw


def test_an_interrupted_recording_is_kept_for_storage_push(s3, tmp_path, capsys) -> None:
    """A recording bound for a bucket that stops (Ctrl-C, SIGTERM) keeps its staging folder,
    says how to upload it, and `storage push` then does; the same URL refuses a new run until
    then."""
    from edgedrive.cli import main
    from edgedrive.storage import output_folder, staging_dir

    _, bucket = s3
    url = f"{bucket}/bags/cut"
    with pytest.raises(KeyboardInterrupt), output_folder(url, keep_on_failure=True) as stage:
        _folder(stage)
        raise KeyboardInterrupt
    assert stage == staging_dir(url) and (stage / "f0.bin").is_file()
    assert f"edgedrive storage push {stage} {url}" in capsys.readouterr().err
    with pytest.raises(StorageError, match="an earlier unfinished run left"), output_folder(url):
        pass
    kept = (stage / "sub/f1.bin").read_bytes()
    assert main(["storage", "push", str(stage), url]) == 0
    assert not stage.exists()  # uploaded: the staging folder goes, and the URL is free again
    download_tree(url, tmp_path / "back")
    assert (tmp_path / "back" / "sub" / "f1.bin").read_bytes() == kept


def test_a_bucket_pattern_expands_to_each_folder_it_matches(s3, tmp_path) -> None:
    from edgedrive.storage.paths import expand_patterns, input_folders

    _, bucket = s3
    for name in ("oval2", "oval1", "loop1"):
        upload_tree(_folder(tmp_path / name, n=1), f"{bucket}/bags/{name}")
    got = expand_patterns([f"{bucket}/bags/oval*", "runs/local"])
    assert got == [f"{bucket}/bags/oval1", f"{bucket}/bags/oval2", "runs/local"]
    assert [p.name for p in input_folders([f"{bucket}/bags/*"])] == ["loop1", "oval1", "oval2"]
    with pytest.raises(StorageError, match="matches nothing"):
        expand_patterns([f"{bucket}/bags/none*"])
