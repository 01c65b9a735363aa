"""storage.paths.local_copy (a task's model: the local file, else fetched from its URL) and
cli.common.local_outputs (--out for the clean-up on failure, never a URL)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from edgedrive.cli.common import local_outputs
from edgedrive.storage.paths import local_copy


def test_local_outputs_names_a_local_out_only() -> None:
    assert local_outputs(argparse.Namespace(out="runs/eval")) == ["runs/eval"]
    assert local_outputs(argparse.Namespace(out="s3://fleet/runs/eval")) == []
    assert local_outputs(argparse.Namespace(out="gs://fleet/runs/eval")) == []
    assert local_outputs(argparse.Namespace(out=None)) == []


def test_local_copy_keeps_a_file_that_is_here(tmp_path) -> None:
    model = tmp_path / "line.onnx"
    model.write_bytes(b"onnx")
    # A URL that could not be reached: not asked, the file is here.
    assert local_copy(str(model), "s3://no-such-bucket/line.onnx") == str(model)
    assert local_copy(str(tmp_path / "missing.onnx"), None) == str(tmp_path / "missing.onnx")


def test_local_copy_fetches_a_missing_file_from_its_url(monkeypatch, tmp_path) -> None:
    pytest.importorskip("moto")
    from edgedrive.storage import upload_tree
    from storage_servers import moto_bucket

    with moto_bucket(monkeypatch, tmp_path, "fleet") as (_, root):
        src = tmp_path / "run"
        src.mkdir()
        (src / "line.onnx").write_bytes(b"onnx bytes")
        upload_tree(src, f"{root}/models/run")
        got = local_copy(str(tmp_path / "elsewhere" / "line.onnx"), f"{root}/models/run/line.onnx")
    assert got != str(src / "line.onnx") and Path(got).read_bytes() == b"onnx bytes"
    assert got.endswith("line.onnx")  # named as the object: readers look at the suffix
