"""``edgedrive up --install-service``: the systemd unit's contents, its Exec lines run through
bash as systemd would run them (with a fake python), install/uninstall with a fake systemctl,
and ``systemd-analyze verify`` on the file. systemd itself is never started."""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from edgedrive.errors import UserError
from edgedrive.ros import service
from edgedrive.ros.service import (
    default_ros_setup,
    install,
    render_unit,
    spec_for,
    uninstall,
)

PROFILE = """\
# A car with a driver: the unit must put the board to neutral after every stop.
stop_topics:
  - {topic: /cmd_car, type: car}
nodes:
  - name: pilot
    node: pilot
    parameters: {model: models/pilot.onnx, output: car}
  - name: car
    node: car_driver
    parameters: {bus: "1", calibration: calib/car.yaml, cmd_timeout: 0.25}
"""


def parse_unit(text: str) -> dict[str, list[str]]:
    """``Section.Key`` -> its values, in order (systemd allows a key more than once)."""
    out: dict[str, list[str]] = {}
    section = ""
    for line in text.splitlines():
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        out.setdefault(f"{section}.{key}", []).append(value)
    return out


def unit_env(unit: dict[str, list[str]]) -> dict[str, str]:
    return dict(v.split("=", 1) for v in unit.get("Service.Environment", []))


@pytest.fixture
def robot(tmp_path: Path) -> dict[str, Path]:
    """A robot's files: a profile with a car driver, a ROS setup.bash that exports what a
    sourced ROS does, a venv whose python is a symlink, a working directory."""
    profile = tmp_path / "my-car.yaml"
    profile.write_text(PROFILE)
    setup = tmp_path / "opt" / "ros" / "humble" / "setup.bash"
    setup.parent.mkdir(parents=True)
    setup.write_text("export AMENT_PREFIX_PATH=/opt/ros/humble\nexport ROS_DISTRO=humble\n")
    venv_bin = tmp_path / "venv" / "bin"
    venv_bin.mkdir(parents=True)
    (venv_bin / "python").symlink_to(sys.executable)
    work = tmp_path / "work"
    work.mkdir()
    return {"profile": profile, "setup": setup, "python": venv_bin / "python", "work": work}


def _spec(robot: dict[str, Path], **kw: object) -> service.ServiceSpec:
    args: dict[str, object] = {
        "ros_setup": str(robot["setup"]),
        "workdir": robot["work"],
        "python": robot["python"],
        "env": {"ROS_DOMAIN_ID": "7", "ROS_LOCALHOST_ONLY": "1", "HOME": "/root"},
    }
    args.update(kw)
    return spec_for(str(robot["profile"]), **args)  # type: ignore[arg-type]


def test_user_unit_contents(robot: dict[str, Path], tmp_path: Path) -> None:
    spec = _spec(robot)
    unit = parse_unit(render_unit(spec))
    assert spec.unit_name == "edgedrive-my-car.service"
    (start,) = unit["Service.ExecStart"]
    argv = shlex.split(start)
    assert argv[:2] == ["/bin/bash", "-c"]
    # The setup file is sourced, then the venv's python (the symlink, not its target) runs up.
    inner = shlex.split(argv[2])
    assert inner[:2] == ["source", str(robot["setup"])]
    assert inner[3:] == [
        "exec",
        str(robot["python"]),
        "-m",
        "edgedrive",
        "up",
        str(robot["profile"]),
    ]
    assert str(Path(sys.executable).resolve()) not in start
    assert unit["Service.WorkingDirectory"] == [str(robot["work"])]
    for path in (inner[1], inner[4], inner[-1], unit["Service.WorkingDirectory"][0]):
        assert Path(path).is_absolute(), path
    assert unit["Service.Restart"] == ["on-failure"]
    assert unit["Service.KillMode"] == ["mixed"]  # SIGTERM to `up` alone: it stops the nodes
    assert float(unit["Service.TimeoutStopSec"][0]) > 5.0  # beyond the profile's grace_s
    assert unit["Install.WantedBy"] == ["default.target"]
    assert "Service.User" not in unit
    env = unit_env(unit)
    assert env["ROS_DOMAIN_ID"] == "7" and env["ROS_LOCALHOST_ONLY"] == "1"
    assert "HOME" not in env  # only the ROS settings travel
    # The car driver's one-shot neutral after every stop: its calibration (made absolute from
    # the working directory, where the driver reads it) and bus; no ROS needed, none sourced.
    (stop,) = unit["Service.ExecStopPost"]
    assert shlex.split(stop) == [
        str(robot["python"]), "-m", "edgedrive", "calibrate", "car",
        str(robot["work"] / "calib" / "car.yaml"), "--neutral", "--bus", "1",
    ]  # fmt: skip


