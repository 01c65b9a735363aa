"""Every verb's --help: a help text with its default (or "required") for every flag, a help
text for every positional, and an example in the epilog."""

from __future__ import annotations

import argparse

import pytest

from edgedrive.cli import build_parser, main


def leaf_parsers(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """(verb path, parser) of every verb that runs something, e.g. (('dataset', 'build'), p)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [(prefix, parser)]
    out = []
    for name, p in subs[0].choices.items():
        out += leaf_parsers(p, (*prefix, name))
    return out


LEAVES = leaf_parsers(build_parser())


def test_every_verb_is_found() -> None:
    names = {" ".join(path) for path, _ in LEAVES}
    assert {"sim", "record", "eval line", "train line", "dataset build", "dataset import"} <= names
    assert len(names) >= 16


@pytest.mark.parametrize(("path", "parser"), LEAVES, ids=[" ".join(p) for p, _ in LEAVES])
def test_every_flag_has_help_and_a_default_and_every_verb_an_example(path, parser) -> None:
    fmt = parser._get_formatter()
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        assert action.help, f"edgedrive {' '.join(path)} {name}: no help text"
        text = fmt._get_help_string(action)
        if action.option_strings:
            assert "(default" in text or "(required)" in text, (
                f"edgedrive {' '.join(path)} {name}: no default shown in {text!r}"
            )
    assert parser.epilog and parser.epilog.startswith("example:"), f"{path}: no example"
    # What --help prints: argparse %-formats each help text, and a stray "%" crashed it.
    assert "--help" in parser.format_help()
    assert f"edgedrive {' '.join(path)}" in parser.epilog


def test_the_help_shows_defaults_and_the_example_lines_unwrapped(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["train", "line", "--help"])
    out = capsys.readouterr().out
    assert "(default: 15)" in out and "(default: 24)" in out and "(default: 0.001)" in out
    assert "  edgedrive train line --data runs/ds --epochs 15 --hflip --out runs/line\n" in out
    with pytest.raises(SystemExit):
        main(["dataset", "import", "--help"])
    out = capsys.readouterr().out
    assert "(default: 0.1)" in out and "--rescale" in out and "--missing-label" in out


def test_worlds_lists_the_robots(capsys) -> None:
    assert main(["worlds"]) == 0
    out = capsys.readouterr().out
    assert "robots (record --robot):" in out
    for name in ("originbot", "turtlebot4", "donkey"):
        assert f"\n  {name} " in out
    assert "controllers (eval --controller):" in out and "\n  pursuit " in out
