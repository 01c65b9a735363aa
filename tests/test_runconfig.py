"""Entry-point configs: a file, flags on top, saved and loaded back, errors that name the source."""

from __future__ import annotations

import argparse

import pytest

from edgedrive.cli.common import add_config_file, config_arg, config_from_args
from edgedrive.config import ConfigError, StrictModel
from edgedrive.runconfig import build_config, save_config


class JobConfig(StrictModel):
    epochs: int = 15
    lr: float = 1e-3
    hflip: bool = False
    loss: str = "smooth_l1"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_config_file(p, JobConfig)
    config_arg(p, JobConfig, "epochs", "--epochs", type=int, help="passes")
    config_arg(p, JobConfig, "lr", "--lr", type=float, help="rate")
    config_arg(p, JobConfig, "hflip", "--hflip", action="store_true", help="flip")
    return p


def test_defaults_come_from_the_class():
    cfg = config_from_args(JobConfig, _parser().parse_args([]))
    assert cfg == JobConfig()


def test_a_flag_given_overrides_the_file_and_an_absent_flag_does_not(tmp_path):
    f = tmp_path / "job.yaml"
    f.write_text("epochs: 3\nlr: 0.01\nloss: mse\n")
    cfg = config_from_args(JobConfig, _parser().parse_args(["--config", str(f), "--lr", "0.5"]))
    assert (cfg.epochs, cfg.lr, cfg.loss, cfg.hflip) == (3, 0.5, "mse", False)
    cfg = config_from_args(JobConfig, _parser().parse_args(["--config", str(f), "--hflip"]))
    assert cfg.hflip is True and cfg.lr == 0.01


def test_saved_config_loads_back(tmp_path):
    cfg = JobConfig(epochs=2, hflip=True)
    path = save_config(cfg, tmp_path)
    assert path.name == "config.yaml" and path.read_text().startswith("# JobConfig")
    assert build_config(JobConfig, path) == cfg


def test_unknown_key_and_wrong_type_name_the_file(tmp_path):
    f = tmp_path / "job.yaml"
    f.write_text("epochs: 3\nbatch: 4\n")
    with pytest.raises(ConfigError, match=r"job\.yaml.*batch"):
        build_config(JobConfig, f)
    f.write_text("epochs: many\n")
    with pytest.raises(ConfigError, match=r"job\.yaml.*epochs"):
        build_config(JobConfig, f)
    f.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match=r"job\.yaml: expected a mapping of JobConfig"):
        build_config(JobConfig, f)


def test_help_states_the_class_default():
    text = _parser().format_help()
    assert "(default: 15)" in text and "(default: off)" in text
