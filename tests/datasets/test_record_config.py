"""RecordConfig: one object for the record verb, the pipelines and the tests, saved in the bag."""

from __future__ import annotations

import typing
from pathlib import Path

import pytest
import yaml

from edgedrive.cli import main
from edgedrive.data.bag import Compression, ImageFormat, bag_info
from edgedrive.data.record_config import Compression as CfgCompression
from edgedrive.data.record_config import ImageFormat as CfgImageFormat
from edgedrive.data.record_config import RecordConfig
from edgedrive.runconfig import build_config


def test_the_config_offers_the_recorders_choices() -> None:
    assert typing.get_args(CfgCompression) == typing.get_args(Compression)
    assert typing.get_args(CfgImageFormat) == typing.get_args(ImageFormat)


def test_a_bad_duration_is_refused_naming_it() -> None:
    for bad in (0.0, -1.0, 86401.0):
        with pytest.raises(ValueError, match="duration must be > 0"):
            RecordConfig(duration_s=bad)


def test_the_recording_saves_its_config_and_the_file_repeats_it(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "a"
    args = ["record", "--duration", "0.5", "--driver", "wander", "--seed", "3", "--out", str(bag)]
    assert main([*args, "--odom-topic", "/robot/odom"]) == 0
    saved = bag / "config.yaml"
    cfg = build_config(RecordConfig, saved)
    assert (cfg.duration_s, cfg.driver, cfg.seed) == (0.5, "wander", 3)
    assert cfg.topics == {"odom": "/robot/odom"}
    assert cfg.world == RecordConfig().world  # a flag not given keeps the class's default
    assert "/robot/odom" in bag_info(bag)["topics"]  # rosbag2 readers ignore the extra file
    # The saved file repeats the recording; a flag given on top wins.
    again = tmp_path / "b"
    assert main(["record", "--config", str(saved), "--seed", "4", "--out", str(again)]) == 0
    cfg2 = yaml.safe_load((again / "config.yaml").read_text())
    assert cfg2 == {**cfg.model_dump(mode="json"), "seed": 4}
    capsys.readouterr()
