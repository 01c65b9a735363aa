"""ROS 2 tests: where they may run, a DDS domain per pytest worker, and node processes.

ROS tests (marker ``ros``) talk over real DDS between processes. They run only inside a
network namespace whose one interface is ``lo`` (``tools/loopback-only``, which ``make test``
uses), so no discovery packet leaves the machine; elsewhere they skip and say why, unless
``EDGEDRIVE_ROS_TESTS=1`` opts in (discovery is still kept to this host by the project's
init helper).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

OPT_IN = "EDGEDRIVE_ROS_TESTS"
DOMAIN_BASE = 40  # + the xdist worker's index: workers on one domain would hear each other


def interfaces() -> list[str]:
    """Network interfaces this process's namespace has (from /proc/net/dev)."""
    lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    return sorted(line.split(":", 1)[0].strip() for line in lines if ":" in line)


def skip_reason() -> str | None:
    """Why ROS tests cannot run here, or None when they can."""
    if importlib.util.find_spec("rclpy") is None:
        return "ROS 2 is not installed (pip install -e '.[ros]', as `make test` does)"
    if interfaces() != ["lo"] and os.environ.get(OPT_IN) != "1":
        return (
            f"not in a loopback-only network namespace (interfaces: {', '.join(interfaces())}); "
            f"run under tools/loopback-only (as `make test` does), or set {OPT_IN}=1"
        )
    return None


def domain_id() -> int:
    """This pytest worker's DDS domain."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return DOMAIN_BASE + int(worker.removeprefix("gw") or 0)


def node_env(**extra: str) -> dict[str, str]:
    """Environment for a node process: this worker's domain, nothing else of the caller's ROS."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROS_")}
    env["ROS_DOMAIN_ID"] = str(domain_id())
    env.update(extra)
    return env


def start_python(code: str, **extra_env: str) -> subprocess.Popen:
    """``python -c code`` as a node process (stdout and stderr captured as text)."""
    return subprocess.Popen(
        [sys.executable, "-c", code],
        env=node_env(**extra_env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
