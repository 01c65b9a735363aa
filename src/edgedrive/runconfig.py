"""One config object per job: built the same way by the CLI, the pipelines and the tests.

A job's config is a :class:`~edgedrive.config.StrictModel` (``TrainLineConfig``,
``RecordConfig``, ...) whose field defaults are the job's only defaults. It is built from an
optional YAML file (``--config FILE``), then the values given explicitly (command-line flags, a
pipeline's choices) on top, and saved as ``config.yaml`` next to the job's outputs, so a run
can be repeated with ``--config runs/x/config.yaml``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

from edgedrive import __version__
from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.profile_source import local_file

C = TypeVar("C", bound=StrictModel)

CONFIG_NAME = "config.yaml"


def build_config(
    cls: type[C], file: str | Path | None = None, overrides: Mapping[str, Any] | None = None
) -> C:
    """``cls`` from ``file`` (YAML, optional), then ``overrides`` on top; ConfigError names the source.

    An override named ``None`` is not given (argparse's "flag absent"): the file's or the
    class's value stays.
    """
    data: dict[str, Any] = {}
    source = "<arguments>"
    if file is not None:
        loaded = load_yaml(local_file(file))
        if loaded is not None and not isinstance(loaded, dict):
            raise ConfigError(
                f"{file}: expected a mapping of {cls.__name__} fields, got {type(loaded).__name__}"
            )
        data.update(loaded or {})
        source = str(file)
    given = {k: v for k, v in (overrides or {}).items() if v is not None}
    if given and file is not None:
        source = f"{file} (with {', '.join(sorted(given))} given on top)"
    data.update(given)
    return validate(cls, data, source=source)


def save_config(cfg: StrictModel, out_dir: str | Path, name: str = CONFIG_NAME) -> Path:
    """Write ``cfg`` as YAML into ``out_dir``; loading it with ``build_config`` gives it back."""
    path = Path(out_dir) / name
    header = f"# {type(cfg).__name__}, written by edgedrive {__version__}\n"
    body = yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False)
    path.write_text(header + body, encoding="utf-8")
    return path
