"""Teleop verbs: ``teleop keyboard`` (the terminal) and ``teleop gamepad`` (Linux evdev)."""

from __future__ import annotations

import argparse
import sys
import time

from edgedrive.cli.common import number, verb
from edgedrive.control.teleop import ON_STOP_CHOICES
from edgedrive.errors import UserError
from edgedrive.ros.velocity import VelocityType

RATE = number(float, 0.0, 1000.0, above=True)
SPEED = number(float, 0.0, 20.0, above=True)


#: ``--cmd-type``'s choices: the nodes' ``cmd_type`` values (:mod:`edgedrive.ros.velocity`,
#: ROS-free), no other spelling.
CMD_TYPE_CHOICES: tuple[str, ...] = tuple(str(k) for k in VelocityType)


def add_cmd_type(
    p: argparse.ArgumentParser, topic: str = "--topic", prefix: str = "", flag: str = "--car"
) -> None:
    """``--cmd-type {twist,twist_stamped,car}`` on ``p``: what ``topic`` carries, beside the
    older ``flag`` (= car); ``prefix`` starts the help (``--ros: ``)."""
    p.add_argument(
        "--cmd-type",
        choices=CMD_TYPE_CHOICES,
        default=None,
        help=f"{prefix}what {topic} carries: twist (geometry_msgs/Twist), twist_stamped "
        "(geometry_msgs/TwistStamped, stamped with the node's clock in base_link: a Create 3 "
        f"on Jazzy, Nav2) or car (edgedrive_msgs/CarCommand; {flag} is the older form) "
        f"(default: twist, or car with {flag})",
    )


def cmd_type_of(a: argparse.Namespace, flag: str = "--car") -> str:
    """``--cmd-type``, else ``car`` with the older ``flag`` (``a.car``), else ``twist``; the two
    given and disagreeing is a UserError naming both."""
    if a.cmd_type and a.car and a.cmd_type != "car":
        raise UserError(f"{flag} and --cmd-type {a.cmd_type} disagree: give --cmd-type only")
    return a.cmd_type or ("car" if a.car else "twist")


def _ros_params(params: dict[str, object]) -> list[str]:
    """``--ros-args -p k:=v ...`` for run_node (bools in ROS's spelling); an empty string is
    left out (rcl cannot parse ``k:=``), so the node's default, also empty, stands."""
    out = ["--ros-args"]
    for k, v in params.items():
        if v == "":
            continue
        text = ("true" if v else "false") if isinstance(v, bool) else str(v)
        out += ["-p", f"{k}:={text}"]
    return out


# -- keyboard ------------------------------------------------------------------------------


def _cmd_keyboard(a: argparse.Namespace) -> int:
    a.cmd_type = cmd_type_of(a)
    if a.ros:
        import threading

        from edgedrive.ros.nodes.teleop_keyboard import TeleopKeyboardNode
        from edgedrive.ros.runner import run_node

        stop = threading.Event()
        params = {
            "topic": a.topic or "",
            "cmd_type": a.cmd_type,
            "rate": a.rate,
            "speed": a.speed,
            "turn": a.turn,
            "max_speed": a.max_speed,
            "max_turn": a.max_turn,
            "key_timeout": a.key_timeout,
            "on_stop": a.on_stop,
            # "" would be left out (the node's default topic would stand): say off
            "estop_topic": a.estop_topic.strip() or "none",
        }
        return run_node(lambda ctx: TeleopKeyboardNode(ctx, stop), _ros_params(params), stop=stop)
    return _keyboard_local(a)


