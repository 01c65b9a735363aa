"""Start a launch profile with the robot: a systemd unit for ``edgedrive up PROFILE``.

``edgedrive up --install-service PROFILE`` writes ``edgedrive-<profile>.service`` as a user
unit (``~/.config/systemd/user``, started at boot once ``loginctl enable-linger`` is on) or a
system unit (``/etc/systemd/system``, ``--system``, run as ``User=``). The unit

- runs ``edgedrive up`` with the Python that installed it (the venv's, never the one its
  symlink points to, which would lose the venv), in an absolute working directory (profiles
  name models by relative paths);
- sources a system ROS 2's ``setup.bash`` first (``/opt/ros/$ROS_DISTRO`` or a workspace's
  ``install/setup.bash``, which chains its underlay) through ``/bin/bash -c``, since systemd
  reads no shell files, and carries the shell's ROS settings (domain, RMW, discovery) as
  ``Environment=`` lines;
- restarts on failure (``edgedrive up`` exits 1 when a node died), stops by SIGTERM to
  ``edgedrive up`` alone (``KillMode=mixed``: it stops its nodes, each with its own stop),
  and after every stop, failure or kill runs each motor driver's one-shot neutral
  (``edgedrive calibrate car|diff CALIBRATION --neutral``, the node's calibration file and
  bus): a PCA9685 holds its last pulse when its process dies. It needs no ROS, so it runs
  without the setup file.

Nothing here imports ROS or runs systemd unless asked: :func:`render_unit` is plain text, and
:func:`install`/:func:`uninstall` take the ``systemctl`` runner as a parameter.
"""

from __future__ import annotations

import getpass
import os
import re
import shutil
import subprocess
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from edgedrive.errors import UserError
from edgedrive.ros.realtime import LATENCY_VAR, RT_VAR, requested_latency, requested_priority

Scope = Literal["user", "system"]

#: Nodes that drive a board -> the ``edgedrive calibrate`` kind whose ``--neutral`` stops it
#: (the same set as edgedrive.hardware.motors.neutral, which imports the bus library).
DRIVER_NODES = {
    "car_driver": "car",
    "diff_driver": "diff",
    "edgedrive.ros.nodes.car_driver:CarDriverNode": "car",
    "edgedrive.ros.nodes.diff_driver:DiffDriverNode": "diff",
}
#: The shell's variables a unit carries: the DDS domain, the RMW and how far discovery reaches
#: (a TurtleBot 4's discovery server, a PC's peers), and the DDS vendors' own files.
CARRIED_ENV = (
    "ROS_DOMAIN_ID",
    "RMW_IMPLEMENTATION",
    "ROS_LOCALHOST_ONLY",
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
    "ROS_STATIC_PEERS",
    "ROS_DISCOVERY_SERVER",
    "ROS_SUPER_CLIENT",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "FASTDDS_DEFAULT_PROFILES_FILE",
    "CYCLONEDDS_URI",
    "EDGEDRIVE_DDS_PROFILE",
    RT_VAR,
    LATENCY_VAR,
)
SYSTEM_UNIT_DIR = Path("/etc/systemd/system")
#: systemd's extra stop time beyond the profile's grace_s (s): the neutral runs after it.
STOP_MARGIN_S = 10.0
RESTART_SEC = 2.0
# systemd expands $ and % and splits on spaces and quotes; a path or value with any of these
# (or a shell character, since the command also goes through bash) is refused, not escaped.
_SAFE = re.compile(r"^[A-Za-z0-9_@+=:,./-]*$")
_UNIT_NAME = re.compile(r"^[A-Za-z0-9_.-]+$")


def _check_safe(what: str, value: str) -> str:
    if not _SAFE.match(value):
        raise UserError(
            f"{what} {value!r}: a systemd unit line cannot carry spaces, quotes, $, %, ~ or "
            "shell characters here; use a path of letters, digits and - _ . / + = : , @"
        )
    return value


