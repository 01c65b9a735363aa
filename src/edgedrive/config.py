"""Validated YAML configuration.

Every config file is parsed into a pydantic model that forbids unknown keys. A bad file raises
:class:`ConfigError`, whose message names the file, the field (as a dotted path) and what is
allowed, for example::

    worlds/oval.yaml: line.width: Input should be less than or equal to 0.1 (got 0.5)

Every number in a config model must be finite (NaN and infinities are refused by
:class:`StrictModel` for all its subclasses).

:func:`load_yaml` is the project's one YAML loader. It bounds what a hostile file can cost
before any of it is validated: at most :data:`MAX_YAML_BYTES` bytes, nesting at most
:data:`MAX_YAML_DEPTH` deep, and at most :data:`MAX_YAML_VALUES` values once anchors and
aliases (``&a`` / ``*a``) are expanded, so a "billion laughs" file is refused at once; a
structure that contains itself through an alias is refused too.
"""

from __future__ import annotations

import re
import reprlib
from enum import Enum
from pathlib import Path
from typing import Any, Final, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from edgedrive.errors import UserError

#: Limits of :func:`load_yaml` (every config file edgedrive ships is under 4 KB).
MAX_YAML_BYTES: Final = 256 << 10
MAX_YAML_DEPTH: Final = 64
MAX_YAML_VALUES: Final = 100_000
#: Longest repr of an offending value quoted in an error message.
MAX_GOT_CHARS: Final = 120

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
        raise UserError(
            f"unknown {noun} {bounded_repr(value)}; expected one of: {allowed}"
        ) from None


class ConfigError(UserError):
    """A configuration file or value is invalid; the message says where and why."""


class StrictModel(BaseModel):
    """Base for all config models: unknown keys are errors, and values are not coerced silently."""

    # allow_inf_nan=False: every float of every config model must be finite; a NaN passes
    # every range check (all comparisons are false) and an infinity breaks the geometry.
    model_config = ConfigDict(extra="forbid", strict=False, frozen=True, allow_inf_nan=False)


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


def _bounded_repr_maker() -> reprlib.Repr:
    r = reprlib.Repr()
    # A few items per level and a few levels: the cost is bounded whatever the value's size
    # (a value built from aliases can stand for billions of items).
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxset = 3, 6, 6, 4, 6
    r.maxstring = r.maxother = r.maxlong = MAX_GOT_CHARS
    return r


_REPR = _bounded_repr_maker()