def test_no_driver_no_neutral_and_wheel_ros(robot: dict[str, Path], tmp_path: Path) -> None:
    """A profile without a motor driver of edgedrive's has no ExecStopPost; with the ros
    extra's wheels (no setup file) python runs directly."""
    robot["profile"].write_text(PROFILE.split("  - name: car")[0])
    unit = parse_unit(render_unit(_spec(robot, ros_setup="none")))
    assert "Service.ExecStopPost" not in unit
    assert shlex.split(unit["Service.ExecStart"][0]) == [
        str(robot["python"]), "-m", "edgedrive", "up", str(robot["profile"])
    ]  # fmt: skip


def test_driver_without_calibration_is_refused(robot: dict[str, Path]) -> None:
    robot["profile"].write_text(PROFILE.replace("calibration: calib/car.yaml, ", ""))
    with pytest.raises(UserError, match="node car .* no calibration"):
        _spec(robot)


def test_system_unit(robot: dict[str, Path], tmp_path: Path) -> None:
    unit = parse_unit(render_unit(_spec(robot, scope="system", user="pi")))
    assert unit["Service.User"] == ["pi"]
    assert unit["Install.WantedBy"] == ["multi-user.target"]
    assert unit["Unit.After"] == ["network-online.target"]
    with pytest.raises(UserError, match="--service-user is for a system unit"):
        _spec(robot, user="pi")


def test_exec_lines_run_as_systemd_would(robot: dict[str, Path], tmp_path: Path) -> None:
    """ExecStart and ExecStopPost, split as systemd splits them and run with the unit's
    Environment=: the python sees the sourced ROS, the carried settings and its arguments."""
    seen = tmp_path / "seen.txt"
    fake = tmp_path / "fakevenv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    fake.write_text(
        f'#!/bin/sh\necho "$AMENT_PREFIX_PATH|$ROS_DOMAIN_ID|$PYTHONUNBUFFERED|$*" >> {seen}\n'
    )
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    spec = _spec(robot, python=fake)
    unit = parse_unit(render_unit(spec))
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **unit_env(unit)}
    for line in unit["Service.ExecStart"] + unit["Service.ExecStopPost"]:
        subprocess.run(shlex.split(line), env=env, cwd=robot["work"], check=True, timeout=30)
    start, stop = seen.read_text().splitlines()
    assert start == f"/opt/ros/humble|7|1|-m edgedrive up {robot['profile']}"
    assert (
        stop == f"|7|1|-m edgedrive calibrate car {robot['work']}/calib/car.yaml --neutral --bus 1"
    )