@dataclass(frozen=True)
class ServiceSpec:
    """What a unit runs. ``profile``: a built-in profile name, an absolute YAML path or an
    ``s3://``/``gs://`` URL; ``drivers``: (node name, calibrate kind, absolute calibration
    file, bus or "") of the profile's motor drivers; ``ros_setup``: the ``setup.bash`` to
    source, or None (ROS from the venv's wheels)."""

    profile: str
    name: str
    scope: Scope
    python: Path
    workdir: Path
    ros_setup: Path | None = None
    env: Mapping[str, str] = field(default_factory=dict)
    drivers: Sequence[tuple[str, str, Path, str]] = ()
    user: str | None = None
    grace_s: float = 5.0

    @property
    def unit_name(self) -> str:
        return f"edgedrive-{self.name}.service"


def unit_dir(scope: Scope, home: Path | None = None) -> Path:
    """Where systemd reads the units of ``scope``."""
    if scope == "system":
        return SYSTEM_UNIT_DIR
    base = os.environ.get("XDG_CONFIG_HOME") or str((home or Path.home()) / ".config")
    return Path(base) / "systemd" / "user"


#: Where system ROS 2 installs live: apt's, and TROS's (the RDK X3's) of its own.
ROS_ROOTS = (Path("/opt/ros"), Path("/opt/tros"))


def default_ros_setup(env: Mapping[str, str], roots: Sequence[Path] = ROS_ROOTS) -> Path | None:
    """The setup file of the ROS 2 sourced in ``env``: a colcon workspace's (its
    ``install/setup.bash`` sources its underlay too, e.g. edgedrive_msgs over /opt/ros), else
    ``<root>/$ROS_DISTRO/setup.bash``; None when none is sourced (the ``ros`` extra's wheels
    need no setup file)."""
    for prefix in env.get("COLCON_PREFIX_PATH", "").split(os.pathsep):
        if prefix and (Path(prefix) / "setup.bash").is_file():
            return Path(prefix) / "setup.bash"
    distro = env.get("ROS_DISTRO", "")
    if not distro:
        return None
    for root in roots:
        path = root / distro / "setup.bash"
        if path.is_file():
            return path
    return None


def spec_for(
    profile: str,
    *,
    scope: Scope = "user",
    ros_setup: str | None = None,
    workdir: Path | None = None,
    user: str | None = None,
    env: Mapping[str, str] | None = None,
    python: Path | None = None,
) -> ServiceSpec:
    """The unit for ``profile`` as ``edgedrive up`` would load it: the profile is loaded and
    validated now (a broken one fails here, not at boot). ``ros_setup``: a setup file,
    ``none``, or None for :func:`default_ros_setup`."""
    from edgedrive.profile_source import is_object_url
    from edgedrive.ros.launch import builtin_profiles, load_profile

    env = os.environ if env is None else env
    name, loaded = load_profile(profile)
    if profile in builtin_profiles() or is_object_url(profile):
        target = profile
    else:
        target = str(Path(profile).absolute())
    if not _UNIT_NAME.match(name):
        raise UserError(
            f"profile {profile}: its name {name!r} cannot name a unit (A-Z a-z 0-9 _.-)"
        )
    if ros_setup is None:
        setup = default_ros_setup(env)
    elif ros_setup.lower() == "none":
        setup = None
    else:
        setup = Path(ros_setup).absolute()
        if not setup.is_file():
            raise UserError(f"--ros-setup {ros_setup}: no such file (a ROS 2 setup.bash)")
    if scope == "system":
        user = user or env.get("SUDO_USER") or getpass.getuser()
    elif user:
        raise UserError("--service-user is for a system unit (--system); a user unit runs as you")
    workdir = (workdir or Path.cwd()).absolute()
    if not workdir.is_dir():
        raise UserError(f"--workdir {workdir}: no such directory")
    drivers = []
    for n in loaded.nodes:
        kind = DRIVER_NODES.get(n.node)
        if kind is None:
            continue
        cal = str(n.parameters.get("calibration") or "")
        if not cal:  # the driver refuses to start without one: nothing to put to neutral
            raise UserError(
                f"profile {profile}: node {n.name} ({n.node}) has no calibration parameter, "
                "which the unit's neutral after a stop needs"
            )
        # Relative to the unit's working directory, where the driver reads it too.
        drivers.append((n.name, kind, workdir / cal, str(n.parameters.get("bus") or "")))
    requested_priority(env)  # a bad EDGEDRIVE_RT_PRIORITY is refused here, at install
    requested_latency(env)  # and a bad EDGEDRIVE_CPU_LATENCY_US
    return ServiceSpec(
        profile=target,
        name=name,
        scope=scope,
        # absolute(), not resolve(): a venv's python is a symlink, and its path is the venv.
        python=(python or Path(sys.executable)).absolute(),
        workdir=workdir,
        ros_setup=setup,
        env={k: env[k] for k in CARRIED_ENV if env.get(k)},
        drivers=drivers,
        user=user,
        grace_s=loaded.grace_s,
    )