def bounded_repr(value: object, limit: int = MAX_GOT_CHARS) -> str:
    """``repr(value)`` in bounded time and memory, cut to ``limit`` characters."""
    text = _REPR.repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def format_validation_error(source: str, err: ValidationError) -> str:
    """One line per error: ``source: field.path: what is wrong (got <bounded repr>)``."""
    lines = []
    # pydantic's own str(err) would repr the whole input: the value is quoted only through
    # bounded_repr, whose cost does not grow with the value.
    for e in err.errors(include_url=False):
        loc = _format_loc(tuple(e["loc"]))
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key"
        # A model's own check already says what is wrong, naming the fields itself.
        msg = msg.removeprefix("Value error, ")
        got = e.get("input")
        got_s = ""
        # A whole section (a mapping) quoted back says nothing the field path does not.
        if e["type"] not in ("missing", "extra_forbidden") and not isinstance(got, dict):
            got_s = f" (got {bounded_repr(got)})"
        where = "" if loc == "<top level>" and e["type"] == "value_error" else f"{loc}: "
        lines.append(f"{source}: {where}{msg}{got_s}")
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


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with the composer's nesting depth bounded (it recurses per level)."""

    def __init__(self, stream: str, source: str) -> None:
        super().__init__(stream)
        self._source = source
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(
                    f"{self._source}: nested more than {MAX_YAML_DEPTH} levels deep (at line "
                    f"{mark.line + 1}, column {mark.column + 1}); a config file needs a few levels"
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


def _check_expansion(node: yaml.Node, source: str) -> None:
    """Refuse a document that, with its aliases expanded, exceeds the limits or contains itself.

    Each distinct node is visited once (iteratively, so a deep alias chain cannot exhaust the
    stack); its expanded size and depth are computed from its children's.
    """
    size: dict[int, int] = {}
    depth: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(node, False)]
    while stack:
        n, done = stack.pop()
        key = id(n)
        if isinstance(n, yaml.SequenceNode):
            kids = list(n.value)
        elif isinstance(n, yaml.MappingNode):
            kids = [c for pair in n.value for c in pair]
        else:
            kids = []
        if done:
            on_path.discard(key)
            size[key] = 1 + sum(size[id(c)] for c in kids)
            depth[key] = 1 + max((depth[id(c)] for c in kids), default=0)
            if size[key] > MAX_YAML_VALUES or depth[key] > MAX_YAML_DEPTH:
                line = n.start_mark.line + 1
                what = (
                    f"more than {MAX_YAML_VALUES} values"
                    if size[key] > MAX_YAML_VALUES
                    else f"more than {MAX_YAML_DEPTH} levels of nesting"
                )
                raise ConfigError(
                    f"{source}: the value at line {line} expands to {what} once its aliases "
                    "(*name) are expanded; a config file needs far fewer"
                )
            continue
        if key in size:
            continue
        if key in on_path:
            raise ConfigError(
                f"{source}: the value at line {n.start_mark.line + 1} contains itself through "
                "an alias (*name); a config value must be a finite tree"
            )
        on_path.add(key)
        stack.append((n, True))
        stack.extend((c, False) for c in kids if id(c) not in size)


_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")


def load_yaml(path: str | Path) -> Any:
    """Read a YAML file safely (no arbitrary object construction) within the module's limits.

    A missing file, a file over :data:`MAX_YAML_BYTES`, bad YAML or UTF-8, nesting past
    :data:`MAX_YAML_DEPTH` or more than :data:`MAX_YAML_VALUES` values after alias expansion
    raise :class:`ConfigError` naming the file. A URL is refused: the loaders that take one
    fetch it first (:func:`edgedrive.profile_source.local_file`).
    """
    if _URL.match(str(path)):
        raise ConfigError(f"{path}: a URL where a local file is read")
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: file not found")
    with open(p, "rb") as fh:
        raw = fh.read(MAX_YAML_BYTES + 1)
    if len(raw) > MAX_YAML_BYTES:
        raise ConfigError(
            f"{p}: larger than {MAX_YAML_BYTES // 1024} KiB; a config file needs a few KB "
            "(see the limits of the file's format in its documentation)"
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{p}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    return load_yaml_text(text, str(p))


def load_yaml_text(text: str, source: str) -> Any:
    """Parse YAML text (e.g. a copy stored inside another file) within the limits of
    :func:`load_yaml`; ``source`` names it in errors."""
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(f"{source}: larger than {MAX_YAML_BYTES // 1024} KiB of YAML")
    try:
        # PyYAML refuses control characters when the loader is built: inside the try.
        loader = _BoundedLoader(text, source)
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: not valid YAML: {bounded_err(err)}") from None
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node, source)
        return loader.construct_document(node)
    except yaml.YAMLError as err:
        raise ConfigError(f"{source}: not valid YAML: {bounded_err(err)}") from None
    except RecursionError:  # a safety net: the limits above keep the loader shallow
        raise ConfigError(f"{source}: nested too deeply to read") from None
    finally:
        loader.dispose()


def bounded_err(err: BaseException, limit: int = 400) -> str:
    """``str(err)`` cut to ``limit`` characters (a YAML error quotes the offending text)."""
    text = str(err)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load_model(model: type[M], path: str | Path, source: str | None = None) -> M:
    """Load and validate a YAML file into ``model``; errors name ``source`` (default the
    path), e.g. the URL a fetched file came from."""
    return validate(model, load_yaml(path), source=source or str(path))