def _keyboard_local(a: argparse.Namespace) -> int:
    """No ROS: show the command the keys make, as a status line."""
    from edgedrive.teleop.keyboard import KeyboardTeleop
    from edgedrive.teleop.terminal import EOF, RawTerminal, Terminated

    core = KeyboardTeleop(a.speed, a.turn, a.max_speed, a.max_turn, a.key_timeout)
    with RawTerminal(0, sigterm=True) as term:
        term.write(core.help_text() + "(no --ros: showing the commands, publishing nothing)\n")
        try:
            while not core.quit:
                k = term.read_key(1.0 / a.rate)
                now = time.monotonic()
                if k is not None:
                    core.key("\x04" if k == EOF else k, now)
                    core.drain(term.read_key, now)
                if a.cmd_type == "car":
                    c = core.car_command(now)
                    shown = f"steering {c.steering:+.2f} throttle {c.throttle:+.2f}"
                else:
                    t = core.twist(now)
                    shown = f"linear {t.linear_x:+.2f} m/s angular {t.angular_z:+.2f} rad/s"
                term.write(f"\r{shown}   ({core.status()})   ")
        except Terminated:
            pass
        term.write("\nstopped (zero command)\n")
    return 0


# -- gamepad -------------------------------------------------------------------------------


def _mapping(a: argparse.Namespace):
    from edgedrive.config import validate
    from edgedrive.teleop.gamepad import GamepadMapping, load_mapping

    m = load_mapping(a.preset, a.mapping)
    over = {
        k: v
        for k, v in (
            ("deadzone", a.deadzone),
            ("max_throttle", a.max_throttle),
            ("deadman", a.deadman),
            ("invert_steering", a.invert_steering or None),
            ("invert_throttle", a.invert_throttle or None),
        )
        if v is not None
    }
    if not over:
        return m
    return validate(GamepadMapping, {**m.model_dump(), **over}, source="the command line")


def _cmd_gamepad(a: argparse.Namespace) -> int:
    from edgedrive.storage.paths import input_file, refuse_url
    from edgedrive.teleop import events

    refuse_url(
        a.record_events,
        "--record-events",
        "the events are written as they come",
        "record to a local file, then upload its folder with `edgedrive storage push DIR URL`",
    )
    if a.replay:  # an s3:// or gs:// recording fetched, hash-checked
        a.replay = str(input_file(a.replay))
    mapping = _mapping(a)  # a bad mapping fails before any device is touched
    a.cmd_type = cmd_type_of(a)
    if not a.device and not a.replay:
        found = events.list_devices()
        if not found:
            print(
                "no gamepad found: no readable event device with axes and buttons under "
                "/dev/input (is it plugged in or paired?)",
                file=sys.stderr,
            )
            return 1
        print("gamepads (--device):")
        for path, name in found:
            print(f"  {path:22s} {name}")
        return 0
    if a.ros:
        from edgedrive.ros.nodes.gamepad import GamepadNode
        from edgedrive.ros.runner import run_node

        params = {
            "preset": a.preset,
            "mapping": a.mapping or "",
            "device": a.device or "",
            "replay": a.replay or "",
            "topic": a.topic or "",
            "cmd_type": a.cmd_type,
            "rate": a.rate,
        }
        if a.deadzone is not None or a.max_throttle is not None or a.deadman:
            raise UserError(
                "with --ros, put deadzone, max_throttle and deadman in a --mapping file"
            )
        return run_node(GamepadNode, _ros_params(params))
    source = events.ReplaySource.from_file(a.replay) if a.replay else events.EvdevSource(a.device)
    return _gamepad_local(a, source, mapping)