def _command(spec: ServiceSpec, args: Sequence[str], ros: bool = True) -> str:
    """One Exec line: ``python -m edgedrive ARGS``, through bash when ROS must be sourced."""
    words = [_check_safe("python", str(spec.python)), "-m", "edgedrive", *args]
    words = [_check_safe("argument", w) for w in words]
    if spec.ros_setup is None or not ros:
        return " ".join(words)
    setup = _check_safe("--ros-setup", str(spec.ros_setup))
    return f"/bin/bash -c 'source {setup} && exec {' '.join(words)}'"


def render_unit(spec: ServiceSpec) -> str:
    """The unit file's text."""
    _check_safe("working directory", str(spec.workdir))
    lines = [
        "# Written by `edgedrive up --install-service`; remove with --uninstall-service.",
        "[Unit]",
        f"Description=edgedrive launch profile {spec.name} (edgedrive up {spec.profile})",
    ]
    if spec.scope == "system":  # a user manager has no network-online.target
        lines += ["Wants=network-online.target", "After=network-online.target"]
    # A profile that fails at once (no camera, a bad model) stops after 5 tries in 60 s.
    lines += ["StartLimitIntervalSec=60", "StartLimitBurst=5", "", "[Service]", "Type=simple"]
    if spec.user:
        lines.append(f"User={_check_safe('--service-user', spec.user)}")
    lines.append(f"WorkingDirectory={spec.workdir}")
    lines.append("Environment=PYTHONUNBUFFERED=1")  # node output reaches the journal at once
    for key, value in sorted(spec.env.items()):
        lines.append(f"Environment={key}={_check_safe(key, value)}")
    if spec.env.get(RT_VAR) and spec.scope == "system":
        # The nodes ask for SCHED_FIFO themselves; the limit lets a User= process have it. A
        # user manager cannot raise a limit above the user's own (limits.conf), and a unit
        # asking for more would not start: there the user's rtprio limit decides.
        lines.append(f"LimitRTPRIO={requested_priority(spec.env)}")
    lines.append(f"ExecStart={_command(spec, ['up', spec.profile])}")
    for _, kind, cal, bus in spec.drivers:
        args = ["calibrate", kind, str(cal), "--neutral", *(["--bus", bus] if bus else [])]
        lines.append(f"ExecStopPost={_command(spec, args, ros=False)}")
    lines += [
        "Restart=on-failure",
        f"RestartSec={RESTART_SEC:g}",
        # SIGTERM to `edgedrive up` alone: it stops its nodes (each sends its stop); what is
        # left after the timeout is killed, and the neutral above still runs.
        "KillMode=mixed",
        "KillSignal=SIGTERM",
        f"TimeoutStopSec={spec.grace_s + STOP_MARGIN_S:g}",
        "",
        "[Install]",
        f"WantedBy={'multi-user.target' if spec.scope == 'system' else 'default.target'}",
        "",
    ]
    return "\n".join(lines)


Systemctl = Callable[[Sequence[str]], int]


def run_systemctl(args: Sequence[str]) -> int:
    """``systemctl ARGS``; its exit status (127 when there is no systemctl)."""
    exe = shutil.which("systemctl")
    if exe is None:
        return 127
    return subprocess.run([exe, *args], check=False).returncode


def _systemctl_args(scope: Scope, *args: str) -> list[str]:
    return ["--user", *args] if scope == "user" else list(args)


