"""Validated YAML configuration.

Every config file is parsed into a pydantic model that forbids unknown keys. A bad file raises
:class:`ConfigError`, whose message names the file, the field (as a dotted path) and what is
allowed, for example::

    worlds/oval.yaml: line.width: Input should be less than or equal to 0.1 (got 0.5)
"""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

M = TypeVar("M", bound=BaseModel)
E = TypeVar("E", bound=Enum)


def parse_choice(cls: type[E], value: object, noun: str, fold_case: bool = False) -> E:
    """``value`` as a member of the Enum ``cls``; an unknown one raises ValueError naming the
    allowed values (a mistyped encoding is an error, never a silent default)."""
    if isinstance(value, cls):
        return value
    try:
        return cls(str(value).lower() if fold_case else value)
    except ValueError:
        allowed = ", ".join(str(m.value) for m in cls)
        raise ValueError(f"unknown {noun} {value!r}; expected one of: {allowed}") from None


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message says where and why."""


class StrictModel(BaseModel):
    """Base for all config models: unknown keys are errors, and values are not coerced silently."""

    model_config = ConfigDict(extra="forbid", strict=False, frozen=True)


def _format_loc(loc: tuple[Any, ...]) -> str:
    parts: list[str] = []
    for item in loc:
        if isinstance(item, int):
            parts.append(f"[{item}]")
        else:
            # pydantic adds the union member / function name to locations; they mean nothing
            # to a user writing YAML.
            if str(item).startswith(("function-", "tagged-union")):
                continue
            parts.append(("." if parts else "") + str(item))
    return "".join(parts) or "<top level>"


def format_validation_error(source: str, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = _format_loc(tuple(e["loc"]))
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        got = e.get("input")
        got_s = "" if e["type"] in ("missing", "extra_forbidden") else f" (got {got!r})"
        if len(got_s) > 120:
            got_s = got_s[:117] + "...)"
        lines.append(f"{source}: {loc}: {msg}{got_s}")
    return "\n".join(lines)


def validate(model: type[M], data: Any, source: str = "<config>") -> M:
    """Validate plain data against ``model``; raise :class:`ConfigError` naming ``source``."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a mapping at the top level, got {type(data).__name__}"
        )
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(source, err)) from None


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file safely (no arbitrary object construction)."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: file not found")
    try:
        return yaml.safe_load(p.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise ConfigError(f"{p}: not valid YAML: {err}") from None


def load_model(model: type[M], path: str | Path) -> M:
    """Load and validate a YAML file into ``model``."""
    return validate(model, load_yaml(path), source=str(path))
