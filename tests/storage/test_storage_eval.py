"""`eval line` with its model in an s3:// bucket and its report written back there, against a
moto server on 127.0.0.1 (the client library unmocked)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from onnx import TensorProto, helper  # noqa: E402

from edgedrive import contract  # noqa: E402
from edgedrive.cli import main  # noqa: E402
from edgedrive.storage import remote  # noqa: E402
from edgedrive.storage.transfer import upload_tree  # noqa: E402
from storage_servers import moto_bucket  # noqa: E402


@pytest.fixture
def bucket(monkeypatch, tmp_path):
    with moto_bucket(monkeypatch, tmp_path, "models") as (srv, url):
        yield url


def straight_model(path: Path) -> Path:
    """A 160x64 line model whose point is always the crop's centre (it ignores the image)."""
    import onnx

    const = helper.make_tensor("c", TensorProto.FLOAT, [1, 2], [0.0, 0.0])
    zero = helper.make_tensor("z", TensorProto.FLOAT, [], [0.0])
    nodes = [
        helper.make_node("ReduceSum", [contract.ONNX_INPUT_NAME], ["s"], keepdims=0),
        helper.make_node("Mul", ["s", "z"], ["s0"]),
        helper.make_node("Add", ["c", "s0"], [contract.ONNX_OUTPUT_NAME]),
    ]
    inp = helper.make_tensor_value_info(
        contract.ONNX_INPUT_NAME, TensorProto.FLOAT, [1, 3, 64, 160]
    )
    out = helper.make_tensor_value_info(contract.ONNX_OUTPUT_NAME, TensorProto.FLOAT, [1, 2])
    graph = helper.make_graph(nodes, "straight", [inp], [out], initializer=[const, zero])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)], ir_version=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, path)
    return path


def test_eval_line_reads_its_model_from_the_bucket_and_writes_the_report_there(
    bucket, tmp_path
) -> None:
    straight_model(tmp_path / "up" / "straight.onnx")
    upload_tree(tmp_path / "up", f"{bucket}/line1")
    out_url = f"{bucket}/evals/e1"
    argv = ["eval", "line", "--world", "oval", "--model", f"{bucket}/line1/straight.onnx",
            "--laps", "1", "--jobs", "1", "--out", out_url]  # fmt: skip
    assert main(argv) == 0
    loc = remote(out_url)
    names = {n.rsplit("/", 1)[-1] for n in loc.fs.ls(loc.path, detail=False)}
    assert {"results.json", "trajectories.png"} <= names
    assert any(n.startswith("camera_oval_straight") for n in names)
    (run,) = json.loads(loc.fs.cat_file(loc.child("results.json").path))["runs"]
    # The model drives straight on an oval: the lap fails, and the report says so.
    assert run["model"] == "straight.onnx" and run["laps_attempted"] == 1
    assert run["laps_completed"] == 0 and run["off_track_events"] + run["stop_events"] == 1
    # Nothing was left behind on this machine but the cache.
    assert not list((tmp_path / "cache").glob("staging/*"))

    # A model URL that is not in the bucket is a clear error, and no report is written.
    missing = ["eval", "line", "--world", "oval", "--model", f"{bucket}/line1/nope.onnx",
               "--laps", "1", "--out", f"{bucket}/evals/e2"]  # fmt: skip
    assert main(missing) == 1
    assert not loc.fs.exists(remote(f"{bucket}/evals/e2").path)


def test_dataset_build_in_tasks_commits_one_shard_per_bag(bucket, tmp_path) -> None:
    # --jobs 2: one task per bag, each uploading a staged shard; committed after both succeed.
    from edgedrive.data.dataset import Dataset
    from edgedrive.storage import read_commits
    from edgedrive.storage.paths import input_dataset

    bags = tmp_path / "bags"
    argv = ["record", "--world", "oval", "--duration", "1", "--episodes", "2", "--jobs", "1"]
    assert main([*argv, "--out", str(bags)]) == 0
    names = sorted(str(p) for p in bags.iterdir())
    assert main(["dataset", "build", *names, "--out", str(tmp_path / "serial")]) == 0
    url = f"{bucket}/datasets/two"
    assert main(["dataset", "build", *names, "--jobs", "2", "--out", url]) == 0
    assert len(read_commits(url)) == 2
    loc = remote(url)
    assert [n for n in loc.fs.ls(loc.path, detail=False) if "_staging-" in n] == []

    def content(ds: Dataset) -> list:
        return sorted(
            (s.id, json.dumps(s.label, sort_keys=True), s.session, s.split,
             ds.image_path(s).read_bytes())
            for s in ds
        )  # fmt: skip

    serial = Dataset.open(tmp_path / "serial")
    merged = Dataset.open(input_dataset(url))
    assert len(serial.all_samples) > 20
    assert content(merged) == content(serial)