def install(
    spec: ServiceSpec,
    *,
    home: Path | None = None,
    units: Path | None = None,
    systemctl: Systemctl | None = run_systemctl,
    out: Callable[[str], None] = print,
) -> Path:
    """Write the unit, reload systemd and enable the unit (not start it: the motors start
    when you say). ``systemctl=None`` writes only."""
    path = (units or unit_dir(spec.scope, home)) / spec.unit_name
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(render_unit(spec))
    except PermissionError as err:
        hint = " (a system unit: run it with sudo)" if spec.scope == "system" else ""
        raise UserError(f"cannot write {err.filename}: permission denied{hint}") from None
    out(f"wrote {path}")
    ctl = "systemctl" + (" --user" if spec.scope == "user" else "")
    steps = [("daemon-reload",), ("enable", spec.unit_name)]
    if systemctl is not None:
        for step in steps:
            rc = systemctl(_systemctl_args(spec.scope, *step))
            if rc != 0:
                out(f"`{ctl} {' '.join(step)}` failed ({rc}): run it yourself")
                break
        else:
            out(f"enabled {spec.unit_name}: it starts at the next boot")
    out(
        f"start it now: {ctl} start {spec.unit_name}; its output: journalctl "
        f"{'--user ' if spec.scope == 'user' else ''}-u {spec.unit_name} -f"
    )
    if spec.scope == "user":
        out(
            f"a user unit starts at boot only with lingering on: sudo loginctl enable-linger "
            f"{getpass.getuser()}"
        )
    if spec.drivers:
        said = ", ".join(f"{n} (calibrate {k} {c} --neutral)" for n, k, c, _ in spec.drivers)
        out(f"after every stop, neutral for: {said}")
        for node, _, cal, _ in spec.drivers:
            if not cal.is_file():
                out(
                    f"warning: {cal} (node {node}'s calibration) is not there yet: the driver "
                    "and its neutral fail until it is (edgedrive calibrate)"
                )
    return path


def uninstall(
    name: str,
    scope: Scope,
    *,
    home: Path | None = None,
    units: Path | None = None,
    systemctl: Systemctl | None = run_systemctl,
    out: Callable[[str], None] = print,
) -> Path:
    """Stop and disable ``edgedrive-<name>.service`` (its neutral runs), remove the unit,
    reload systemd. UserError when there is no such unit."""
    unit = f"edgedrive-{name}.service"
    path = (units or unit_dir(scope, home)) / unit
    if not path.is_file():
        raise UserError(f"no unit {path} to remove (installed with --system? then add --system)")
    if systemctl is not None:
        systemctl(_systemctl_args(scope, "disable", "--now", unit))
    try:
        path.unlink()
    except PermissionError as err:
        raise UserError(f"cannot remove {err.filename}: permission denied (sudo?)") from None
    if systemctl is not None:
        systemctl(_systemctl_args(scope, "daemon-reload"))
    out(f"removed {path}")
    return path


def profile_name(profile: str) -> str:
    """The unit's profile name for ``profile`` (a built-in name, a file or a URL), without
    loading it: the uninstall of a profile that no longer loads still works."""
    from edgedrive.ros.launch import builtin_profiles

    if profile in builtin_profiles():
        return profile
    return Path(profile).stem


def run_from_args(a: object) -> int:
    """``edgedrive up --install-service|--uninstall-service PROFILE`` (cli/ros.py's flags)."""
    scope: Scope = "system" if getattr(a, "system", False) else "user"
    profile = getattr(a, "profile", None)
    if not profile:
        raise UserError("give the profile: edgedrive up --install-service PROFILE")
    dry = bool(getattr(a, "dry_run", False))
    if getattr(a, "uninstall_service", False):
        name = profile_name(profile)
        if dry:
            print(f"would stop, disable and remove {unit_dir(scope) / f'edgedrive-{name}.service'}")
            return 0
        uninstall(name, scope)
        return 0
    workdir = getattr(a, "workdir", None)
    spec = spec_for(
        profile,
        scope=scope,
        ros_setup=getattr(a, "ros_setup", None),
        workdir=Path(workdir) if workdir else None,
        user=getattr(a, "service_user", None),
    )
    if dry:
        print(f"# {unit_dir(scope) / spec.unit_name}")
        print(render_unit(spec), end="")
        return 0
    install(spec)
    return 0
