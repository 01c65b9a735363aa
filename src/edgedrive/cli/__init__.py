"""The ``edgedrive`` command: one verb per job, one module per group of verbs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from edgedrive import __version__
from edgedrive.cli import (
    calibrate,
    camera,
    check,
    check_robot,
    data,
    demo,
    drive,
    label,
    line,
    pilot,
    pilot_eval,
    ros,
    signs,
    signs_learn,
    sim,
    storage,
    teleop,
    view,
    world,
)
from edgedrive.cli.common import HelpFormatter
from edgedrive.cli.streams import ClosedPipeGuard, guarded
from edgedrive.config import ConfigError
from edgedrive.errors import UserError

#: OS errors that a user's path causes: the message names the path, so no traceback.
USER_OS_ERRORS: tuple[type[OSError], ...] = (
    FileExistsError,
    FileNotFoundError,
    PermissionError,
    IsADirectoryError,
    NotADirectoryError,
)

# In the order ``edgedrive --help`` lists them.
VERB_MODULES = (
    demo,
    sim,
    world,
    drive,
    teleop,
    data,
    label,
    line,
    pilot,
    pilot_eval,
    check,
    check_robot,
    signs,
    signs_learn,
    ros,
    camera,
    calibrate,
    storage,
    view,
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="edgedrive",
        description="From camera frames to autonomous driving for small wheeled robots.",
        epilog="example:\n  edgedrive demo --quick\n  edgedrive VERB --help",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"edgedrive {__version__}")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    for module in VERB_MODULES:
        module.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; the exit code. stdout and stderr survive their reader going away."""
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = guarded(sys.stdout), guarded(sys.stderr)
    if sys.excepthook is sys.__excepthook__:  # a bug's traceback shows no credential either
        sys.excepthook = _redacted_traceback
    try:
        return _main(argv)
    except BrokenPipeError:  # a pipe other than stdout and stderr: still no traceback
        return 1
    finally:
        # Flushed while guarded: a pipe-buffered stdout meets a closed pipe only here.
        for guard in (sys.stdout, sys.stderr):
            if isinstance(guard, ClosedPipeGuard):
                guard.flush()
        sys.stdout, sys.stderr = saved


def _eval_line_alias(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> list[str]:
    """``edgedrive eval --model ...``, the form from before ``eval`` had tasks, is ``eval line``:
    README, docs and scripts use it. Any word after ``eval`` that is not a task or -h keeps it."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) > 1 and args[0] == "eval":
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        tasks = sub.choices["eval"].edgedrive_verbs.choices
        if args[1] not in tasks and args[1] not in ("-h", "--help"):
            return ["eval", "line", *args[1:]]
    return args


def _redacted_traceback(exc_type, exc, tb) -> None:
    import traceback

    text = "".join(traceback.format_exception(exc_type, exc, tb))
    sys.stderr.write(_redact(text))


def _redact(err: BaseException | str) -> str:
    """The message with any credential in a URL masked (edgedrive.storage.urls.redact)."""
    from edgedrive.storage.urls import redact

    return redact(str(err))


def _verb_name(args: argparse.Namespace) -> str:
    """The verb as typed, with its group's sub-verb (``dataset validate``, ``eval signs``)."""
    from edgedrive.cli.common import GROUPS

    dest = GROUPS[args.verb][1] if args.verb in GROUPS else None
    sub = getattr(args, dest, None) if dest else None
    return f"{args.verb} {sub}" if sub else str(args.verb)


def _main(argv: Sequence[str] | None) -> int:
    """Run the verb. A :class:`UserError` or one of :data:`USER_OS_ERRORS` prints its message
    (exit 2 for a config, 1 otherwise); any other exception is a bug: one line says so on
    stderr and the exception goes on, traceback and all."""
    parser = build_parser()
    args = parser.parse_args(_eval_line_alias(parser, argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from edgedrive.outputs import removed_on_failure

    outputs = getattr(args, "outputs", None)
    try:
        # A run that fails leaves no empty or half-written output behind (what was there stays).
        with removed_on_failure(*(outputs(args) if outputs else [])):
            return int(args.func(args))
    except ConfigError as err:
        print(f"edgedrive {_verb_name(args)}: error: {_redact(err)}", file=sys.stderr)
        return 2
    except (UserError, *USER_OS_ERRORS) as err:
        print(f"edgedrive {_verb_name(args)}: error: {_redact(err)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away: main() handles it, not a bug
        raise
    except Exception:
        print(
            f"edgedrive {_verb_name(args)}: unexpected error (a bug): please report it with the "
            "traceback below",
            file=sys.stderr,
        )
        raise
