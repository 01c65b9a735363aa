"""Box mode and two tabs in a real headless chromium: drags, class keys, Ctrl+D, move, resize,
Delete, Space, undo, and a conflict between two tabs shown and resolved with no label lost."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from label_support import (
    DOT,
    chromium,
    find_dot,
    label_server,
    open_page,
    skip_reason,
    wait_shown,
    write_frames,
)

REASON = skip_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")


def _latest(out: Path) -> dict[str, dict]:
    last: dict[str, dict] = {}
    for line in (out / "labels.jsonl").read_text().splitlines()[1:]:
        rec = json.loads(line)
        last[rec["key"]] = rec
    return last


def _sign_frames(root: Path) -> None:
    """300x150 frames (the sign course's size), each with red pixels at (50, 40) and (120, 100)."""
    (root / "s").mkdir(parents=True)
    for k in range(3):
        img = np.full((150, 300, 3), (60, 60, 60), np.uint8)
        img[40, 50] = DOT
        img[100, 120] = DOT
        cv2.imwrite(str(root / "s" / f"{k}.png"), img)


def _dot_blocks(png: bytes) -> tuple[tuple[float, float], tuple[float, float]]:
    """Screen centres (CSS px) of the two red blocks: the top-left one, the bottom-right one."""
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    mask = ((img[:, :, 2] == 255) & (img[:, :, 1] == 0) & (img[:, :, 0] == 0)).astype(np.uint8)
    n, _, stats, cents = cv2.connectedComponentsWithStats(mask)
    assert n == 3, "expected two red blocks on screen"
    a, b = sorted((s[0] + s[2] / 2, s[1] + s[3] / 2) for s in stats[1:])
    return a, b


def _drag(page, a, b) -> None:
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
    page.mouse.move(*b)
    page.mouse.up()


def test_box_mode_draw_class_copy_move_resize_delete_verify(tmp_path):
    from edgedrive.data.dataset import Dataset
    from edgedrive.data.exporters import export_yolo
    from edgedrive.data.inspect import validate
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore

    src, out = tmp_path / "signs", tmp_path / "ds"
    _sign_frames(src)
    store = LabelStore(out, "boxes", sources=[src], split_overrides={"s": "train"})
    app = LabelApp(open_source(src), store, "box", classes=list(store.classes))
    with label_server(app) as url, chromium() as browser:
        page = open_page(browser, url)
        assert "stop" in page.locator("#classes").inner_text()
        scale = page.evaluate("window.labelApp.view.s")
        assert scale == 3  # 300x150 fitted in whole screen px per image px

        # Frame 0: class 9 = stop (index 8); drag from one red pixel's centre to the other's.
        page.keyboard.press("9")
        a, b = _dot_blocks(page.screenshot())
        _drag(page, a, b)
        page.keyboard.press("Enter")
        wait_shown(page, 2)
        rec = _latest(out)["s/0.png"]
        (box,) = rec["label"]["boxes"]
        assert box["class_id"] == 8
        for k, v in (("x1", 50.5), ("y1", 40.5), ("x2", 120.5), ("y2", 100.5)):
            assert abs(box[k] - v) <= 0.5 / scale + 0.01, (k, box[k])
        assert rec["provenance"]["verified"] is False

        # Frame 1: Ctrl+D copies frame 0's box; move it by 30 screen px right; drag its
        # bottom-right corner 15 px further; key 1 makes it a bump; Space marks verified.
        a, b = _dot_blocks(page.screenshot())  # before the copied box covers them
        page.keyboard.press("Control+d")
        page.wait_for_function("window.labelApp.cur.label.length === 1")
        mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        page.mouse.click(*mid)  # select
        _drag(page, mid, (mid[0] + 30, mid[1]))
        _drag(page, (b[0] + 30, b[1]), (b[0] + 45, b[1] + 15))
        page.keyboard.press("1")
        page.keyboard.press(" ")
        assert page.locator("#verified").is_visible()
        page.keyboard.press("Enter")
        wait_shown(page, 3)
        rec = _latest(out)["s/1.png"]
        (box,) = rec["label"]["boxes"]
        assert box["class_id"] == 0 and rec["provenance"]["verified"] is True
        assert box["x1"] == pytest.approx(50.5 + 10, abs=0.5)
        assert box["x2"] == pytest.approx(120.5 + 15, abs=0.5)
        assert box["y2"] == pytest.approx(100.5 + 5, abs=0.5)

        # Frame 2: draw a box; a class key now is for the next box, not this one; click it to
        # select it and Delete removes it; Enter saves a negative image.
        a, b = _dot_blocks(page.screenshot())
        _drag(page, a, b)
        page.wait_for_function("window.labelApp.cur.label.length === 1")
        page.keyboard.press("3")
        assert page.evaluate("window.labelApp.cur.label[0].class_id") == 0
        page.keyboard.press("Delete")  # nothing selected: nothing deleted
        assert page.evaluate("window.labelApp.cur.label.length") == 1
        page.mouse.click((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
        page.keyboard.press("Delete")
        page.wait_for_function("window.labelApp.cur.label.length === 0")
        page.keyboard.press("Enter")
        page.wait_for_function("window.labelApp.summary.items[2].status === 'labelled'")
        assert _latest(out)["s/2.png"]["label"] == {"boxes": []}

        # z takes back the last save (frame 2), then frame 2 is skipped with s.
        page.keyboard.press("z")
        page.wait_for_function("window.labelApp.summary.items[2].status === 'unlabelled'")
        page.keyboard.press("s")
        page.wait_for_function("window.labelApp.summary.items[2].status === 'skipped'")

    assert validate(out).problems == []
    ds = Dataset.open(out)
    assert [s.boxes()[0][0] for s in ds] == [8, 0]
    assert export_yolo(ds, tmp_path / "yolo").exported == 2


def test_two_tabs_conflict_is_shown_and_no_label_is_lost(tmp_path):
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore

    src, out = tmp_path / "frames", tmp_path / "ds"
    write_frames(src, [(300, 200), (500, 300)])
    store = LabelStore(out, "line", sources=[src], split_overrides={"day1": "train"})
    app = LabelApp(open_source(src), store, "point")
    with label_server(app) as url, chromium() as browser:
        tab1, tab2 = open_page(browser, url), open_page(browser, url)
        x, y = find_dot(tab1.screenshot())
        tab1.mouse.click(x, y)
        tab1.keyboard.press("Enter")
        wait_shown(tab1, 2)
        first = _latest(out)["day1/f000.png"]["label"]

        tab2.mouse.click(x + 40, y)  # still on frame 0 at revision 0
        tab2.keyboard.press("Enter")
        banner = tab2.locator("#conflict")
        banner.wait_for(state="visible")
        assert "saved in another tab" in banner.inner_text()
        assert _latest(out)["day1/f000.png"]["label"] == first  # tab 1's label stands
        assert tab2.evaluate("window.labelApp.cur.i") == 0  # tab 2's label is still shown

        tab2.locator("#conflict-mine").click()
        wait_shown(tab2, 2)
        rec = _latest(out)["day1/f000.png"]
        assert rec["rev"] == 2 and rec["label"]["x"] == pytest.approx(first["x"] + 40, abs=1)
    # Both saves are in the log, in order: nothing was lost silently.
    xs = [json.loads(r)["label"]["x"] for r in (out / "labels.jsonl").read_text().splitlines()[1:]]
    assert xs == [first["x"], rec["label"]["x"]]
