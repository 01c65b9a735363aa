"""Fuzz: a bag's metadata.yaml and MCAP bytes (issue 13, part 6).

A small real bag is recorded once with BagRecorder; each example copies it and flips,
truncates, inserts or deletes bytes of its .mcap, or replaces its metadata.yaml with a
mutated one. ``bag_info``, ``read_bag`` and ``recover`` must succeed or raise BagError /
ConfigError, within the per-input budget. Explicit regressions of the fixed cases (one flipped
byte costs one chunk, a damaged chunk length resynchronizes, garbage is scanned in bounded
time, linked metadata is never read) are in tests/datasets/test_robust_bag.py.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from edgedrive.data.bag import BagRecorder, bag_info, read_bag, recover
from edgedrive.types import Image, Twist
from fuzz_strategies import (
    bounded,
    fuzz_settings,
    mutated,
    mutated_tree,
    yaml_texts,
)


@pytest.fixture(scope="module")
def base_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("fuzzbag") / "bag"
    with BagRecorder(bag, chunk_seconds=0.1) as rec:
        for k in range(12):
            t = k / 30
            img = np.random.default_rng(k).integers(0, 256, (12, 16, 3), dtype=np.uint8)
            rec.write_image(t, Image(t, img))
            rec.write_twist(t, Twist(0.1, 0.01 * k))
    return bag


def exercise(bag: Path, work: Path) -> None:
    bounded(lambda: bag_info(bag))
    bounded(lambda: sum(1 for _ in read_bag(bag)))
    bounded(lambda: recover(bag, work / "recovered"))


@fuzz_settings(40)
@given(data=st.data())
def test_fuzzed_mcap_bytes(base_bag: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        bag = work / "bag"
        shutil.copytree(base_bag, bag)
        mcap = next(bag.glob("*.mcap"))
        mcap.write_bytes(data.draw(mutated(mcap.read_bytes(), max_ops=3)))
        exercise(bag, work)


@fuzz_settings(40)
@given(data=st.data())
def test_fuzzed_metadata_yaml(base_bag: Path, data: st.DataObject) -> None:
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        bag = work / "bag"
        shutil.copytree(base_bag, bag)
        meta = bag / "metadata.yaml"
        act = data.draw(st.integers(0, 2))
        if act == 0:
            text = yaml.safe_dump(data.draw(mutated_tree(yaml.safe_load(meta.read_text()))))
        elif act == 1:
            text = data.draw(mutated(meta.read_bytes())).decode("utf-8", "replace")
        else:
            text = data.draw(yaml_texts())
        meta.write_text(text, "utf-8", "surrogatepass")
        exercise(bag, work)
