"""Bad ROS arguments to ``edgedrive node`` (issue 28, section 3): a remap without ``:=``, a
parameter with nothing after it, a missing params file are one line naming the argument and
what was expected (edgedrive.ros_args), checked before rclpy; rcl's own parse errors, whose
texts are copied from rcl (Jazzy) below, become the same kind of line."""

from __future__ import annotations

import pytest

from edgedrive.errors import UserError
from edgedrive.ros_args import check_ros_args, rcl_error_message

BAD = [
    (["--ros-args", "-r", "foo"], "-r 'foo': no ':='; expected a remap rule FROM:=TO"),
    (["--ros-args", "-r", ":=x"], "-r ':=x': nothing before ':='"),
    (["--ros-args", "-r", "a:="], "-r 'a:=': nothing after ':='"),
    (["--ros-args", "--remap", "a b:=c"], "--remap 'a b:=c': a space in the name"),
    (["--ros-args", "-p", "model"], "-p 'model': no ':='; expected a parameter NAME:=VALUE"),
    (["--ros-args", "-p", "model:="], "-p 'model:=': nothing after ':='"),
    (["--ros-args", "-r"], "-r needs a remap rule FROM:=TO"),
    (["--ros-args", "-p", "-r", "a:=b"], "-p needs a parameter NAME:=VALUE"),
    (["--ros-args", "--params-file"], "--params-file needs a ROS parameters YAML file"),
    (["-r", "foo"], "-r 'foo': no ':='"),  # run_node adds --ros-args to bare words
]


@pytest.mark.parametrize(("argv", "why"), BAD, ids=[" ".join(a) for a, _ in BAD])
def test_bad_ros_arguments_are_one_line_naming_them(argv, why) -> None:
    with pytest.raises(UserError) as info:
        check_ros_args(argv)
    msg = str(info.value)
    assert msg.startswith("edgedrive node: ") and why in msg and "\n" not in msg, msg


def test_a_missing_or_folder_params_file_is_named(tmp_path) -> None:
    with pytest.raises(UserError, match=r"--params-file .*nope\.yaml: not found; expected a ROS"):
        check_ros_args(["--ros-args", "--params-file", str(tmp_path / "nope.yaml")])
    with pytest.raises(UserError, match="is a folder"):
        check_ros_args(["--ros-args", "--params-file", str(tmp_path)])


def test_good_arguments_pass(tmp_path) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("line_follower:\n  ros__parameters: {image_timeout: 0.5}\n")
    check_ros_args([])
    check_ros_args(
        ["--ros-args", "-r", "image_raw:=/camera/image_raw", "-r", "__ns:=/robot1",
         "-p", "model:=runs/demo/model/model.int8.onnx", "-p", "image_timeout:=5",
         "--params-file", str(params), "--log-level", "debug", "-r", "line_follower:cmd_vel:=/x"]
    )  # fmt: skip
    check_ros_args(["--ros-args", "-p", "a:=1", "--", "-r", "not-ros"])  # after --: not ROS


# What rcl says (rclpy's RCLError text, as `edgedrive node line_follower --ros-args ...` showed
# it on this machine's Jazzy rclpy).
RCL_TEXTS = [
    (
        "failed to initialize rcl: Couldn't parse remap rule: '-r foo'. Error: Expected lexeme "
        "type (19) not found, search ended at index 3, at /project/src/rcl/lexer_lookahead.c:239",
        "'-r foo': rcl cannot parse this remap rule; expected a remap rule FROM:=TO",
    ),
    (
        "failed to initialize rcl: Couldn't parse parameter override rule: '-p model'. Error: "
        "Expected lexeme type (22) not found",
        "'-p model': rcl cannot parse this parameter override rule; expected a parameter",
    ),
    (
        "failed to initialize rcl: Couldn't parse params file: '--params-file /x.yaml'. Error: "
        "Error opening YAML file, at /project/src/parser.c:271",
        "--params-file /x.yaml: rcl could not read it as a ROS parameters YAML file",
    ),
    (
        "failed to initialize rcl: Couldn't parse trailing -r flag. No remap rule found., at "
        "/project/src/rcl/arguments.c:384",
        "-r needs a remap rule FROM:=TO (e.g.",
    ),
]


@pytest.mark.parametrize(("text", "line"), RCL_TEXTS, ids=["remap", "param", "file", "trailing"])
def test_rcl_parse_errors_become_one_line(text, line) -> None:
    msg = rcl_error_message(RuntimeError(text))
    assert msg is not None and line in msg and "/project/src" not in msg, msg


def test_other_rcl_errors_are_not_taken_for_the_users() -> None:
    assert rcl_error_message(RuntimeError("failed to create node: rcl_node_init failed")) is None


def test_every_node_has_a_help_listing_its_parameters(capsys) -> None:
    """`edgedrive node NAME --help` crashed with UnknownROSArgsError; it lists each parameter's
    type, default and range, read from the node class (no ROS started)."""
    pytest.importorskip("rclpy")
    from edgedrive.cli import main
    from edgedrive.ros.nodes import NODES, resolve

    for name in NODES:
        assert main(["node", name, "--help"]) == 0, name
        out = capsys.readouterr().out
        assert out.startswith(f"edgedrive node {name}: "), out[:200]
        for key in resolve(name).defaults:
            assert f"  {key} " in out, (name, key)
    assert main(["node", "line_follower", "-h"]) == 0
    out = capsys.readouterr().out
    assert "image_timeout" in out and "default 0.25, range [0.01, 10] s" in out


def test_a_bad_remap_given_to_a_node_is_one_line_before_ros_starts(tmp_path, capsys) -> None:
    pytest.importorskip("rclpy")
    from edgedrive.cli import main

    assert main(["node", "line_follower", "--ros-args", "-r", "image_raw"]) == 1
    err = capsys.readouterr().err
    assert "-r 'image_raw': no ':='" in err and "Traceback" not in err
    missing = tmp_path / "nope.yaml"
    assert main(["node", "line_follower", "--ros-args", "--params-file", str(missing)]) == 1
    assert f"--params-file {missing}: not found" in capsys.readouterr().err
