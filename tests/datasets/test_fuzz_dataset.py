"""Fuzz: dataset.json, samples.jsonl and the images of an edgedrive dataset (issue 13, part 6).

A small real dataset is copied per example and its header, index lines or images replaced by
generated ones (structural mutations, byte mutations, hostile image paths, random bytes named
.jpg/.png, links to a sentinel file outside the root). ``Dataset.open``, ``load_image``,
``validate`` and ``export_xy`` must each accept, raise a project error, or count a problem;
never another exception, never touch the sentinel, each within the per-input budget.

Explicit regressions of the fixed cases live in tests/datasets/test_safety_paths.py (links, ``..``,
absolute paths), tests/datasets/test_safety_inputs.py (lying headers, 900-megapixel PNG, deep JSON
nesting) and tests/datasets/test_validate.py; they are not repeated here.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import fuzz_strategies as fz
from edgedrive.contract import CROP_HEIGHT, CROP_WIDTH
from edgedrive.data.dataset import Dataset, DatasetWriter
from edgedrive.data.exporters import export_xy
from edgedrive.data.inspect import validate
from fuzz_strategies import (
    assert_sentinel_safe,
    bounded,
    fuzz_settings,
    hostile_paths,
    json_values,
    make_sentinel,
    mutated,
    mutated_tree,
    watch_sentinel,
)


@pytest.fixture(scope="module")
def base_ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fuzzds") / "ds"
    img = np.full((CROP_HEIGHT, CROP_WIDTH, 3), 120, np.uint8)
    with DatasetWriter(root, "line") as w:
        for i in range(2):
            w.add(img, {"x": 100.0 + i, "y": 112.0}, f"s{i}")
    return root


def image_bytes() -> st.SearchStrategy[bytes]:
    jpg = fz.jpeg_bytes(CROP_WIDTH, CROP_HEIGHT)
    png = fz.png_bytes(32, 16)
    return st.one_of(
        st.binary(max_size=300),
        mutated(jpg),
        mutated(png),
        st.just(jpg[: len(jpg) // 2]),
        st.just(png[:40]),
    )


def exercise(root: Path, work: Path) -> None:
    """Every reader of a dataset on ``root``; outputs under ``work / 'out'``."""
    with watch_sentinel():
        how, ds = bounded(lambda: Dataset.open(root))
        if how == "ok":
            for s in list(ds)[:4]:
                bounded(lambda: ds.load_image(s))  # noqa: B023
            bounded(lambda: export_xy(root, work / "out"))
        how, rep = bounded(lambda: validate(root))
        if how == "ok":
            assert rep.checked >= 0
            for p in rep.problems:
                assert p.reason and isinstance(p.reason, str)
    assert_sentinel_safe(work / "out", result=rep)


def _copy(base: Path, work: Path) -> Path:
    root = work / "ds"
    shutil.copytree(base, root, symlinks=True)
    make_sentinel(work)
    return root


@fuzz_settings(40)
@given(data=st.data())
def test_fuzzed_header(base_ds: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        root = _copy(base_ds, work)
        head = root / "dataset.json"
        if data.draw(st.booleans()):
            tree = data.draw(mutated_tree(json.loads(head.read_text())))
            head.write_text(json.dumps(tree))
        else:
            head.write_bytes(data.draw(mutated(head.read_bytes())))
        exercise(root, work)


@st.composite
def index_lines(draw: st.DrawFn, base: list[dict]) -> bytes:
    out = []
    for rec in base:
        act = draw(st.integers(0, 4))
        if act == 0:
            r = dict(rec)
            r["image"] = draw(hostile_paths)
            out.append(json.dumps(r))
        elif act == 1:
            out.append(json.dumps(draw(mutated_tree(rec))))
        elif act == 2:
            out.append(json.dumps(draw(json_values)))
        elif act == 3:
            out.append(draw(mutated(json.dumps(rec).encode())).decode("utf-8", "replace"))
        else:
            out.append(json.dumps(rec))
    if draw(st.booleans()):
        out.append(out[0] if out else "{}")  # a duplicate id
    raw = ("\n".join(out) + "\n").encode()
    if draw(st.integers(0, 5)) == 0:
        raw = draw(st.binary(max_size=200))
    return raw


@fuzz_settings(60)
@given(data=st.data())
def test_fuzzed_index(base_ds: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        root = _copy(base_ds, work)
        idx = root / "samples.jsonl"
        base = [json.loads(ln) for ln in idx.read_text().splitlines()]
        (root / "link.jpg").symlink_to(work / f"{fz.SENTINEL_MARK}_dir" / f"{fz.SENTINEL_MARK}.jpg")
        idx.write_bytes(data.draw(index_lines(base)))
        exercise(root, work)


@fuzz_settings(40)
@given(data=st.data())
def test_fuzzed_images(base_ds: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        root = _copy(base_ds, work)
        sentinel = work / f"{fz.SENTINEL_MARK}_dir" / f"{fz.SENTINEL_MARK}.jpg"
        for img in sorted((root / "images").rglob("*.jpg")):
            act = data.draw(st.integers(0, 3))
            if act == 0:
                img.unlink()
                img.symlink_to(sentinel)
            elif act == 1:
                img.unlink()
            else:
                img.write_bytes(data.draw(image_bytes()))
        # an image no line names, random bytes with an image name
        (root / "images" / "s0" / "stray.png").write_bytes(data.draw(image_bytes()))
        exercise(root, work)


@pytest.mark.parametrize("reader", ["open", "validate"])
def test_regression_an_index_line_that_is_not_utf8(base_ds: Path, tmp_path: Path, reader) -> None:
    root = _copy(base_ds, tmp_path)
    good = (root / "samples.jsonl").read_bytes()
    (root / "samples.jsonl").write_bytes(good + b"\x80\n")
    fn = (lambda: Dataset.open(root)) if reader == "open" else (lambda: validate(root))
    how, out = bounded(fn)
    assert how == "error" or not out.ok


def test_the_sentinel_watch_sees_a_followed_link(tmp_path: Path) -> None:
    """The harness itself: opening a link to the sentinel is caught."""
    link = tmp_path / "a.jpg"
    link.symlink_to(make_sentinel(tmp_path))
    with watch_sentinel():
        link.read_bytes()
    with pytest.raises(AssertionError, match="opened"):
        assert_sentinel_safe()