def test_install_then_uninstall(robot: dict[str, Path], tmp_path: Path) -> None:
    calls: list[list[str]] = []
    units = tmp_path / "units"
    spec = _spec(robot)
    said: list[str] = []
    path = install(
        spec, home=tmp_path, units=units, systemctl=lambda a: calls.append(list(a)) or 0,
        out=said.append,
    )  # fmt: skip
    assert path == units / "edgedrive-my-car.service"
    assert parse_unit(path.read_text())["Service.ExecStart"]
    assert calls == [["--user", "daemon-reload"], ["--user", "enable", spec.unit_name]]
    assert any("enable-linger" in s for s in said)  # a user unit needs lingering at boot
    assert any("calibrate car" in s and "--neutral" in s for s in said)
    assert any("calibration) is not there yet" in s for s in said)  # calib/car.yaml is missing
    calls.clear()
    uninstall("my-car", "user", home=tmp_path, units=units, systemctl=lambda a: calls.append(list(a)) or 0, out=said.append)  # fmt: skip
    assert calls == [["--user", "disable", "--now", spec.unit_name], ["--user", "daemon-reload"]]
    assert not path.exists()
    with pytest.raises(UserError, match="no unit"):
        uninstall("my-car", "user", home=tmp_path, units=units, systemctl=None)


def test_unit_lines_refuse_what_systemd_would_expand(robot: dict[str, Path]) -> None:
    spaced = robot["work"].parent / "my work"
    spaced.mkdir()
    with pytest.raises(UserError, match="working directory"):
        render_unit(_spec(robot, workdir=spaced))
    with pytest.raises(UserError, match="ROS_DOMAIN_ID"):
        render_unit(_spec(robot, env={"ROS_DOMAIN_ID": "$HOME"}))
    with pytest.raises(UserError, match="--workdir .*: no such directory"):
        _spec(robot, workdir=robot["work"] / "missing")
    with pytest.raises(UserError, match="--ros-setup"):
        _spec(robot, ros_setup=str(robot["work"] / "missing.bash"))


def test_default_ros_setup(tmp_path: Path) -> None:
    root = tmp_path / "opt" / "tros"
    (root / "humble").mkdir(parents=True)
    (root / "humble" / "setup.bash").write_text("")
    assert default_ros_setup({"ROS_DISTRO": "humble"}, roots=[tmp_path / "x", root]) == (
        root / "humble" / "setup.bash"
    )
    assert default_ros_setup({}, roots=[root]) is None
    ws = tmp_path / "ws" / "install"
    ws.mkdir(parents=True)
    (ws / "setup.bash").write_text("")
    env = {"ROS_DISTRO": "humble", "COLCON_PREFIX_PATH": str(ws)}
    assert default_ros_setup(env, roots=[root]) == ws / "setup.bash"  # the overlay wins


