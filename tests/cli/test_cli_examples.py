"""Every example a user is shown parses, and the files it reads are the files a command writes.

The examples are the ``example:`` lines of every ``--help`` (the epilog of ``verb()``), the
``edgedrive ...`` lines of README.md's ``sh`` blocks, and the ``edgedrive ...`` commands quoted
in backticks in help and description texts. Each example is parsed by ``build_parser()``; each
backtick quote must name verbs and flags that exist.

Paths: every model file (``.onnx``, ``.pt``) or run folder that an example reads from ``runs/``
or a bucket must be one that an example (or a demo) writes, and of the kind its reader takes (a
pilot where ``eval pilot`` reads one). What exports write comes from the verbs' own ``outputs``
functions (the files they clean up on failure), and checkpoint names from the trainers'
constants, so a renamed output breaks this test, not the user's session.

The cheap examples (no input, no simulator) are run as well.
"""

from __future__ import annotations

import argparse
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

from edgedrive.cli import _eval_line_alias, build_parser, main

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
PROFILES = ROOT / "src" / "edgedrive" / "ros" / "profiles"

# Checkpoint names of the trainers (their modules import torch, which may be missing here).
LINE_CHECKPOINT = "model.pt"  # edgedrive.learn.line.train.CHECKPOINT_NAME
PILOT_CHECKPOINT = "model.pt"  # edgedrive.learn.pilot.train.CHECKPOINT_NAME
SIGNS_CHECKPOINT = "detector.pt"  # edgedrive.cli.signs_learn.CHECKPOINT_NAME

# What the demos write at their default --out, as their end-to-end tests check
# (test_demo_e2e.py, test_demo_signs_e2e.py, test_demo_pilot_e2e.py).
DEMO_FILES: dict[str, dict[str, str]] = {
    "line": {"runs/demo/model/model.onnx": "line", "runs/demo/model/model.int8.onnx": "line"},
    "signs": {"runs/demo_signs/detector.onnx": "signs"},
    "pilot": {"runs/demo_pilot/bc/bc.onnx": "pilot", "runs/demo_pilot/seed/seed.onnx": "pilot"},
}

# The model kind each reader takes (None: any kind).
MODEL_READERS: dict[tuple[str, ...], str | None] = {
    ("eval", "line"): "line",
    ("eval", "pilot"): "pilot",
    ("eval", "signs"): "signs",
    ("detect",): "signs",
    ("check", "pilot"): "pilot",
    ("check", "model"): None,
    ("drive",): "pilot",
    ("train", "pilot-dagger"): "pilot",
    ("label",): None,
}
NODE_MODEL_KIND = {
    "line_follower": "line",
    "pilot": "pilot",
    "predict_service": "pilot",
    "sign_detector": "signs",
}
STAND_INS = {"threshold", "expert"}


@dataclass
class Example:
    where: str  # "edgedrive eval --help" or "README.md:133"
    text: str

    def argv(self) -> list[str]:
        """The words after ``edgedrive`` (``torchrun ... -m edgedrive`` counts as well)."""
        words = shlex.split(self.text, comments=True)
        i = words.index("edgedrive")
        return words[i + 1 :]


@dataclass
class Paths:
    """What the examples write (path -> model kind, or "dir") and what they read."""

    written: dict[str, str] = field(default_factory=dict)
    read: list[tuple[Example, str, str | None]] = field(default_factory=list)  # path, kind


