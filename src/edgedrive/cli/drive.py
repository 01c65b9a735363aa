"""``edgedrive drive``: drive a robot from the browser (the simulator, or ROS 2 with --ros)."""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

from edgedrive.cli.common import CONDITION_HELP, SEED_HELP, WORLD_HELP, number, verb
from edgedrive.cli.teleop import add_cmd_type, cmd_type_of
from edgedrive.control.teleop import ON_STOP_CHOICES, silent_on_stop
from edgedrive.errors import UserError

FRACTION_BELOW_ONE = number(float, 0.0, 0.999)


def register(sub: argparse._SubParsersAction) -> None:
    p = verb(
        sub,
        "drive",
        "drive a robot from a browser page: keys, gamepad, touch joystick; record sessions",
        "edgedrive drive --world oval --record-dir runs/teleop\n"
        "edgedrive drive --world test_track --model runs/pilot/pilot.onnx --port 8890\n"
        "edgedrive drive --ros --image-topic /image_raw --record-dir runs/teleop\n"
        "edgedrive drive --ros --car --cmd-topic /teleop --image-topic /camera/image_raw",
        description=(
            "Serve the drive page (http://127.0.0.1:8887 by default): the camera and a top-down "
            "view, DonkeyCar's keys (i/k throttle, j/l steer, space brake, r record), the "
            "browser's Gamepad API, an on-screen joystick, the user / local_angle / local modes "
            "and a max-throttle slider. The page sends a heartbeat every 100 ms; without one "
            "for 0.5 s the robot stops. docs/teleop.md has the details."
        ),
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument("--world", default="oval", help=WORLD_HELP)
    where.add_argument(
        "--ros",
        action="store_true",
        help="drive a ROS 2 robot: commands on --cmd-topic, frames from --image-topic",
    )
    p.add_argument("--robot", default="donkey", help="simulated robot (see `edgedrive worlds`)")
    p.add_argument("--camera", default="donkey_160x120", help="camera profile")
    p.add_argument("--condition", default="nominal", help=CONDITION_HELP)
    p.add_argument("--seed", type=number(int, 0), default=0, help=SEED_HELP)
    p.add_argument("--port", type=number(int, 1, 65535), default=8887, help="TCP port")
    p.add_argument(
        "--host",
        default=None,
        help="address to listen on; anything but loopback is reachable from the network and "
        "prints a warning (default: 127.0.0.1)",
    )
    p.add_argument(
        "--model",
        default=None,
        metavar="PILOT.onnx",
        help="pilot model for the local_angle and local modes (default: none, user mode only)",
    )
    p.add_argument(
        "--record-dir",
        default=None,
        metavar="DIR",
        help="folder of the recorded sessions, one bag each (default: none, recording off)",
    )
    p.add_argument(
        "--auto-record-throttle",
        type=FRACTION_BELOW_ONE,
        default=None,
        metavar="T",
        help="in user mode record only frames with |throttle| > T (DonkeyCar's "
        "AUTO_RECORD_ON_THROTTLE); frames left out are counted (default: off, record all)",
    )
    p.add_argument(
        "--max-throttle",
        type=number(float, 0.0, 1.0),
        default=1.0,
        help="the hard |throttle| limit in [0, 1], in every mode: the page's max-throttle "
        "slider starts here and can only lower it",
    )
    p.add_argument(
        "--ai-throttle-mult",
        type=number(float, 0.0, 5.0),
        default=1.0,
        help="the pilot's throttle is multiplied by this in local mode",
    )
    p.add_argument(
        "--heartbeat-timeout",
        type=number(float, 0.05, 5.0),
        default=0.5,
        help="s without a page message before the robot stops",
    )
    from edgedrive.cli.view import add_view_flags

    add_view_flags(
        p,
        "also serve the simulated drive live to Foxglove on ws://127.0.0.1:8765 (the view "
        "extra; docs/view.md); with --ros, run `edgedrive view` beside it instead",
    )
    p.add_argument("--image-topic", default="/image_raw", help="--ros: camera topic")
    p.add_argument("--cmd-topic", default="/cmd_vel", help="--ros: command topic")
    p.add_argument(
        "--estop-topic",
        default="/estop/web",
        help="--ros: std_msgs/Bool (transient local) True while the robot is stopped for any "
        "reason (no page, heartbeat lapsed, brake, E-stop; the pilot node's estop_topics "
        "listens here); 'none' publishes none",
    )
    p.add_argument(
        "--on-stop",
        choices=ON_STOP_CHOICES,
        default="auto",
        help="--ros: what --cmd-topic gets while the robot is stopped (no page, heartbeat "
        "lapsed, brake, E-stop) and on exit: 'zero' commands (a robot driven directly: the zero "
        "is the stop), or 'silent', nothing (in front of a pilot node, which takes every "
        "command as a live human); auto: silent when --cmd-topic is a pilot's 'teleop' input",
    )
    p.add_argument(
        "--car",
        action="store_true",
        help="--ros: publish edgedrive_msgs/CarCommand (a car) instead of a Twist",
    )
    add_cmd_type(p, "--cmd-topic", "--ros: ")
    p.add_argument(
        "--max-speed",
        type=number(float, 0.0, 20.0, above=True),
        default=0.3,
        help="--ros with a Twist: m/s at full throttle",
    )
    p.add_argument(
        "--max-turn",
        type=number(float, 0.0, 20.0, above=True),
        default=1.5,
        help="--ros with a Twist: rad/s at full steering",
    )
    p.set_defaults(func=_cmd_drive)


def _pilot(model: str | None, camera):
    if model is None:
        return None, False
    from edgedrive.perception.pilot import PilotDriver
    from edgedrive.storage.paths import input_file

    driver = PilotDriver(str(input_file(model)), camera=camera)  # a URL fetched, hash-checked
    return driver, driver.spec.has_throttle is False


def _cmd_drive(a: argparse.Namespace) -> int:
    try:
        import starlette  # noqa: F401
        import uvicorn  # noqa: F401
    except ImportError as err:
        raise UserError(
            f"edgedrive drive needs the web extra ({err}): pip install 'edgedrive[web]'"
        ) from None
    from edgedrive.control.teleop import TeleopMux
    from edgedrive.data.teleop_record import TeleopRecorder
    from edgedrive.sim.record import sigterm_as_interrupt
    from edgedrive.storage.paths import refuse_url
    from edgedrive.web.drive_app import create_app
    from edgedrive.web.drive_session import MAX_MESSAGE_BYTES, DriveSession
    from edgedrive.web.server import LOOPBACK, LOOPBACK_HOSTS, network_warning, uvicorn_server

    refuse_url(
        a.record_dir,
        "--record-dir",
        "the sessions are written into it while you drive",
        "record into a local folder, then upload it with `edgedrive storage push DIR URL`",
    )
    host = a.host or LOOPBACK
    warning = network_warning(host, a.port)
    if warning:
        print(warning, file=sys.stderr)
    view_server = None
    if a.view and a.ros:
        raise UserError(
            "--view with --ros: the robot's topics are on the ROS graph; run `edgedrive view` "
            "beside this (docs/view.md)"
        )
    if a.ros:
        from edgedrive.web.ros_source import RosSource

        silent = silent_on_stop(a.on_stop, a.cmd_topic)
        estop_topic = None if a.estop_topic.lower() == "none" else a.estop_topic
        source = RosSource(
            a.image_topic, a.cmd_topic, cmd_type=cmd_type_of(a), max_speed=a.max_speed,
            max_turn=a.max_turn,
            estop_topic=estop_topic, silent_on_stop=silent,
        )  # fmt: skip
        print(
            f"edgedrive drive: while stopped, {'nothing' if silent else 'zero commands'} on "
            f"{a.cmd_topic} (--on-stop {a.on_stop}); "
            + (f"the stop held on {estop_topic}" if estop_topic else "no stop topic")
        )
        camera = None
    else:
        from edgedrive.web.sources import SimSource

        if a.view:  # the drive also in Foxglove (edgedrive.view.drive), no ROS
            from edgedrive.cli.view import OPEN_HINT
            from edgedrive.view.drive import ViewedSimSource
            from edgedrive.view.server import ViewServer

            view_server = ViewServer(a.view_host or LOOPBACK, a.view_port).start()
            url = view_server.url
            print(f"edgedrive drive: live view on {url}; " + OPEN_HINT.format(url=url))
            source = ViewedSimSource(
                a.world, a.robot, a.camera, a.condition, a.seed, server=view_server
            )
        else:
            source = SimSource(a.world, a.robot, a.camera, a.condition, a.seed)
        camera = source.camera
    pilot, steering_only = _pilot(a.model, camera)
    recorder = None
    if a.record_dir is not None:
        recorder = TeleopRecorder(a.record_dir, auto_record_throttle=a.auto_record_throttle)
    elif a.auto_record_throttle is not None:
        raise UserError("--auto-record-throttle needs --record-dir DIR")
    mux = TeleopMux(
        max_throttle=a.max_throttle,
        ai_throttle_mult=a.ai_throttle_mult,
        heartbeat_timeout_s=a.heartbeat_timeout,
    )
    session = DriveSession(
        source,
        mux,
        pilot=pilot,
        recorder=recorder,
        pilot_steering_only=steering_only,
        throttle_cap=a.max_throttle,
    )
    run_dir = Path(a.record_dir) if a.record_dir else None
    allowed = LOOPBACK_HOSTS if warning is None else None
    app = create_app(session, run_dir=run_dir, allowed_hosts=allowed)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), name="drive-loop", daemon=True)
    loop.start()
    print(f"edgedrive drive: {source.name}; open http://{host}:{a.port}/ (Ctrl-C to stop)")
    # uvicorn stops on SIGINT or SIGTERM and raises the signal again once it has; as an
    # interrupt (not SIGTERM's default, which would end the process on the spot) it reaches the
    # finally below: the robot stops and the open session is closed properly.
    try:
        with sigterm_as_interrupt():
            uvicorn_server(app, host, a.port, ws_max_size=4 * MAX_MESSAGE_BYTES).run()
    except KeyboardInterrupt:
        pass  # Ctrl-C is how this app is left: not an error
    finally:
        stop.set()
        loop.join(timeout=5.0)
        if view_server is not None:  # after the loop: its last step still had a server
            view_server.stop()
        for s in recorder.sessions if recorder else []:
            print(
                f"session {s.name}: {s.frames} frames in {s.path}"
                + (
                    f", {s.skipped_throttle} left out at |throttle| <= {a.auto_record_throttle:g}"
                    if a.auto_record_throttle is not None
                    else ""
                )
                + (f", {s.dropped} messages dropped" if s.dropped else "")
            )
    return 0
