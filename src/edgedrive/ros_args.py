"""ROS arguments a user typed (``--ros-args -r from:=to -p name:=value --params-file FILE``),
checked before rclpy sees them, so a typo is one line naming the argument and what was
expected instead of rcl's ``RCLError`` traceback. No rclpy import: usable before ROS starts.

:func:`check_ros_args` refuses what rcl would refuse for certain (a rule without ``:=`` or with
an empty side, a flag with nothing after it, a params file that is not a readable file);
:func:`rcl_error_message` turns the text of an ``RCLError`` rcl raised anyway (a rule it
parses more strictly) into the same kind of line.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from edgedrive.errors import UserError

#: Flags that take one value, and what that value is.
_VALUE_FLAGS = {
    "-r": "remap",
    "--remap": "remap",
    "-p": "param",
    "--param": "param",
    "--params-file": "params-file",
}
_WANT = {
    "remap": "a remap rule FROM:=TO (e.g. -r image_raw:=/camera/image_raw)",
    "param": "a parameter NAME:=VALUE (e.g. -p image_timeout:=0.5)",
    "params-file": "a ROS parameters YAML file",
}


def _bad_rule(rule: str) -> str | None:
    """Why ``rule`` (FROM:=TO or NAME:=VALUE) cannot be one, or None."""
    if ":=" not in rule:
        return "no ':='"
    left, _, right = rule.partition(":=")
    if not left.strip():
        return "nothing before ':='"
    if re.search(r"\s", left):
        return "a space in the name"
    if not right:
        return "nothing after ':='"
    return None


def check_ros_args(argv: Sequence[str], where: str = "edgedrive node") -> None:
    """UserError naming the first remap, parameter or params file in ``argv`` (the words after
    the node name, ``--ros-args`` and all) that rcl would refuse."""
    args = list(argv)
    in_ros = not args or args[0] != "--ros-args"  # run_node treats bare words as ROS args too
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            in_ros = True
        elif a == "--":
            in_ros = False
        elif in_ros and a in _VALUE_FLAGS:
            kind = _VALUE_FLAGS[a]
            if i + 1 >= len(args) or args[i + 1] in _VALUE_FLAGS or args[i + 1] == "--ros-args":
                raise UserError(f"{where}: {a} needs {_WANT[kind]} after it")
            value = args[i + 1]
            if kind == "params-file":
                p = Path(value)
                if not p.is_file():
                    why = "is a folder" if p.is_dir() else "not found"
                    raise UserError(
                        f"{where}: --params-file {value}: {why}; expected {_WANT[kind]}"
                    )
            else:
                why = _bad_rule(value)
                if why:
                    raise UserError(f"{where}: {a} {value!r}: {why}; expected {_WANT[kind]}")
            i += 1
        i += 1


_RCL_PARSE = re.compile(
    r"Couldn't parse (remap rule|parameter override rule|params file): '([^']*)'"
    r"|Couldn't parse trailing (\S+) flag"
)


def rcl_error_message(err: BaseException, where: str = "edgedrive node") -> str | None:
    """One line for an ``RCLError`` rcl raised on the ROS arguments, or None when it is about
    something else (then it is not the user's typo)."""
    m = _RCL_PARSE.search(str(err))
    if m is None:
        return None
    if m.group(3):
        flag = m.group(3)
        kind = _VALUE_FLAGS.get(flag)
        return f"{where}: {flag} needs {_WANT[kind] if kind else 'a value'} after it"
    what, arg = m.group(1), m.group(2)
    kind = {"remap rule": "remap", "parameter override rule": "param"}.get(what, "params-file")
    if kind == "params-file":
        return f"{where}: {arg}: rcl could not read it as {_WANT[kind]} (is it YAML?)"
    return f"{where}: {arg!r}: rcl cannot parse this {what}; expected {_WANT[kind]}"
