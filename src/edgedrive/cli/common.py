"""What every verb's parser shares: the help format, verb groups and checked number types."""

from __future__ import annotations

import argparse
from collections.abc import Collection
from typing import Any


class HelpFormatter(argparse.HelpFormatter):
    """Keeps the epilog's example lines as written, and ends each flag's help with its default.

    A switch (``store_true``) says "default: off", a required flag "required"; a flag whose
    default is None states its default in its own help text, since "None" would say nothing.
    """

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example"):  # command lines: one per line, never re-wrapped
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.default is argparse.SUPPRESS:
            return text
        if not action.option_strings and action.nargs != "?":
            return text  # a required positional has no default
        if action.required:
            return text + " (required)"
        if action.nargs == 0 and action.const is True:
            return text + " (default: off)"
        if action.default is None or action.default == []:
            return text
        return text + " (default: %(default)s)"


def verb(sub, name: str, help: str, example: str, description: str | None = None):
    """A verb's parser: its one-line help, a description, and an example in the epilog."""
    return sub.add_parser(
        name,
        help=help,
        description=description or help[0].upper() + help[1:] + ".",
        epilog="example:\n" + "\n".join(f"  {line}" for line in example.strip().splitlines()),
        formatter_class=HelpFormatter,
    )


WORLD_HELP = "built-in world name (see `edgedrive worlds`) or a world YAML file"
CONDITION_HELP = "appearance condition: lighting, texture, noise (see `edgedrive worlds`)"
SEED_HELP = "random seed (integer >= 0) of the simulator's appearance, noise and driver"


# The verbs that hold verbs of their own: (help, dest, metavar, example). A module adding a verb
# to one gets the group with ``group(sub, name)``; the first call creates it.
GROUPS: dict[str, tuple[str, str, str, str]] = {
    "train": (
        "train a model (needs the train extra)",
        "train_verb",
        "TASK",
        "edgedrive train line --data runs/ds --epochs 15 --hflip --out runs/line",
    ),
    "export": (
        "export to ONNX and INT8 (needs the train extra)",
        "export_verb",
        "TASK",
        "edgedrive export line --checkpoint runs/line/model.pt --out runs/line/model.onnx",
    ),
    "eval": (
        "score a model: line following (`eval line`, or plain `eval --model ...`: the"
        " same flags), a driving pilot (`eval pilot`) or signs (`eval signs`)",
        "eval_verb",
        "TASK",
        "edgedrive eval --model runs/line/model.int8.onnx,threshold --world test_track --out runs/eval\n"
        "edgedrive eval line --model runs/line/model.int8.onnx --out runs/eval\n"
        "edgedrive eval pilot --model runs/pilot/pilot.int8.onnx --world test_track --out runs/ep\n"
        "edgedrive eval signs --model runs/signs/model.onnx --data runs/signs_ds --out runs/es",
    ),
    "check": (
        "check a deployed model on this machine (no torch needed)",
        "check_verb",
        "WHAT",
        "edgedrive check model runs/line/model.int8.onnx",
    ),
    "bag": ("inspect and recover bags", "bag_verb", "VERB", "edgedrive bag info runs/bags/oval1"),
    "dataset": (
        "build, import, export and inspect datasets",
        "dataset_verb",
        "VERB",
        "edgedrive dataset build runs/bags/* --out runs/ds --every 2\n"
        "edgedrive dataset validate runs/ds",
    ),
}


def group(sub: argparse._SubParsersAction, name: str) -> argparse._SubParsersAction:
    """The verbs of group ``name`` (in GROUPS), created on first use."""
    parser = sub.choices.get(name)
    if parser is None:
        help, dest, metavar, example = GROUPS[name]
        parser = verb(sub, name, help, example)
        parser.edgedrive_verbs = parser.add_subparsers(dest=dest, metavar=metavar, required=True)
    return parser.edgedrive_verbs