def test_cli_dry_run_prints_and_writes_nothing(
    robot: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    from edgedrive.cli import ros as cli_ros

    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    parser = argparse.ArgumentParser()
    cli_ros.register(parser.add_subparsers())
    a = parser.parse_args(
        ["up", "--install-service", str(robot["profile"]), "--dry-run", "--ros-setup",
         str(robot["setup"]), "--workdir", str(robot["work"])]
    )  # fmt: skip
    assert a.func(a) == 0
    text = capsys.readouterr().out
    assert f"# {tmp_path / 'config' / 'systemd' / 'user' / 'edgedrive-my-car.service'}" in text
    assert f"source {robot['setup']}" in text and "--neutral" in text
    assert not (tmp_path / "config").exists()
    with pytest.raises(SystemExit):  # one of the two
        parser.parse_args(["up", "--install-service", "--uninstall-service", "x"])


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
def test_systemd_analyze_verify(robot: dict[str, Path], tmp_path: Path) -> None:
    """systemd's own parser takes every line (it only warns, so the test reads the warnings);
    a misspelt value is caught, which shows the check works."""
    spec = _spec(robot, python=Path(sys.executable))
    path = tmp_path / spec.unit_name
    path.write_text(render_unit(spec))

    def warnings(p: Path) -> list[str]:
        r = subprocess.run(
            ["systemd-analyze", "verify", str(p)], capture_output=True, text=True, timeout=60
        )
        return [ln for ln in (r.stdout + r.stderr).splitlines() if p.name in ln]

    assert warnings(path) == []
    bad = tmp_path / "edgedrive-bad.service"
    bad.write_text(path.read_text().replace("Restart=on-failure", "Restart=on-falure"))
    assert any("Restart" in w or "restart" in w for w in warnings(bad))


def test_neutral_line_stops_a_board_left_driving(robot: dict[str, Path], tmp_path: Path) -> None:
    """The unit's ExecStopPost, run as systemd would, puts a board that a killed driver left
    at full throttle back to the calibration's neutral (a file-backed simulated PCA9685 that
    outlives its processes, as a real chip holds its last pulse)."""
    from edgedrive.hardware.motors.calibration import load_calibration
    from edgedrive.hardware.motors.pca9685 import PCA9685, open_bus
    from edgedrive.hardware.motors.sim_board import SimBus

    cal_path = robot["work"] / "calib" / "car.yaml"
    cal_path.parent.mkdir()
    subprocess.run(
        [sys.executable, "-m", "edgedrive", "calibrate", "car", str(cal_path), "--set",
         "throttle.stopped=372"],
        check=True, capture_output=True, timeout=120,
    )  # fmt: skip
    cal = load_calibration(cal_path)
    board_file = tmp_path / "board"
    SimBus.create(board_file, [cal.board.address])
    board = PCA9685(open_bus(f"sim:{board_file}", cal.board.address), cal.board.address)
    board.configure(cal.board.frequency_hz)
    board.set_ticks(cal.throttle.channel, cal.throttle.forward)  # the driver's last command
    board.set_ticks(cal.steering.channel, cal.steering.left)
    board.close()
    robot["profile"].write_text(PROFILE.replace('bus: "1"', f'bus: "sim:{board_file}"'))
    unit = parse_unit(render_unit(_spec(robot, python=Path(sys.executable))))
    (stop,) = unit["Service.ExecStopPost"]
    env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), **unit_env(unit)}
    subprocess.run(shlex.split(stop), env=env, cwd=robot["work"], check=True, timeout=120)
    sim = SimBus(board_file)
    assert sim.pulse(cal.board.address, cal.throttle.channel) == cal.throttle.stopped == 372
    assert sim.pulse(cal.board.address, cal.steering.channel) == cal.steering.center


def test_a_real_time_priority_travels_with_its_limit(robot: dict[str, Path]) -> None:
    """EDGEDRIVE_RT_PRIORITY: the nodes ask for SCHED_FIFO; LimitRTPRIO lets User= have it."""
    env = {"ROS_DOMAIN_ID": "7", "EDGEDRIVE_RT_PRIORITY": "20"}
    unit = parse_unit(render_unit(_spec(robot, env=env, scope="system", user="robot")))
    assert unit_env(unit)["EDGEDRIVE_RT_PRIORITY"] == "20"
    assert unit["Service.LimitRTPRIO"] == ["20"]
    assert "Service.LimitRTPRIO" not in parse_unit(render_unit(_spec(robot)))
    user_unit = parse_unit(render_unit(_spec(robot, env=env)))  # limits.conf decides there
    assert unit_env(user_unit)["EDGEDRIVE_RT_PRIORITY"] == "20"
    assert "Service.LimitRTPRIO" not in user_unit
    with pytest.raises(UserError, match="EDGEDRIVE_RT_PRIORITY='urgent': expected a SCHED_FIFO"):
        _spec(robot, env={"EDGEDRIVE_RT_PRIORITY": "urgent"})


def test_a_cpu_latency_request_travels_and_a_bad_one_is_refused_at_install(robot) -> None:
    env = {"EDGEDRIVE_CPU_LATENCY_US": "0"}
    unit = parse_unit(render_unit(_spec(robot, env=env, scope="system")))
    assert unit_env(unit)["EDGEDRIVE_CPU_LATENCY_US"] == "0"
    with pytest.raises(UserError, match="EDGEDRIVE_CPU_LATENCY_US='fast': expected a wake-up"):
        _spec(robot, env={"EDGEDRIVE_CPU_LATENCY_US": "fast"})
