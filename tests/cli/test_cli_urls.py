"""Every path a verb takes or writes may be an s3:// URL (docs/scaling.md, "Object storage"):
the verb works, or exits 1 with one line naming the URL (and, for a path that must stay local,
the way out), never a mangled "s3:/bucket: file not found". Against a moto server on
127.0.0.1; the client library is not mocked.

The tables below classify every string argument of every verb. A new verb or argument that
they do not classify fails :func:`test_every_string_argument_is_classified`, so the rule holds
for verbs added later.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import pytest

pytest.importorskip("s3fs")
pytest.importorskip("moto")

from test_cli_help import leaf_parsers  # noqa: E402

from edgedrive.cli import build_parser, main  # noqa: E402
from edgedrive.storage import remote  # noqa: E402
from edgedrive.storage.transfer import upload_tree  # noqa: E402
from storage_servers import MotoS3, s3_env  # noqa: E402

# Kinds of path argument:
#   in       read: a URL is fetched (a missing object is a clear error naming it)
#   out      written once at the end: staged, uploaded (a missing bucket is refused first)
#   refused  written in place or continuously: refused, naming the URL and `storage push`
#   local    the local side of a transfer (storage push/pull): a URL there is an error
#   gap      not wired yet (the owner named in GAPS); xfail(strict) until it is
PATHS: dict[str, dict[str, str]] = {
    "demo": {"--out": "out", "--world": "in", "--eval-world": "in"},
    "sim": {"--world": "in", "--out": "out"},
    "world from-photos": {"photos": "in", "--out": "out"},
    "world marker": {"--out": "refused"},
    "record": {"--config": "in", "--world": "in", "--robot": "in", "--camera": "in",
               "--out": "out"},
    "drive": {"--world": "in", "--robot": "in", "--camera": "in", "--model": "in",
              "--record-dir": "refused"},
    "teleop gamepad": {"--mapping": "in", "--replay": "in", "--record-events": "refused"},
    "bag info": {"bag": "in"},
    "bag recover": {"bag": "in", "--out": "out"},
    "dataset build": {"bags": "in", "--out": "out"},
    "dataset import": {"sources": "in", "--out": "out"},
    "dataset export": {"path": "in", "--out": "out"},
    "dataset exclude": {"path": "refused", "--preview": "out"},
    "dataset include": {"path": "refused"},
    "dataset info": {"path": "in"},
    "dataset preview": {"path": "in", "--out": "out"},
    "dataset validate": {"path": "in"},
    "label": {"source": "in", "--out": "refused", "--model": "in"},
    "train line": {"--data": "in", "--out": "out", "--config": "in", "--weights": "in"},
    "train pilot": {"--data": "in", "--out": "out", "--config": "in", "--weights": "in"},
    "train pilot-dagger": {"--data": "in", "--model": "in", "--config": "in", "--world": "in",
                           "--eval-world": "in", "--robot": "in", "--camera": "in",
                           "--out": "out"},
    "train signs": {"--data": "in", "--out": "out", "--config": "in"},
    "export line": {"--checkpoint": "in", "--out": "out", "--data": "in"},
    "export pilot": {"--run": "in", "--out": "out"},
    "export signs": {"--checkpoint": "in", "--out": "out", "--data": "in"},
    "eval line": {"--world": "in", "--model": "in", "--out": "out", "--data": "in", "--camera": "in"},
    "check robot": {"profile": "in"},
    "eval pilot": {"--model": "in", "--world": "in", "--robot": "in", "--camera": "in",
                   "--out": "out", "--data": "in"},
    "eval signs": {"--model": "in", "--data": "in", "--world": "in", "--out": "out",
                   "--config": "in"},
    "check model": {"model": "in"},
    "check pilot": {"--model": "in", "--bag": "in", "--out": "out", "--config": "in"},
    "detect": {"inputs": "in", "--model": "in", "--out": "out", "--config": "in"},
    "up": {"profile": "in", "--ros-setup": "local", "--workdir": "local"},
    "camera list": {"--dev": "local"},
    "view": {"--layout": "refused", "--world": "in", "--camera": "in",
             "--collision-profile": "in"},
    "camera test": {"source": "local", "--save": "local"},
    "calibrate car": {"file": "refused"},
    "calibrate diff": {"file": "refused"},
    "calibrate camera": {"source": "in", "--base": "in", "--out": "refused",
                         "--camera-info": "refused", "--residuals": "refused"},
    "calibrate mount": {"source": "in", "--profile": "in", "--out": "refused"},
    "calibrate board": {"--out": "refused"},
    "storage push": {"folder": "local", "url": "out"},
    "storage pull": {"url": "in", "folder": "local"},
    "storage ls": {"url": "in"},
}  # fmt: skip

#: Who wires a gap (reported, and the docs' table says "not yet"): by verb or by argument.
#: None left; a new gap names its owner here.
GAPS: dict[str, str] = {}

#: String arguments that name no file: topics, hosts, names, lists of numbers.
NOT_PATHS: dict[str, set[str]] = {
    "demo": {"--laps", "--jobs", "--seed"},
    "sim": {"--laps", "--condition", "--seed", "--view-host", "--view-port", "--view-speed",
            "--view-wait"},
    "world from-photos": {"--marker", "--tape-color", "--tape-width", "--name", "--resolution",
                          "--spacing", "--max-m-per-px", "--margin"},
    "world marker": {"--size", "--id", "--dict", "--dpi"},
    "record": {"--duration", "--condition", "--seed", "--jpeg-quality", "--image-topic",
               "--cmd-topic", "--chunk-seconds", "--max-bag-duration", "--max-bag-size",
               "--scan-topic", "--odom-topic", "--ros", "--episodes", "--episode-conditions",
               "--jobs", "--ray-address"},
    "drive": {"--view-host", "--view-port", "--condition", "--seed", "--port", "--host", "--auto-record-throttle",
              "--max-throttle", "--ai-throttle-mult", "--heartbeat-timeout", "--image-topic",
              "--cmd-topic", "--max-speed", "--max-turn", "--estop-topic"},
    "teleop keyboard": {"--topic", "--rate", "--speed", "--turn", "--max-speed", "--max-turn",
                        "--key-timeout", "--estop-topic"},
    "teleop gamepad": {"--device", "--topic", "--rate", "--deadzone", "--max-throttle",
                       "--deadman", "--duration"},
    "dataset build": {"--every", "--val-fraction", "--val-session", "--image-topic",
                      "--cmd-topic", "--jobs", "--ray-address"},
    "dataset import": {"--val-fraction"},
    "dataset export": {"--split"},
    "dataset exclude": {"--session", "--from", "--to", "--reason"},
    "dataset include": {"exclusion", "--reason"},
    "dataset preview": {"-n", "--split"},
    "label": {"--keep", "--port", "--host", "--allow-host", "--ros", "--ros-domain",
              "--val-fraction", "--val-session", "--train-session"},
    "train line": {"--model", "--epochs", "--batch-size", "--lr", "--workers", "--seed",
                   "--device"},
    "train pilot": {"--epochs", "--batch-size", "--lr", "--patience", "--min-delta", "--camera",
                    "--seed", "--device", "--dagger"},
    "train pilot-dagger": {"--iterations", "--arch", "--epochs", "--condition", "--seeds",
                           "--rollout-laps", "--every", "--eval-condition", "--eval-laps",
                           "--train-conditions", "--speed", "--take-over", "--hand-back",
                           "--hand-back-time", "--throttle-value", "--throttle-max",
                           "--throttle-min", "--jobs"},
    "train signs": {"--time-budget", "--epochs", "--batch-size", "--lr", "--conf", "--threads",
                    "--device", "--seed", "--box-steps", "--classifier-steps", "--max-train-s"},
    "export line": {"--opset"},
    "eval line": {"--split", "--threshold", "--worst", "--laps", "--conditions", "--controller", "--seed", "--jobs",
                  "--ray-address", "--require"},
    "eval pilot": {"--condition", "--laps", "--seeds", "--speed", "--take-over", "--hand-back",
                   "--hand-back-time", "--throttle-value", "--throttle-max", "--throttle-min",
                   "--jobs", "--ray-address", "--require", "--split", "--window", "--worst"},
    "eval signs": {"--conf", "--threads", "--duration", "--expect", "--detect-every",
                   "--sign-profile", "--seed", "--jobs", "--ray-address", "--require"},
    "check model": {"--threads"},
    "up": {"--service-user", "-p", "--view-host", "--view-port"},
    "check robot": {"--dry-run-timeout", "--intrinsics-tolerance", "--rate-fraction",
                    "--stamp-tolerance", "--threads", "--timeout", "--topic", "-p"},
    "view": {"--host", "--port", "--ros-args"},
    "camera test": {"--fps", "--frames", "--height", "--rate", "--seconds", "--timeout", "--width"},
    "calibrate car": {"--bus", "--set"},
    "calibrate diff": {"--bus", "--set"},
    "calibrate camera": {"--squares", "--square", "--marker", "--name", "--image-topic",
                         "--every", "--max-frames", "--max-blur", "--min-change"},
    "calibrate mount": {"--squares", "--square", "--marker", "--board-x", "--board-y",
                        "--board-yaw", "--thickness", "--frames", "--image-topic"},
    "calibrate board": {"--squares", "--square", "--marker", "--dpi"},
    "check pilot": {"--image-topic", "--cmd-topic", "--threads", "--deadband",
                    "--min-sign-agreement", "--min-gain", "--max-gain", "--max-lag",
                    "--max-lead", "--max-rms", "--max-latency-p95-ms", "--max-angular",
                    "--max-linear"},
    "detect": {"--conf", "--topic", "--every", "--fps", "--threads"},
    "node": {"name", "ros_args"},
}  # fmt: skip

LEAVES = {" ".join(path): p for path, p in leaf_parsers(build_parser())}


def _name(action: argparse.Action) -> str:
    return action.option_strings[0] if action.option_strings else action.dest


def string_arguments(parser: argparse.ArgumentParser) -> set[str]:
    """The arguments that take a value with no fixed choices (what could name a file)."""
    out = set()
    for a in parser._actions:
        if a.nargs == 0 or a.choices is not None or isinstance(a, argparse._HelpAction):
            continue
        out.add(_name(a))
    return out


def test_every_string_argument_is_classified() -> None:
    unknown, stale = [], []
    for verb, parser in LEAVES.items():
        args = string_arguments(parser)
        known = set(PATHS.get(verb, {})) | NOT_PATHS.get(verb, set())
        unknown += [f"{verb} {a}" for a in sorted(args - known)]
        stale += [f"{verb} {a}" for a in sorted(known - args)]
    assert not unknown, f"classify in PATHS (a path) or NOT_PATHS: {unknown}"
    assert not stale, f"no longer arguments of their verb: {stale}"
    assert not set(PATHS) - set(LEAVES), set(PATHS) - set(LEAVES)
    for verb, args in PATHS.items():
        for arg, kind in args.items():
            assert kind in ("in", "out", "refused", "local", "gap"), (verb, arg, kind)
            if kind == "gap":
                assert verb in GAPS or arg in GAPS, f"{verb} {arg}: name its owner in GAPS"


@pytest.fixture(scope="module")
def server():
    srv = MotoS3()
    srv.start()
    srv.make_bucket("urls")
    yield srv
    srv.stop()


@pytest.fixture
def bucket(server, monkeypatch, tmp_path):
    s3_env(monkeypatch, server.endpoint, tmp_path)
    monkeypatch.chdir(tmp_path)  # default outputs (runs/...) land in the test's folder
    return "s3://urls"


def _required(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [a for a in parser._actions if a.required or (not a.option_strings and a.nargs != "?")]


#: A value for a required argument that is not the one under test and names no path.
FILLERS = {
    "--marker": "aruco:0.15",
    "format": "xy",
    "exclusion": "x1",
    "name": "line_follower",
    "ros_args": "--ros-args",
    "--squares": "9x6",  # calibrate camera|mount: a board, not a path
    "--square": "0.025",
    "--board-x": "0.4",
}


def argv_for(verb: str, arg: str, url: str, tmp: Path) -> list[str]:
    """``verb`` with ``arg`` set to ``url`` and every other required argument a plain value
    (a local path that does not exist, for the paths)."""
    parser = LEAVES[verb]
    argv = verb.split()
    rest: list[str] = []  # a REMAINDER positional (ROS arguments) takes everything after it
    given = False
    for a in _required(parser) + [x for x in parser._actions if _name(x) == arg]:
        name = _name(a)
        if name == arg:
            if given:
                continue
            value, given = url, True
        elif name in FILLERS:
            value = FILLERS[name]
        else:
            value = str(tmp / "local" / name.strip("-"))
        if a.nargs == argparse.REMAINDER:
            rest.append(value)
        else:
            argv += [name, value] if a.option_strings else [value]
    argv += rest
    if verb == "label" and arg != "source":
        argv.append(str(tmp / "local" / "source"))  # SOURCE or --ros: one of them
    if verb == "eval signs" and arg not in ("--data", "--world"):
        argv += ["--world", "oval"]  # offline or closed loop: one of them
    return argv


#: What a file argument's name ends with (a world is a file by its suffix, a preview a PNG).
SUFFIX = {
    "--config": ".yaml",
    "--mapping": ".yaml",
    "--world": ".yaml",
    "--eval-world": ".yaml",
    "--replay": ".json",
    "--model": ".onnx",
    "model": ".onnx",
    "--weights": ".pth",
    "profile": ".yaml",
    "--preview": ".png",
}

#: (verb, argument) pairs whose URL case needs real data first; the round trip below has each.
ROUND_TRIP_ONLY = {("dataset exclude", "--preview")}  # needs a dataset with frames to exclude

CASES = [
    (v, a, k) for v, args in PATHS.items() for a, k in args.items() if (v, a) not in ROUND_TRIP_ONLY
]


@pytest.mark.parametrize(("verb", "arg", "kind"), CASES, ids=[f"{v} {a}" for v, a, _ in CASES])
def test_a_url_is_used_or_refused_in_one_clear_line(bucket, tmp_path, capsys, verb, arg, kind):
    slug = (verb.replace(" ", "-") + "-" + arg.strip("-")).lower()
    # An input names a missing object in a bucket that exists; an output a missing bucket.
    url = f"{bucket}/missing/{slug}" if kind in ("in", "local") else f"s3://no-such-{slug}/x"
    url += SUFFIX.get(arg, "") if verb != "dataset preview" else ".png"
    if verb == "dataset exclude" and arg == "path":
        argv = ["dataset", "exclude", url, "--session", "s", "--reason", "r"]
    else:
        argv = argv_for(verb, arg, url, tmp_path)
    code = main(argv)
    err = capsys.readouterr().err.strip()
    if kind == "gap":  # strict: a gap that names its URL clearly is wired now
        if code == 1 and url in err and url.replace("://", ":/", 1) not in err:
            pytest.fail(f"{verb} {arg} names {url} now: classify it as in/out/refused")
        pytest.xfail(f"not wired yet: {GAPS.get(verb) or GAPS[arg]}")
    lines = [line for line in err.splitlines() if "error" in line]
    assert code == 1, f"{argv}: exit {code}, stderr: {err}"
    assert len(lines) == 1 and "Traceback" not in err, err
    line = lines[0]
    if kind == "local":
        assert url in line or "local" in line.lower(), line
        return
    # Another required argument (a local placeholder that does not exist) may fail first: the
    # error then names it; the round trips below use each URL for real.
    placeholder = str(tmp_path / "local")
    assert url in line or placeholder in line, f"{argv}: names neither {url} nor a path: {line}"
    assert url.replace("://", ":/", 1) not in line, line  # never taken for a local path
    if kind == "refused":
        assert "local path" in line and "edgedrive storage push" in line, line


def test_cheap_verbs_round_trip_through_the_bucket(bucket, tmp_path, capsys) -> None:
    """bag info and recover on an uploaded bag; dataset build into shards, then info, validate,
    preview and export from them; check model and detect-free reads of a model URL."""
    bag = tmp_path / "bags" / "oval1"
    assert main(["record", "--world", "oval", "--duration", "2", "--out", str(bag)]) == 0
    upload_tree(bag, f"{bucket}/bags/oval1")
    capsys.readouterr()
    assert main(["bag", "info", f"{bucket}/bags/oval1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{bucket}/bags/oval1: ") and "/image_raw" in out
    assert main(["bag", "recover", f"{bucket}/bags/oval1"]) == 0  # beside it, in the bucket
    assert f"recovered into {bucket}/bags/oval1_recovered" in capsys.readouterr().out
    loc = remote(f"{bucket}/bags/oval1_recovered")
    assert loc.fs.exists(loc.child(".edgedrive-upload.json").path)

    ds = f"{bucket}/ds/line"
    assert main(["dataset", "build", f"{bucket}/bags/oval1", "--out", ds]) == 0
    capsys.readouterr()
    assert main(["dataset", "info", ds]) == 0
    assert "oval1" in capsys.readouterr().out
    assert main(["dataset", "validate", ds]) == 0
    assert main(["dataset", "preview", ds, "--out", f"{bucket}/previews/p/sheet.png"]) == 0
    png = remote(f"{bucket}/previews/p/sheet.png")
    assert png.fs.cat_file(png.path)[:4] == b"\x89PNG"
    assert main(["dataset", "export", "xy", ds, "--out", f"{bucket}/exports/xy"]) == 0
    exported = remote(f"{bucket}/exports/xy")
    assert any(n.endswith(".jpg") for n in exported.fs.find(exported.path))
    # The exported folder is an upload: it reads back as an xy_ folder.
    assert main(["dataset", "validate", f"{bucket}/exports/xy", "--format", "xy"]) == 0
    capsys.readouterr()
    # Read-only looks at exclusions work on the URL; a change is refused in one line.
    assert main(["dataset", "exclude", ds, "--list"]) == 0
    assert "no exclusions in force" in capsys.readouterr().out
    assert main(["dataset", "exclude", ds, "--session", "oval1", "--reason", "r"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and ds in err and "edgedrive storage push" in err
    # A local dataset's exclusion preview goes to the bucket.
    local_ds = tmp_path / "ds_local"
    assert main(["dataset", "build", str(bag), "--out", str(local_ds)]) == 0
    preview = f"{bucket}/previews/exclude/x.png"
    argv = ["dataset", "exclude", str(local_ds), "--session", "oval1", "--reason", "r"]
    assert main([*argv, "--dry-run", "--preview", preview]) == 0
    png = remote(preview)
    assert png.fs.cat_file(png.path)[:4] == b"\x89PNG"

    from pilot_models import line_pilot

    (tmp_path / "m").mkdir()
    line_pilot(tmp_path / "m" / "pilot.onnx")
    upload_tree(tmp_path / "m", f"{bucket}/models/m")
    assert main(["check", "model", f"{bucket}/models/m/pilot.onnx"]) == 0
    assert "no self-check reference stored" in capsys.readouterr().out
    assert not list((tmp_path / "cache").glob("staging/*"))
    shutil.rmtree(tmp_path / "bags")


def test_a_remote_output_is_checked_before_the_work(bucket, tmp_path, capsys) -> None:
    """sim and demo refuse a missing bucket before they drive a metre."""
    for argv in (["sim", "--laps", "1"], ["demo", "--quick"]):
        assert main([*argv, "--out", "s3://no-such-bucket-here/run"]) == 1
        err = capsys.readouterr().err
        assert "s3://no-such-bucket-here/run" in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists()


def _upload_profiles(tmp_path: Path, url: str) -> None:
    """A car (the Donkey renamed) and an 80x60 camera, as an upload folder at ``url``."""
    import yaml

    from edgedrive.camera import CAMERA_DIR
    from edgedrive.ros.launch import builtin_profiles
    from edgedrive.sim.robots import load_robot

    folder = tmp_path / "profiles"
    folder.mkdir()
    car = {**load_robot("donkey").model_dump(), "name": "bucket_car"}
    (folder / "car.yaml").write_text(yaml.safe_dump(car))
    cam = yaml.safe_load((CAMERA_DIR / "donkey_160x120.yaml").read_text())
    cam.update(name="bucket_cam", width=80, height=60, fx=47.5, fy=47.5)
    (folder / "cam.yaml").write_text(yaml.safe_dump(cam))
    shutil.copyfile(builtin_profiles()["pilot"], folder / "launch.yaml")
    upload_tree(folder, url)


def test_robot_camera_and_launch_profile_urls_are_fetched(bucket, tmp_path, capsys) -> None:
    """record --robot/--camera s3://...: the bag holds the bucket's camera (80x60 frames) and
    car (its commands on the car topic); `up`'s profile loader reads a profile from the bucket;
    a built-in name still wins over a file of that name."""
    from edgedrive.camera import load_camera
    from edgedrive.data.bag.reader import bag_info, read_bag
    from edgedrive.ros.launch import load_profile
    from edgedrive.sim.robots import load_robot

    url = f"{bucket}/profiles/p1"
    _upload_profiles(tmp_path, url)
    assert load_robot(f"{url}/car.yaml").name == "bucket_car"
    assert load_camera(f"{url}/cam.yaml").width == 80
    bag = tmp_path / "bags" / "car1"
    argv = ["record", "--world", "oval", "--robot", f"{url}/car.yaml", "--camera",
            f"{url}/cam.yaml", "--duration", "1", "--out", str(bag)]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    frames = [m.msg.data.shape for m in read_bag(bag, topics=["/image_raw/compressed"])]
    assert frames and set(frames) == {(60, 80, 3)}
    topics = bag_info(bag)["topics"]
    assert topics["/cmd_car"]["count"] > 0, topics  # a car's commands: the bucket's robot

    name, profile = load_profile(f"{url}/launch.yaml")
    _, builtin = load_profile("pilot")
    assert name == "launch" and profile == builtin
    (tmp_path / "donkey").write_text("not: a robot\n")  # tmp_path is the working folder
    assert load_robot("donkey").name == "donkey"


def test_weights_url_is_fetched_and_still_read_weights_only(bucket, tmp_path, capsys) -> None:
    """--weights s3://... becomes the cached local file; a missing local file is one clear
    line; the ResNet18 loaders of both trainers refuse a pickle that would run code."""
    import pickle

    import torch

    from edgedrive.cli.weights import with_local_weights
    from edgedrive.learn.configs import TrainLineConfig
    from edgedrive.learn.models import build_model
    from edgedrive.learn.pilot.models import ResNet18Pilot

    (tmp_path / "w").mkdir()
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, tmp_path / "w" / "r18.pth")
    upload_tree(tmp_path / "w", f"{bucket}/weights/w")
    cfg = with_local_weights(TrainLineConfig(weights=f"{bucket}/weights/w/r18.pth"))
    local = Path(cfg.weights)
    assert local.is_file() and local.read_bytes() == (tmp_path / "w" / "r18.pth").read_bytes()

    missing = tmp_path / "none.pth"
    argv = ["train", "line", "--model", "resnet18", "--weights", str(missing), "--data",
            str(tmp_path / "ds"), "--out", str(tmp_path / "run")]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(missing) in err and "not found" in err, err

    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (Path.touch, (marker,))

    evil = tmp_path / "evil.pth"
    evil.write_bytes(pickle.dumps({"conv1.weight": Evil()}))
    for load in (lambda: build_model("resnet18", weights=evil), lambda: ResNet18Pilot(2, evil)):
        with pytest.raises(pickle.UnpicklingError):
            load()
        assert not marker.exists()


def test_dagger_reads_urls_and_uploads_its_run(bucket, tmp_path, capsys) -> None:
    """train pilot-dagger with its model, robot, camera and world from the bucket and --out a
    URL: one evaluation round, staged locally, uploaded with its manifest, the stage gone."""
    import json

    from edgedrive.sim.world import builtin_world_path
    from pilot_models import line_pilot

    url = f"{bucket}/profiles/p2"
    _upload_profiles(tmp_path, url)
    (tmp_path / "m").mkdir()
    line_pilot(tmp_path / "m" / "line.onnx", throttle=0.12, gain=3.0)
    shutil.copyfile(builtin_world_path("oval"), tmp_path / "m" / "oval.yaml")
    upload_tree(tmp_path / "m", f"{bucket}/models/dg")
    out = f"{bucket}/runs/dagger"
    argv = ["train", "pilot-dagger", "--model", f"{bucket}/models/dg/line.onnx",
            "--iterations", "0", "--eval-world", f"{bucket}/models/dg/oval.yaml",
            "--eval-laps", "1", "--robot", f"{url}/car.yaml", "--camera",
            f"{url}/cam.yaml", "--jobs", "1", "--out", out]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    assert "iteration 0: autonomy" in capsys.readouterr().out
    run = remote(out)
    rows = json.loads(run.fs.cat_file(run.child("dagger.json").path))["iterations"]
    assert len(rows) == 1 and rows[0]["laps_target"] == 1
    names = {n.rsplit("/", 1)[-1] for n in run.fs.find(run.path)}
    assert {".edgedrive-upload.json", "dagger.md", "report.json"} <= names, names
    assert not list((tmp_path / "cache").glob("staging/*"))
