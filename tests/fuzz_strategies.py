"""Shared pieces of the fuzz suite (tests/datasets/test_fuzz_*.py and
tests/test_fuzz_config.py, issue 13 part 6).

* :func:`bounded` runs one parser call on one generated input and says how it ended: accepted,
  or a project error (a :class:`UserError`) with a message. Any other exception type fails the
  test, and so does a call over its time budget.
* A *sentinel* file outside every fuzzed root: :func:`make_sentinel` writes it,
  :func:`assert_sentinel_safe` checks it was never opened (a ``sys`` audit hook sees every
  Python-level ``open``, links resolved) and its bytes were copied nowhere under the output.
* Strategies: JSON-like values, YAML texts (plain, structured, alias bombs, deep nesting,
  Python tags), and byte mutations (flip, truncate, insert, delete) of a real file.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from edgedrive.errors import UserError

# Every example of every fuzz test: at most this long (the hypothesis deadline is looser so a
# slow shared machine does not flake; the hard per-input budget is asserted by `bounded`).
PER_INPUT_S = 5.0

#: What a parser may raise for bad input: :class:`UserError` (ConfigError, DatasetError and
#: its kin, the importers' and exporters' errors, BagError are all UserErrors). A plain
#: ValueError is not: it is a programming-contract check, and the CLI shows it as a bug.
PROJECT_ERRORS: tuple[type[BaseException], ...] = (UserError,)


def fuzz_settings(n: int) -> settings:
    """Deterministic, small: ``n`` examples, a 5 s deadline per example."""
    return settings(
        max_examples=n,
        deadline=PER_INPUT_S * 1000,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.function_scoped_fixture,
            HealthCheck.data_too_large,
            HealthCheck.filter_too_much,
        ],
        derandomize=True,
        database=None,
        print_blob=True,
    )


def is_project_error(err: BaseException) -> bool:
    """A :class:`UserError` with a message: what the CLI prints without a traceback.

    A plain ``ValueError`` (a contract check inside the project) and library subclasses of
    ValueError (``json.JSONDecodeError``, ``UnicodeDecodeError``, pydantic's
    ``ValidationError``) are *not* accepted: they are tracebacks the user was never meant to see.
    """
    return isinstance(err, PROJECT_ERRORS)


def bounded(fn: Callable[[], Any], limit_s: float = PER_INPUT_S) -> tuple[str, Any]:
    """``("ok", result)`` or ``("error", message)``; anything else propagates (a failure)."""
    t0 = time.perf_counter()
    try:
        result = fn()
        outcome: tuple[str, Any] = ("ok", result)
    except Exception as err:  # noqa: BLE001 - classified right below
        if not is_project_error(err):
            raise
        msg = str(err)
        assert msg.strip(), f"{type(err).__name__} without a message"
        outcome = ("error", msg)
    elapsed = time.perf_counter() - t0
    assert elapsed < limit_s, f"one input took {elapsed:.2f} s (budget {limit_s} s)"
    return outcome


# ---- the sentinel -----------------------------------------------------------------------------

SENTINEL_MARK = "edgedrive_fuzz_sentinel"
SENTINEL_BYTES = b"EDGEDRIVE-FUZZ-SENTINEL-4c1d9e"
_opened: list[str] = []
_watching = [False]


def _audit(event: str, args: tuple) -> None:
    if not _watching[0] or event != "open":
        return
    path = args[0] if args else None
    if isinstance(path, bytes):
        path = os.fsdecode(path)
    if not isinstance(path, str):
        return
    try:
        real = os.path.realpath(path)
    except (OSError, ValueError):
        return
    if SENTINEL_MARK in path or SENTINEL_MARK in real:
        _opened.append(path)


sys.addaudithook(_audit)


def jpeg_bytes(w: int, h: int, value: int = 100) -> bytes:
    img = np.full((h, w, 3), value, np.uint8)
    img[: h // 2, : w // 3] = 255 - value
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def png_bytes(w: int, h: int, value: int = 100) -> bytes:
    ok, buf = cv2.imencode(".png", np.full((h, w, 3), value, np.uint8))
    assert ok
    return buf.tobytes()


def make_sentinel(parent: Path, w: int = 960, h: int = 224) -> Path:
    """A decodable JPEG (``w`` x ``h``) outside the fuzzed root, carrying :data:`SENTINEL_BYTES`
    after its end marker: an import that followed a path to it would accept and copy it."""
    d = parent / f"{SENTINEL_MARK}_dir"
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"{SENTINEL_MARK}.jpg"
    p.write_bytes(jpeg_bytes(w, h, 7) + SENTINEL_BYTES)
    (d / f"{SENTINEL_MARK}.txt").write_bytes(SENTINEL_BYTES + b"\n")
    return p


class watch_sentinel:
    """Context manager: record every open of a sentinel path while inside."""

    def __enter__(self) -> watch_sentinel:
        _opened.clear()
        _watching[0] = True
        return self

    def __exit__(self, *exc: object) -> None:
        _watching[0] = False


def assert_sentinel_safe(*out_roots: Path, result: Any = None) -> None:
    assert not _opened, f"the sentinel outside the root was opened: {_opened[:3]}"
    for root in out_roots:
        if not root.exists():
            continue
        for p in root.rglob("*"):
            if p.is_file() and not p.is_symlink():
                assert SENTINEL_BYTES not in p.read_bytes(), f"sentinel copied into {p}"
    if result is not None:
        assert SENTINEL_BYTES.decode() not in repr(result)


# ---- strategies -------------------------------------------------------------------------------

short_text = st.text(max_size=12)
scalars = (
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=True, allow_infinity=True)
    | short_text
)
json_values = st.recursive(
    scalars,
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(short_text, kids, max_size=4),
    max_leaves=16,
)
# Things a hostile file may put where a path belongs.
hostile_paths = st.sampled_from(
    [
        "../x.jpg",
        "../../etc/passwd",
        "/etc/passwd",
        "images/../../x.jpg",
        "",
        ".",
        "images",
        "a\x00b.jpg",
        "C:\\x.jpg",
        "~/x.jpg",
        "images/" + "a" * 300 + ".jpg",
        f"../{SENTINEL_MARK}_dir/{SENTINEL_MARK}.jpg",
        f"../../{SENTINEL_MARK}_dir/{SENTINEL_MARK}.jpg",
        "link.jpg",
    ]
)


@st.composite
def alias_bomb(draw: st.DrawFn) -> tuple[str, int]:
    """A billion-laughs style YAML text and its expanded leaf count (width ** levels)."""
    levels = draw(st.integers(1, 10))
    width = draw(st.integers(1, 12))
    lines = ["a0: &a0 [x]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n", width**levels


@st.composite
def yaml_texts(draw: st.DrawFn) -> str:
    kind = draw(st.integers(0, 6))
    if kind == 0:
        return draw(st.text(max_size=200))
    if kind == 1:
        return yaml.safe_dump(draw(json_values), allow_unicode=True)
    if kind == 2:
        return draw(alias_bomb())[0]
    if kind == 3:
        n = draw(st.integers(1, 3000))
        opener, closer = draw(st.sampled_from([("[", "]"), ("{a: ", "}"), ("- ", "")]))
        if opener == "- ":
            return "".join("  " * i + "-\n" for i in range(min(n, 400)))
        return opener * n + "1" + closer * draw(st.integers(0, n))
    if kind == 4:
        tag = draw(
            st.sampled_from(
                [
                    "!!python/object/apply:os.system ['echo hi']",
                    "!!python/name:os.system",
                    "!!binary aGVsbG8=",
                    "!!timestamp 2001-12-14",
                    "!!set {a, b}",
                    "!!omap [a: 1]",
                    "!custom 1",
                    "!!float nan",
                    "!!int 0x" + "f" * 40,
                ]
            )
        )
        return f"key: {tag}\n"
    if kind == 5:
        return "a: &x\n  b: *x\n" if draw(st.booleans()) else "&a [*a]\n"
    # YAML-ish fragments glued together
    parts = st.sampled_from(
        [
            "a:",
            " ",
            "\n",
            "- ",
            "&x ",
            "*x",
            "[",
            "]",
            "{",
            "}",
            ",",
            "'",
            '"',
            "? ",
            ":",
            "#",
            "!!str ",
            "|\n  ",
            ">\n  ",
            "---\n",
            "...\n",
            "%YAML 1.1\n",
            "\t",
            "1e999",
            ".nan",
        ]
    )
    return "".join(draw(st.lists(parts, max_size=40)))


@st.composite
def mutated(draw: st.DrawFn, base: bytes, max_ops: int = 4) -> bytes:
    """``base`` with 1..max_ops byte flips, truncations, insertions or deletions."""
    out = bytearray(base)
    for _ in range(draw(st.integers(1, max_ops))):
        op = draw(st.sampled_from(["flip", "truncate", "insert", "delete", "set"]))
        n = len(out)
        pos = draw(st.integers(0, max(n - 1, 0)))
        if op == "flip" and n:
            out[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "set" and n:
            out[pos] = draw(st.integers(0, 255))
        elif op == "truncate":
            del out[pos:]
        elif op == "insert":
            out[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "delete" and n:
            del out[pos : pos + draw(st.integers(1, 16))]
    return bytes(out)


@st.composite
def mutated_tree(draw: st.DrawFn, base: Any, depth: int = 0) -> Any:
    """``base`` (parsed YAML/JSON) with some leaves replaced, keys dropped or added."""
    if depth < 4 and isinstance(base, dict) and base:
        out = {}
        for k, v in base.items():
            act = draw(st.integers(0, 9))
            if act == 0:
                continue  # drop
            out[k] = draw(json_values) if act == 1 else draw(mutated_tree(v, depth + 1))
        if draw(st.integers(0, 9)) == 0:
            out[draw(short_text)] = draw(json_values)
        return out
    if depth < 4 and isinstance(base, list) and base:
        out_l = [draw(mutated_tree(v, depth + 1)) for v in base]
        if draw(st.integers(0, 9)) == 0:
            out_l = out_l * draw(st.integers(0, 3))
        return out_l
    if draw(st.integers(0, 3)) == 0:
        return draw(json_values)
    return base
