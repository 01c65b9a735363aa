"""`dataset build --val-session NAME`: the named sessions are val, every other one is train.

The reported bug: `dataset build b1 b2 --task drive --val-session b2` put both bags' frames in
val, because b1, left to its name's hash, landed in val too, and train was empty.
"""

import collections
import json
import shutil

import pytest

from edgedrive.cli import main
from edgedrive.data.dataset import split_for_session

VAL_FRACTION = 0.2  # `dataset build`'s default


def _first_name(split: str) -> str:
    """A bag folder name that the session hash puts in ``split`` at the default fraction."""
    return next(
        n for n in (f"b{i}" for i in range(100)) if split_for_session(n, VAL_FRACTION) == split
    )


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Two tiny recordings: the first in a folder whose name hashes to val, the second one
    whose name hashes to train."""
    root = tmp_path_factory.mktemp("val_session")
    rec = root / "rec"
    args = ["record", "--world", "oval", "--duration", "1", "--episodes", "2", "--out", str(rec)]
    assert main(args) == 0
    recorded = sorted(p for p in rec.iterdir() if p.is_dir())
    assert len(recorded) == 2
    names = [_first_name("val"), _first_name("train")]
    out = []
    for src, name in zip(recorded, names, strict=True):
        shutil.copytree(src, root / name)
        out.append(root / name)
    return out


def _splits(ds) -> dict[str, set[str]]:
    by: dict[str, set[str]] = collections.defaultdict(set)
    for line in (ds / "samples.jsonl").read_text().splitlines():
        rec = json.loads(line)
        by[rec["session"]].add(rec["split"])
    return dict(by)


def test_val_session_puts_the_other_bags_in_train(bags, tmp_path, capsys):
    hashed_val, named_val = bags  # the first hashes to val; the user names the second
    ds = tmp_path / "ds"
    args = ["dataset", "build", *map(str, bags), "--task", "drive", "--val-session", named_val.name]
    assert main([*args, "--out", str(ds)]) == 0
    out = capsys.readouterr().out
    assert _splits(ds) == {hashed_val.name: {"train"}, named_val.name: {"val"}}
    header = json.loads((ds / "dataset.json").read_text())
    assert header["counts"]["train"] > 0 and header["counts"]["val"] > 0
    # The summary says which session the hash would have put in val.
    assert f"so {hashed_val.name} (in val by name" in out


def test_without_val_session_the_hash_still_decides(bags, tmp_path):
    """No session named: the hash places the sessions (here one each way), as before."""
    ds = tmp_path / "ds"
    assert main(["dataset", "build", *map(str, bags), "--task", "drive", "--out", str(ds)]) == 0
    assert _splits(ds) == {bags[0].name: {"val"}, bags[1].name: {"train"}}