def walk(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk(sub, (*path, name))


PARSER = build_parser()
PARSERS = dict(walk(PARSER))


def help_examples() -> list[Example]:
    out = []
    for path, parser in PARSERS.items():
        lines = (parser.epilog or "").splitlines()[1:]
        where = f"edgedrive {' '.join(path)} --help".replace("  ", " ")
        out += [Example(where, line.strip()) for line in lines if line.strip()]
    return [e for e in out if "VERB --help" not in e.text]


def readme_examples() -> list[Example]:
    text = README.read_text(encoding="utf-8")
    out = []
    for block in re.finditer(r"```sh\n(.*?)```", text, re.DOTALL):
        first = text.count("\n", 0, block.start()) + 2
        for n, line in enumerate(block.group(1).splitlines()):
            for part in line.split("&&"):
                part = part.strip()
                if re.match(r"(edgedrive|torchrun)\b", part) and "edgedrive" in part.split():
                    out.append(Example(f"README.md:{first + n}", part))
    return out


def quoted_commands() -> list[Example]:
    """``edgedrive ...`` in backticks in help texts and descriptions: verbs and flags only."""
    out = []
    for path, parser in PARSERS.items():
        texts = [parser.description or ""] + [a.help or "" for a in parser._actions]
        for t in texts:
            for m in re.finditer(r"`(edgedrive [^`]+)`", t):
                out.append(Example(f"edgedrive {' '.join(path)} --help", m.group(1)))
    return out


EXAMPLES = help_examples() + readme_examples()


def parse(ex: Example, capsys) -> argparse.Namespace:
    try:
        return PARSER.parse_args(_eval_line_alias(PARSER, ex.argv()))
    except SystemExit:
        err = capsys.readouterr().err.strip().splitlines()
        pytest.fail(f"{ex.where}: `{ex.text}` does not parse: {err[-1] if err else ''}")


def test_the_examples_are_found() -> None:
    wheres = {e.where for e in EXAMPLES}
    assert len(EXAMPLES) > 80
    assert "edgedrive export pilot --help" in wheres and any(w.startswith("README") for w in wheres)
    assert any("`edgedrive dataset import" in e.text or "dataset import" in e.text
               for e in quoted_commands())  # fmt: skip


# Examples whose parser is wrong, not the example: reported, fixed by the verb's owner.
KNOWN_BROKEN: dict[str, str] = {}  # example prefix -> reason (none at present)


def _param(ex: Example):
    reason = next((r for k, r in KNOWN_BROKEN.items() if ex.text.startswith(k)), None)
    marks = [pytest.mark.xfail(reason=reason, strict=False)] if reason else []
    return pytest.param(ex, marks=marks, id=f"{ex.where}: {ex.text[:60]}")


@pytest.mark.parametrize("ex", [_param(e) for e in EXAMPLES])
def test_every_example_parses(ex: Example, capsys) -> None:
    parse(ex, capsys)


def verb_of(words: list[str]) -> tuple[tuple[str, ...], argparse.ArgumentParser, list[str]]:
    """The verb path a command names, its parser and the words after it."""
    path: tuple[str, ...] = ()
    i = 0
    while i < len(words) and (*path, words[i]) in PARSERS:
        path = (*path, words[i])
        i += 1
    return path, PARSERS[path], words[i:]


QUOTED = quoted_commands()


@pytest.mark.parametrize("ex", QUOTED, ids=[f"{e.where}: {e.text}" for e in QUOTED])
def test_commands_quoted_in_help_name_real_verbs_and_flags(ex: Example) -> None:
    words = ex.text.split()[1:]
    path, parser, rest = verb_of(words)
    assert path, f"{ex.where}: `{ex.text}` names no verb"
    flags = {s for a in parser._actions for s in a.option_strings}
    for w in rest:
        if w.startswith("--") and w.split("=")[0] not in flags:
            pytest.fail(f"{ex.where}: `{ex.text}`: edgedrive {' '.join(path)} has no {w}")


def _split(value: str | None) -> list[str]:
    return [v.strip() for v in (value or "").split(",") if v.strip()]


def _model_files(out: str, kind: str, a: argparse.Namespace) -> dict[str, str]:
    if hasattr(a, "outputs") and a.outputs is not None and not out.startswith(("s3:", "gs:")):
        return {str(p): kind for p in a.outputs(a)}
    stem = out.rsplit("/", 1)
    name = stem[-1].removesuffix(".onnx")
    parent = stem[0] if len(stem) > 1 else ""
    return {out: kind, f"{parent}/{name}.int8.onnx": kind}


def collect(examples: list[Example]) -> Paths:
    """What each example writes and reads, from its parsed arguments."""
    paths = Paths()
    for files in DEMO_FILES.values():
        paths.written.update(files)
    for ex in examples:
        try:
            a = PARSER.parse_args(_eval_line_alias(PARSER, ex.argv()))
        except SystemExit:
            continue  # test_every_example_parses names it
        path = tuple(w for w in (a.verb, *[getattr(a, d, None) for d in _DESTS]) if w)
        out = getattr(a, "out", None)
        if path[:1] == ("train",) and out:
            ckpt = {"line": LINE_CHECKPOINT, "pilot": PILOT_CHECKPOINT, "signs": SIGNS_CHECKPOINT}
            if path[1] in ckpt:
                paths.written[out] = f"run:{path[1]}"
                paths.written[f"{out}/{ckpt[path[1]]}"] = f"checkpoint:{path[1]}"
        if path == ("demo",) and out:  # the demo's files, under its --out
            default = {"line": "runs/demo", "signs": "runs/demo_signs", "pilot": "runs/demo_pilot"}
            base = default[a.scenario]
            for f, kind in DEMO_FILES[a.scenario].items():
                paths.written[out.rstrip("/") + f[len(base) :]] = kind
        if path[:1] == ("export",) and out:
            paths.written.update(_model_files(out, path[1], a))
            src = a.run if path[1] == "pilot" else a.checkpoint
            want = "run:pilot" if path[1] == "pilot" else f"checkpoint:{path[1]}"
            paths.read.append((ex, src, want))
        if path in MODEL_READERS:
            for m in _split(getattr(a, "model", None)):
                if m not in STAND_INS:
                    paths.read.append((ex, m, MODEL_READERS[path]))
        if path == ("node",) and a.name in NODE_MODEL_KIND:
            for k, v in zip(a.ros_args, a.ros_args[1:], strict=False):
                if k == "-p" and v.startswith("model:="):
                    paths.read.append((ex, v.split(":=", 1)[1], NODE_MODEL_KIND[a.name]))
    return paths


_DESTS = [
    a.dest
    for _, p in PARSERS.items()
    for a in p._actions
    if isinstance(a, argparse._SubParsersAction) and a.dest != "verb"
]


def _checked(path: str) -> bool:
    """A path the examples must write themselves: under runs/ or in a bucket (a user's own
    photos, downloads and Ultralytics files are theirs)."""
    return path.startswith(("runs/", "s3://", "gs://")) and ("*" not in path)


def mismatches(paths: Paths) -> list[str]:
    bad = []
    for ex, p, want in paths.read:
        if not _checked(p):
            continue
        got = paths.written.get(p.rstrip("/"))
        if got is None:
            near = [w for w in paths.written if w.rsplit("/", 1)[0] == p.rsplit("/", 1)[0]]
            hint = f" (written there: {', '.join(sorted(near))})" if near else ""
            bad.append(f"{ex.where}: `{ex.text}` reads {p}, which no command writes{hint}")
        elif want is not None and got != want:
            bad.append(f"{ex.where}: `{ex.text}` reads {p} as {want}, but it is a {got}")
    return bad


def test_the_paths_examples_read_are_the_paths_commands_write() -> None:
    paths = collect(EXAMPLES)
    assert any(k.endswith(".int8.onnx") for k in paths.written)
    assert len(paths.read) > 20
    bad = mismatches(paths)
    assert not bad, "\n".join(bad)


def test_the_check_catches_the_paths_of_issue_28() -> None:
    """The mismatches the issue reported are found (the check is not vacuous)."""
    wrong = [
        Example("x", "edgedrive node line_follower --ros-args -p model:=runs/demo/models/line.int8.onnx"),
        Example("y", "edgedrive eval pilot --model runs/pilot/model.int8.onnx --out runs/ep"),
        Example("z", "edgedrive eval pilot --model runs/demo/model/model.onnx --out runs/ep"),
    ]  # fmt: skip
    paths = collect(EXAMPLES)
    for ex in wrong:
        paths.read = []
        got = collect([ex])
        paths.read = got.read
        assert len(mismatches(paths)) == 1, ex.text


def profile_models() -> list[tuple[str, str, str]]:
    out = []
    for f in sorted(PROFILES.glob("*.yaml")):
        doc = yaml.safe_load(f.read_text(encoding="utf-8")) or {}
        for node in doc.get("nodes", []) or []:
            kind = NODE_MODEL_KIND.get(str(node.get("node", node.get("name", ""))))
            model = (node.get("parameters") or {}).get("model")
            if isinstance(model, str) and kind:
                out.append((f.name, model, kind))
    return out


def test_the_profiles_default_models_are_what_the_readme_writes() -> None:
    paths = collect(EXAMPLES)
    found = profile_models()
    assert found
    bad = [
        f"{name}: model {m} ({kind}): {paths.written.get(m, 'written by no command')}"
        for name, m, kind in found
        if _checked(m) and paths.written.get(m) != kind
    ]
    assert not bad, "\n".join(bad)


CHEAP = [e for e in help_examples() if e.argv() in (
    ["worlds"], ["node", "--list"], ["up", "--list"], ["camera", "list"], ["camera", "list", "--json"],
)]  # fmt: skip


@pytest.mark.parametrize("ex", CHEAP, ids=[e.text for e in CHEAP])
def test_the_cheap_examples_run(ex: Example, capsys, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    if ex.argv()[0] in ("node", "up"):
        pytest.importorskip("yaml")
    rc = main(ex.argv())
    out = capsys.readouterr().out
    assert rc == 0 and out.strip(), f"{ex.where}: `{ex.text}` exited {rc}"
    assert not list(tmp_path.iterdir()), f"`{ex.text}` wrote into the current folder"


def test_cheap_examples_are_found() -> None:
    assert len(CHEAP) >= 4


def test_eval_help_shows_the_plain_eval_form(capsys) -> None:
    """``eval --model ...`` (what the README uses) is shown beside the tasks, and is eval line."""
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    lines = [ln.strip() for ln in capsys.readouterr().out.splitlines()]
    plain = [ln for ln in lines if ln.startswith("edgedrive eval --model")]
    assert plain
    a = PARSER.parse_args(_eval_line_alias(PARSER, shlex.split(plain[0])[1:]))
    assert (a.verb, a.eval_verb) == ("eval", "line")