def _gamepad_local(a: argparse.Namespace, source, mapping) -> int:
    """No ROS: print the mapped state (--show) or the readings, one line per change."""
    from edgedrive.teleop.events import Recording, save_recording
    from edgedrive.teleop.gamepad import GamepadReader

    record: list | None = [] if a.record_events else None
    reader = GamepadReader(source, mapping, record)
    period = 1.0 / a.rate
    print(f"{source.name}: preset {mapping.name}; Ctrl-C to stop", flush=True)
    last = None
    t0 = source.now()
    try:
        while True:
            inp = reader.poll(period)
            t = inp.stamp
            state = (
                f"steering {inp.steering:+.2f} throttle {inp.throttle:+.2f} "
                f"{'enabled' if inp.enabled else 'DISABLED'}{' brake' if inp.brake else ''}"
            )
            if a.show:
                state = reader.pad.show() + "  | " + state
            if state != last or inp.actions:
                acts = f"  actions: {', '.join(inp.actions)}" if inp.actions else ""
                print(f"t={t:.2f} {state}{acts}", flush=True)
                last = state
            if reader.gone or reader.ended:
                break
            if a.duration and t - t0 >= a.duration:
                break
    except KeyboardInterrupt:
        pass
    finally:
        source.close()
    pad = reader.pad
    print(
        f"{pad.events} events; unmapped codes: "
        + (", ".join(f"{k} x{n}" for k, n in sorted(pad.unmapped.items())) or "none")
        + f"; kernel buffer overflows (SYN_DROPPED): {pad.dropped}"
    )
    if reader.gone:
        print(f"device gone: {reader.gone}: stopped (readings disabled)")
    if record is not None:
        ending = "disconnect" if reader.gone else "end"
        rec = Recording(source.name, dict(source.absinfo), record, ending, {"preset": mapping.name})
        print(f"wrote {save_recording(rec, a.record_events)} ({len(record)} events)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``teleop`` and its verbs to the top-level ``sub``."""
    parent = verb(
        sub,
        "teleop",
        "drive by hand: the terminal keyboard or a gamepad",
        "edgedrive teleop keyboard --ros\n"
        "edgedrive teleop gamepad --preset ps3 --device /dev/input/event5 --show",
    )
    verbs = parent.add_subparsers(dest="teleop_verb", metavar="DEVICE", required=True)
    parent.edgedrive_verbs = verbs

    s = verb(
        verbs,
        "keyboard",
        "teleop_twist_keyboard's keys on this terminal (works over ssh)",
        "edgedrive teleop keyboard --ros\nedgedrive teleop keyboard --ros --car --topic /cmd_car\n"
        "edgedrive teleop keyboard --ros --cmd-type twist_stamped   # a Create 3 on Jazzy\n"
        "edgedrive teleop keyboard --ros --car --topic /teleop   # in front of a pilot node",
        description="u i o / j k l / m , . move, k or any other key stops, q/z w/x e/c change "
        "the speeds, Ctrl-C or Ctrl-D quits. With --ros, publishes geometry_msgs/Twist (or "
        "the --cmd-type given: TwistStamped, or edgedrive_msgs/CarCommand) at --rate Hz; while stopped and on exit (Ctrl-C, "
        "Ctrl-D, SIGTERM, stdin closed) zero commands, or nothing in front of a pilot node "
        "(--on-stop), and the stop held on --estop-topic. No key for --key-timeout s stops "
        "the motion (hold a key down to keep moving). Without --ros it shows the commands only.",
    )
    s.add_argument("--ros", action="store_true", help="publish over ROS 2 (the ros extra)")
    s.add_argument(
        "--topic", default=None, help="command topic (default: /cmd_vel, or /cmd_car for car)"
    )
    s.add_argument("--car", action="store_true", help="send edgedrive_msgs/CarCommand")
    add_cmd_type(s)
    s.add_argument("--rate", type=RATE, default=20.0, help="commands per s")
    s.add_argument("--speed", type=SPEED, default=0.2, help="starting linear speed, m/s")
    s.add_argument("--turn", type=SPEED, default=1.0, help="starting angular speed, rad/s")
    s.add_argument(
        "--max-speed",
        type=SPEED,
        default=1.0,
        help="top linear speed, m/s (= throttle 1 with --car)",
    )
    s.add_argument(
        "--max-turn",
        type=SPEED,
        default=2.0,
        help="top angular speed, rad/s (= full steering with --car)",
    )
    s.add_argument(
        "--key-timeout",
        type=number(float, 0.0, 10.0, above=True),
        default=0.8,
        metavar="SECONDS",
        help="no key for this long stops the motion",
    )
    s.add_argument(
        "--on-stop",
        choices=ON_STOP_CHOICES,
        default="auto",
        help="what --topic gets while stopped and on exit: 'zero' commands (the stop for a "
        "robot driven directly) or 'silent', nothing (a pilot node takes every command on its "
        "teleop input as a live human); auto: silent when --topic's last name is 'teleop'",
    )
    s.add_argument(
        "--estop-topic",
        default="/estop/keyboard",
        metavar="TOPIC",
        help="std_msgs/Bool, True while the keyboard is stopped and on exit (add it to the "
        "pilot node's estop_topics); 'none': off",
    )
    s.set_defaults(func=_cmd_keyboard)

    s = verb(
        verbs,
        "gamepad",
        "a Linux gamepad (evdev): presets ps3, ps4, xbox, f710 or a custom mapping",
        "edgedrive teleop gamepad\n"
        "edgedrive teleop gamepad --preset ps4 --device /dev/input/event5 --show\n"
        "edgedrive teleop gamepad --preset ps3 --device /dev/input/event5 --ros --car",
        description="Without --device (or --replay) lists the gamepads. With one, prints its "
        "readings (steering, throttle, enabled, actions), with --show also every axis and "
        "button as mapped in the canonical SDL order (to check a pad whose axis numbers "
        "differ); with --ros drives through the teleop mux and publishes the command, "
        "sensor_msgs/Joy on joy and the recording actions. Needs the gamepad extra "
        "(python-evdev).",
    )
    s.add_argument(
        "--preset",
        default="ps3",
        choices=["ps3", "ps4", "xbox", "f710", "custom"],
        help="the pad's mapping; custom needs --mapping",
    )
    s.add_argument(
        "--mapping",
        default=None,
        metavar="FILE",
        help="a mapping YAML file (base: PRESET to start from one; docs/teleop_devices.md) "
        "(default: the preset's)",
    )
    s.add_argument("--device", default=None, help="/dev/input/eventN (default: list the gamepads)")
    s.add_argument(
        "--replay",
        default=None,
        metavar="FILE",
        help="replay a recorded event file instead of a device (default: none)",
    )
    s.add_argument("--show", action="store_true", help="print every axis and button as mapped")
    s.add_argument("--ros", action="store_true", help="publish over ROS 2 (the ros extra)")
    s.add_argument(
        "--topic", default=None, help="command topic (default: /cmd_vel, or /cmd_car for car)"
    )
    s.add_argument("--car", action="store_true", help="send edgedrive_msgs/CarCommand")
    add_cmd_type(s)
    s.add_argument("--rate", type=RATE, default=50.0, help="readings per s")
    s.add_argument(
        "--deadzone",
        type=number(float, 0.0, 0.9),
        default=None,
        help="stick travel (fraction) read as centre (default: the mapping's, 0.1 in presets)",
    )
    s.add_argument(
        "--max-throttle",
        type=number(float, 0.0, 1.0),
        default=None,
        help="scales the throttle, 0-1 (default: the mapping's, 1 in presets)",
    )
    s.add_argument(
        "--deadman",
        default=None,
        metavar="BUTTON",
        help="drive only while this canonical button (or trigger) is held, e.g. leftshoulder "
        "(default: the mapping's, none in presets)",
    )
    s.add_argument("--invert-steering", action="store_true", help="flip the steering axis")
    s.add_argument("--invert-throttle", action="store_true", help="flip the throttle axis")
    s.add_argument(
        "--record-events",
        default=None,
        metavar="FILE",
        help="also save every event read as a recording, replayable with --replay (default: none)",
    )
    s.add_argument(
        "--duration",
        type=number(float, 0.0),
        default=0.0,
        metavar="SECONDS",
        help="stop after this long (0: until Ctrl-C or the device goes)",
    )
    s.set_defaults(func=_cmd_gamepad)
