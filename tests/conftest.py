"""Test-session settings.

pytest-xdist runs two workers on the two cores; a library that also starts one compute thread
per core (torch's OpenMP pool, OpenCV) would then oversubscribe them, and OpenMP's spin-waiting
makes that many times slower, not merely twice. One thread per worker keeps the suite's time
predictable. Set before torch or cv2 is imported by any test module.
"""

import os
import signal

# A suite started in the background of a script (`make test &`, nohup) inherits SIGINT ignored,
# and so would every process a test starts: the tests that stop a recorder or a node with Ctrl-C
# would then wait in vain. Restored here, for the workers and their children.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MKL_NUM_THREADS", "1")

try:
    import cv2

    cv2.setNumThreads(1)
except ImportError:  # pragma: no cover
    pass


def _group_by_module_fixture(items) -> None:
    """The tests that use a module-scoped fixture of their own module go to one xdist worker
    (``--dist loadgroup``), so the fixture (a trained model, a Ray session, a server, a
    recorded bag) is built once, not once per worker."""
    import pytest

    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        info = getattr(item, "_fixtureinfo", None)
        module = item.nodeid.split("::")[0]
        for defs in info.name2fixturedefs.values() if info else ():
            if defs and defs[-1].scope == "module" and defs[-1].baseid == module:
                item.add_marker(pytest.mark.xdist_group(module))
                break


def pytest_collection_modifyitems(config, items):
    """Group the tests that share a module fixture; skip the ROS tests, with the reason,
    where they may not or cannot run."""
    import pytest

    _group_by_module_fixture(items)
    ros_items = [item for item in items if item.get_closest_marker("ros")]
    if not ros_items:
        return
    from ros_support import skip_reason

    reason = skip_reason()
    if reason:
        for item in ros_items:
            item.add_marker(pytest.mark.skip(reason=reason))


#: The skips that are meant: what no ``make`` can give this machine. Each is a pattern its reason
#: matches, with why. Under EDGEDRIVE_STRICT_SKIPS=1 (``make test``) any other skip fails the run,
#: so a set-up that make itself does (ROS, qemu, the ARM64 Python, chromium, evdev) cannot fail
#: quietly and leave its tests unrun.
MEANT_SKIPS: tuple[tuple[str, str], ...] = (
    (r"V4L2 device|/dev/video", "a real camera device"),
    (r"picamera2", "a Raspberry Pi camera stack (libcamera)"),
    (r"\bI2C bus\b|/dev/i2c", "a real I2C bus"),
    (r"\bGPU\b|\bCUDA\b", "a GPU"),
    (r"saturation is an x86-without-VNNI effect", "an x86-only case on the ARM kernel paths"),
    (r"\.\./shared/", "a clone without ../shared/ beside it"),
    (
        r"venv of its own",
        "a third-party tool that pins its own torch, in a venv make does not build",
    ),
)

_session = None


def pytest_sessionstart(session):
    global _session
    _session = session


def _skip_reason(report) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:
        return str(longrepr[2]).removeprefix("Skipped: ")
    return str(longrepr)


def unmeant_skips(reasons: list[str]) -> list[str]:
    """The reasons in ``reasons`` that match none of :data:`MEANT_SKIPS`."""
    import re

    return [r for r in reasons if not any(re.search(p, r) for p, _ in MEANT_SKIPS)]


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """The skips grouped by reason, with their counts; under strict skips, fail on an unmeant one."""
    import collections

    if hasattr(config, "workerinput"):  # an xdist worker: the controller reports
        return
    skipped = [r for r in terminalreporter.stats.get("skipped", []) if r.when in ("setup", "call")]
    if not skipped:
        return
    by_reason = collections.Counter(_skip_reason(r) for r in skipped)
    unmeant = set(unmeant_skips(list(by_reason)))
    terminalreporter.section("skips by reason")
    for reason, n in by_reason.most_common():
        tag = "NOT MEANT" if reason in unmeant else "meant"
        terminalreporter.write_line(f"{n:5d}  [{tag}] {reason}")
    if unmeant and os.environ.get("EDGEDRIVE_STRICT_SKIPS") == "1":
        n = sum(by_reason[r] for r in unmeant)
        terminalreporter.write_line(
            f"{n} test(s) skipped for a reason that is not a meant skip (tests/conftest.py "
            "MEANT_SKIPS): something make sets up failed, or a test skips where it should run. "
            "This fails the run (EDGEDRIVE_STRICT_SKIPS=1).",
            red=True,
            bold=True,
        )
        if _session is not None and _session.exitstatus == 0:
            _session.exitstatus = 1
