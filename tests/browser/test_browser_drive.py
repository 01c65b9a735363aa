"""The drive page in a real headless Chromium (Debian's ``chromium``, driven by Playwright):
it shows frames, its keys and slider change the command the server applies, closing the tab
stops the robot, and its record key writes a bag that ``dataset build --task drive`` reads.

Skips, saying why, where chromium or Playwright is missing; ``make test`` (as root) installs
both (the Makefile's ``browser-tools`` target).
"""

from __future__ import annotations

import os
import shutil
import threading
import time

import pytest

CHROMIUM = os.environ.get("EDGEDRIVE_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
HOW = "run `make test` (as root it apt-installs Debian's chromium) or apt install chromium"

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the dev extra has it
    sync_playwright = None
pytestmark = [
    pytest.mark.skipif(
        sync_playwright is None, reason="playwright is not installed: pip install playwright"
    ),
    pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"no chromium at {CHROMIUM}: {HOW}"),
    pytest.mark.skipif(
        pytest.importorskip("starlette", reason="the web extra is not installed") is None, reason=""
    ),
]

from edgedrive.control.teleop import TeleopMux  # noqa: E402
from edgedrive.data.build import BuildOptions, build_from_bags  # noqa: E402
from edgedrive.data.teleop_record import TeleopRecorder  # noqa: E402
from edgedrive.web.drive_app import create_app  # noqa: E402
from edgedrive.web.drive_session import DriveSession  # noqa: E402
from edgedrive.web.server import BackgroundServer  # noqa: E402
from edgedrive.web.sources import SimSource  # noqa: E402


def wait_for(pred, timeout=3.0, step=0.01):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True, args=["--no-sandbox", "--disable-gpu"]
        )
        yield b
        b.close()


@pytest.fixture()
def app(tmp_path):
    """A live app: the simulator stepped in real time, served on a free loopback port."""
    session = DriveSession(
        SimSource("oval"), TeleopMux(), recorder=TeleopRecorder(tmp_path / "teleop")
    )
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    with BackgroundServer(create_app(session, run_dir=tmp_path / "teleop")) as srv:
        yield session, srv
    stop.set()
    loop.join(timeout=5)


@pytest.fixture()
def page(browser, app):
    session, srv = app
    # Playwright's wait_for_function evaluates strings, which the page's CSP (no eval) forbids.
    pg = browser.new_page(bypass_csp=True)
    pg.goto(srv.url + "/")
    pg.wait_for_function("document.getElementById('link').textContent === 'connected'")
    yield pg
    if not pg.is_closed():
        pg.close()


def test_page_shows_frames_and_keys_drive_the_server_command(app, page):
    session, _ = app
    page.wait_for_function("Number(document.getElementById('camera').dataset.frames || 0) > 3")
    # dataset.frames counts the frames received, and each new src sets naturalWidth to 0 until
    # that frame is decoded, which a loaded machine does later than the next read (and the
    # next frame may come first): the width is read in the same evaluation that sees a frame.
    width = page.wait_for_function(
        "(() => document.getElementById('camera').naturalWidth || false)()"
    ).json_value()
    assert width == 160
    page.wait_for_function("document.getElementById('topdown').naturalWidth > 0")
    for key in ("i", "i", "i", "j", "j"):
        page.keyboard.press(key)

    def applied():
        c = session.command()
        return c.throttle == pytest.approx(0.3) and c.steering == pytest.approx(0.2)

    assert wait_for(applied), session.command()
    page.keyboard.press("l")
    assert wait_for(lambda: abs(session.command().steering - 0.1) < 1e-9)
    page.wait_for_function("document.getElementById('st-reason').textContent === 'driving'")
    # without a pilot, the pilot modes are disabled and say why
    assert page.get_attribute("#mode-local", "disabled") is not None
    assert "--model" in page.get_attribute("#mode-local", "title")


def test_the_max_throttle_slider_clamps_the_applied_command(app, page):
    session, _ = app
    for _ in range(6):
        page.keyboard.press("i")
    assert wait_for(lambda: abs(session.command().throttle - 0.6) < 1e-9)
    page.eval_on_selector(
        "#max-throttle", "el => { el.value = '0.2'; el.dispatchEvent(new Event('input')); }"
    )
    assert wait_for(lambda: abs(session.command().throttle - 0.2) < 1e-9)
    assert session.mux.max_throttle == pytest.approx(0.2)
    page.keyboard.press(" ")  # brake
    assert wait_for(lambda: session.command().throttle == 0.0)


def test_closing_the_tab_stops_the_robot(app, page):
    session, _ = app
    for _ in range(5):
        page.keyboard.press("i")
    assert wait_for(lambda: session.command().throttle > 0.4)
    t0 = time.monotonic()
    page.close()
    stopped = wait_for(lambda: session.command().throttle == 0.0, timeout=2.0, step=0.005)
    elapsed = time.monotonic() - t0
    print(f"closing the tab -> zero command after {elapsed * 1e3:.0f} ms")
    assert stopped and elapsed < 0.5 + 0.25, f"stopped={stopped} after {elapsed:.3f} s"


def test_the_record_key_writes_a_bag_that_builds_a_drive_dataset(app, page, tmp_path):
    session, _ = app
    page.keyboard.press("i")
    page.keyboard.press("i")
    page.keyboard.press("r")
    assert wait_for(lambda: session.recorder.recording)
    page.wait_for_function("document.getElementById('st-recording').textContent === 'on'")
    assert wait_for(lambda: session.recorder.current.frames >= 20, timeout=5.0)
    page.keyboard.press("r")
    assert wait_for(lambda: not session.recorder.recording)
    (s,) = session.recorder.sessions
    page.wait_for_function(
        "n => document.getElementById('st-session').textContent === n", arg=s.name
    )
    # The split named, so no time split leaves a gap out: every recorded frame is a sample.
    report = build_from_bags(
        [s.path],
        tmp_path / "ds",
        options=BuildOptions(split_overrides={s.name: "train"}),
        task="drive",
        progress=False,
    )
    assert report.imported == s.frames >= 20
    assert set(report.sessions) == {s.name}
