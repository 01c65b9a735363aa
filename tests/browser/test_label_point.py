"""Point mode in a real headless chromium: a person's clicks and keys, and the files written.

The frames carry one pure red pixel at a known image position. The test finds it on the
screenshot (so nothing of the page's own geometry is trusted), clicks its centre, and checks
that the point is drawn on that very screen pixel and saved at that image position in crop px,
in the band view, the crop-only view and zoomed in.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from label_support import (
    canvas_origin,
    chromium,
    find_dot,
    label_server,
    open_page,
    pixel,
    skip_reason,
    wait_shown,
    write_frames,
)

REASON = skip_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

MAGENTA = (255, 0, 255)
DOTS = [(400, 250), (123, 300), (700, 200)]  # frame px; crop rows start at 160


def _log(out: Path) -> list[dict]:
    lines = (out / "labels.jsonl").read_text().splitlines()
    return [json.loads(x) for x in lines[1:]]


def _latest(out: Path) -> dict[str, dict]:
    last: dict[str, dict] = {}
    for rec in _log(out):
        last[rec["key"]] = rec
    return last


def _in_pixel(label: dict, dot: tuple[int, int], slack: float) -> bool:
    """The crop-px label lies in the frame pixel ``dot``'s square [x, x+1] x [y, y+1]."""
    x, y = label["x"], label["y"] + 160
    return dot[0] <= x <= dot[0] + slack and dot[1] <= y <= dot[1] + slack


def test_point_mode_clicks_keys_and_files(tmp_path):
    from edgedrive.data.dataset import Dataset
    from edgedrive.data.exporters import export_xy
    from edgedrive.data.inspect import validate
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore

    src, out = tmp_path / "frames", tmp_path / "ds"
    write_frames(src, DOTS)
    (src / "day1" / "zz_broken.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)
    source = open_source(src)
    store = LabelStore(out, "line", sources=[src], split_overrides={"day1": "train"})
    app = LabelApp(source, store, "point")
    with label_server(app) as url, chromium() as browser:
        page = open_page(browser, url)
        assert "zz_broken.png" in page.locator("#problems").text_content()

        # Frame 0 in the crop-only view (c): click the red pixel's centre.
        page.keyboard.press("c")
        cx, cy = find_dot(page.screenshot())
        page.mouse.click(cx, cy)
        shot = page.screenshot()
        assert pixel(shot, int(cx), int(cy)) == MAGENTA  # drawn exactly where clicked
        page.keyboard.press("Enter")
        wait_shown(page, 2)
        rec = _latest(out)["day1/f000.png"]
        assert rec["status"] == "labelled"
        # The saved point lies in the red pixel's square (mouse events have whole CSS px).
        assert _in_pixel(rec["label"], DOTS[0], 1.0)

        # Frame 1 in the band view, zoomed in three wheel notches about the dot.
        page.keyboard.press("c")
        cx, cy = find_dot(page.screenshot())
        dot1, origin = (cx, cy), canvas_origin(page)
        page.mouse.move(cx, cy)
        for _ in range(3):
            page.mouse.wheel(0, -100)
        page.wait_for_timeout(100)
        zx, zy = find_dot(page.screenshot())
        assert abs(zx - cx) <= 1.5 and abs(zy - cy) <= 1.5  # zoom keeps the point under the cursor
        page.mouse.click(zx, zy)
        assert pixel(page.screenshot(), int(zx), int(zy)) == MAGENTA
        page.keyboard.press("Enter")
        wait_shown(page, 3)
        rec = _latest(out)["day1/f001.png"]
        assert _in_pixel(rec["label"], DOTS[1], 1.0)
        # Zoomed 1.25**3 (about 2 screen px per image px): within half a screen px of the centre.
        assert abs(rec["label"]["x"] - 123.5) <= 0.5 and abs(rec["label"]["y"] - 140.5) <= 0.5

        # Frame 2: Delete = no line in view, saved; z takes it back; then s skips it.
        page.keyboard.press("Delete")
        page.wait_for_function("window.labelApp.cur.status === 'no_line' && !window.labelApp.busy")
        assert _latest(out)["day1/f002.png"]["status"] == "no_line"
        page.keyboard.press("z")
        page.wait_for_function("window.labelApp.cur.status === 'unlabelled'")
        assert _latest(out)["day1/f002.png"]["status"] == "unlabelled"

        # a goes back to frame 1 (fitted again): its saved point covers its red pixel.
        page.keyboard.press("a")
        page.wait_for_function("window.labelApp.cur.i === 1")
        shot = page.screenshot()
        assert canvas_origin(page) == origin  # banners float: the image does not move
        assert pixel(shot, int(dot1[0]), int(dot1[1])) == MAGENTA
        x0, y0 = canvas_origin(page)
        assert x0 >= 0 and y0 >= 0
        page.keyboard.press("d")
        page.wait_for_function("window.labelApp.cur.i === 2")
        page.keyboard.press("s")
        page.wait_for_function(
            "window.labelApp.summary.items[2].status === 'skipped' && !window.labelApp.busy"
        )
        text = page.locator("#progress-text").inner_text()
        assert "labelled 3" in text and "left 0" in text

    last = _latest(out)
    assert [last[k]["status"] for k in sorted(last)] == ["labelled", "labelled", "skipped"]
    assert validate(out).problems == []
    ds = Dataset.open(out)
    assert len(ds) == 2 and {s.width for s in ds} == {960} and {s.height for s in ds} == {224}
    assert all(s.provenance["labelled_by"] == "human" for s in ds)
    report = export_xy(ds, tmp_path / "xy")
    assert report.exported == 2