def number(kind: type, lo: float | None = None, hi: float | None = None, *, above: bool = False):
    """An argparse ``type`` for an int or float in a range, checked as the command line is read.

    ``lo`` is inclusive unless ``above`` (then the value must exceed it); ``hi`` is inclusive.
    The message names the range, e.g. ``must be an integer >= 1 (got 0)``.
    """
    name = "an integer" if kind is int else "a number"
    parts = []
    if lo is not None:
        parts.append(f"> {lo:g}" if above else f">= {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    want = f"{name} {' and '.join(parts)}".strip()

    def parse(text: str) -> int | float:
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {want} (got {text!r})") from None
        low_bad = lo is not None and (v <= lo if above else v < lo)
        if low_bad or (hi is not None and v > hi) or v != v:  # v != v: NaN
            raise argparse.ArgumentTypeError(f"must be {want} (got {text})")
        return v

    parse.__name__ = kind.__name__  # argparse names the type in its own messages
    return parse


POSITIVE_INT = number(int, 1)
COUNT = number(int, 0)
FRACTION = number(float, 0.0, 1.0)


def split_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def fetch_models(text: str, stand_ins: Collection[str]) -> tuple[list[str], dict[str, str]]:
    """A comma list of models, each s3:// or gs:// one fetched into the cache (hash-checked)
    and named by its local path; ``stand_ins`` (``threshold``, ``expert``) pass as they are.
    Also local path -> URL for the fetched ones, so reports name what the user gave."""
    from edgedrive.storage.paths import input_file
    from edgedrive.storage.urls import is_remote

    given = split_list(text)
    models = [m if m in stand_ins else str(input_file(m)) for m in given]
    return models, {m: g for m, g in zip(models, given, strict=True) if is_remote(g)}


def add_require(parser: argparse.ArgumentParser, metrics: dict[str, Any]) -> None:
    """``--require NAME=VALUE,...``: targets on ``metrics`` (edgedrive.eval.require); the verb
    ends with :func:`print_verdict`, exit 1 when one is not met."""
    from edgedrive.errors import UserError
    from edgedrive.eval.require import parse_requirements

    def parse(text: str) -> dict[str, float]:
        try:
            return parse_requirements(text, metrics)
        except UserError as err:  # argparse shows an ArgumentTypeError's own words
            raise argparse.ArgumentTypeError(str(err).removeprefix("--require: ")) from None

    # argparse %-formats help texts: a metric's "(%)" must reach it as "(%%)".
    names = ", ".join(
        f"{k} ({'>=' if m.higher_is_better else '<='}, {m.description.replace('%', '%%')})"
        for k, m in metrics.items()
    )
    parser.add_argument(
        "--require",
        type=parse,
        metavar="NAME=VALUE,...",
        help=f"targets; exit 1 when one is not met (the verdict line says which): {names} "
        "(default: none, the verdict only reports)",
    )


def check_require(a: argparse.Namespace, metrics: dict[str, Any], mode: str) -> None:
    """``--require`` names that are not metrics of ``mode`` (a verb with two modes, closed
    loop and ``--data``, takes every name at parse time): an error naming them."""
    from edgedrive.errors import UserError

    wrong = sorted(set(getattr(a, "require", None) or {}) - set(metrics))
    if wrong:
        raise UserError(
            f"--require {', '.join(wrong)}: not a metric of {mode}; its metrics: "
            + ", ".join(metrics)
        )


def print_verdict(
    values: dict[str, float | None], a: argparse.Namespace, metrics: dict[str, Any]
) -> int:
    """Print the verdict line for ``values`` against ``--require``; the exit code."""
    from edgedrive.eval.require import verdict

    ok, line = verdict(values, getattr(a, "require", None), metrics)
    print(line)
    return 0 if ok else 1


def local_outputs(a: argparse.Namespace) -> list[str]:
    """``--out`` for the clean-up on failure (``set_defaults(outputs=local_outputs)``): none
    when it is unset or a URL, whose staging folder is uploaded only on success."""
    from edgedrive.storage.urls import is_remote

    return [a.out] if a.out and not is_remote(a.out) else []


def config_arg(
    parser: argparse.ArgumentParser, cls: type, field: str, *flags: str, **kwargs: Any
) -> argparse.Action:
    """A flag for field ``field`` of config class ``cls``, whose default is the class's.

    The flag's own default is None (absent), so a ``--config`` file's value is not overridden
    by a flag nobody gave; its help ends with the class's default.
    """
    info = cls.model_fields[field]
    default = info.get_default(call_default_factory=True)
    shown = "off" if default is False else default
    help = kwargs.pop("help", "")
    return parser.add_argument(
        *flags, dest=field, default=None, help=f"{help} (default: {shown})", **kwargs
    )


def add_config_file(parser: argparse.ArgumentParser, cls: type) -> None:
    """``--config FILE``: a YAML file of ``cls``'s fields; flags given on top of it win."""
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help=f"YAML file of {cls.__name__} fields (a run's saved config.yaml works); flags "
        "given as well override it (default: none)",
    )


def config_from_args(cls: type, args: argparse.Namespace) -> Any:
    """``cls`` built from ``args.config`` (if any) and the flags given (see ``config_arg``)."""
    from edgedrive.runconfig import build_config

    given = {f: getattr(args, f) for f in cls.model_fields if getattr(args, f, None) is not None}
    return build_config(cls, getattr(args, "config", None), given)
