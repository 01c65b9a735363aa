"""Review mode in a real headless chromium: pre-labels shown lowest confidence first, Enter
accepts (the model stays the labeller, verified), a click corrects (a human label), and the
progress bar counts reviewed, left and the rate."""

from __future__ import annotations

import json

import pytest
from label_support import (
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
CYAN = (0, 255, 255)
MAGENTA = (255, 0, 255)


def _centre(png: bytes, rgb: tuple[int, int, int]) -> tuple[float, float]:
    """Centre (screen px) of the 3x3 marker block of colour ``rgb``: the pixel under the label."""
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    m = (img[:, :, 2] == rgb[0]) & (img[:, :, 1] == rgb[1]) & (img[:, :, 0] == rgb[2])
    block = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    ys, xs = np.nonzero(block)
    assert len(xs) == 1, f"expected one marker block, found {len(xs)}"
    return xs[0] + 1 + 0.5, ys[0] + 1 + 0.5


def _pre(kind: str, conf: float, x: float = 0.0, y: float = 0.0) -> dict:
    return {
        "kind": kind,
        "label": {"x": x, "y": y} if kind == "point" else None,
        "confidence": conf,
        "by": "model",
        "model": "line.onnx sha256:0123",
    }


def test_review_sorted_by_confidence_accept_and_correct(tmp_path):
    from edgedrive.data.dataset import Dataset
    from edgedrive.label.prelabels import review_order
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore

    src, out = tmp_path / "frames", tmp_path / "ds"
    write_frames(src, [(300, 260), (100, 210), (700, 300)])
    source = open_source(src)
    # Frame 1's pre-label sits on its red pixel (frame y 210 = crop y 50); frame 0's is 40 px off.
    for item, pre in zip(
        source.items,
        [_pre("point", 0.9, 260.5, 100.5), _pre("point", 0.2, 100.5, 50.5), _pre("no_line", 0.5)],
        strict=True,
    ):
        item.prelabel = pre
    store = LabelStore(out, "line", sources=[src], split_overrides={"day1": "train"})
    app = LabelApp(source, store, "review", order=review_order(source.items))
    with label_server(app) as url, chromium() as browser:
        page = open_page(browser, url)
        assert page.evaluate("window.labelApp.cur.i") == 1  # confidence 0.2 comes first
        assert "confidence 0.200" in page.locator("#prelabel").inner_text()
        # Frame 1: the pre-label is drawn (cyan) over its red pixel; Enter accepts it.
        shot = page.screenshot()
        with pytest.raises(AssertionError, match="not on screen"):
            find_dot(shot)  # covered by the pre-label's marker
        cyan = _centre(shot, CYAN)
        page.keyboard.press("Enter")
        wait_shown(page, 2)
        # Frame 2 (no line, 0.5): accepted as no line.
        assert page.evaluate("window.labelApp.cur.i") == 2
        page.keyboard.press("Enter")
        wait_shown(page, 3)
        # Frame 0 (0.9): corrected with a click on its red pixel.
        assert page.evaluate("window.labelApp.cur.i") == 0
        cx, cy = find_dot(page.screenshot())
        # Same view for frames of one size (scale 1): frame 1's red pixel is 200 px left and
        # 50 px up of frame 0's; the accepted pre-label was drawn exactly there.
        assert page.evaluate("window.labelApp.view.s") == 1
        assert abs(cyan[0] - (cx - 200)) <= 0.5 and abs(cyan[1] - (cy - 50)) <= 0.5
        page.mouse.click(cx, cy)
        assert pixel(page.screenshot(), int(cx), int(cy)) == MAGENTA
        page.keyboard.press("Enter")
        page.wait_for_function("window.labelApp.summary.items[0].status === 'labelled'")
        text = page.locator("#progress-text").inner_text()
        assert "reviewed 3" in text and "left 0" in text and "images/min" in text

    recs = {}
    for line in (out / "labels.jsonl").read_text().splitlines()[1:]:
        r = json.loads(line)
        recs[r["key"]] = r
    acc, nol, fix = recs["day1/f001.png"], recs["day1/f002.png"], recs["day1/f000.png"]
    assert acc["label"] == {"x": 100.5, "y": 50.5}
    assert acc["provenance"]["labelled_by"] == "model" and acc["provenance"]["verified"] is True
    assert acc["provenance"]["model"] == "line.onnx sha256:0123"
    assert acc["provenance"]["prelabel_confidence"] == 0.2
    assert nol["status"] == "no_line"
    assert fix["provenance"]["labelled_by"] == "human"
    assert fix["provenance"]["corrected_from"] == "line.onnx sha256:0123"
    assert 300 <= fix["label"]["x"] <= 301 and 100 <= fix["label"]["y"] <= 101
    ds = Dataset.open(out)
    assert sorted(s.provenance["labelled_by"] for s in ds) == ["human", "model"]


def test_review_of_boxes_accept_and_drag_to_correct(tmp_path):
    import numpy as np

    from edgedrive.data.dataset import Dataset, DatasetWriter
    from edgedrive.label.prelabels import review_order, truth_prelabels
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore

    src, out = tmp_path / "sim_signs", tmp_path / "ds"
    box = {"class_id": 8, "x1": 50.0, "y1": 40.0, "x2": 120.0, "y2": 100.0}
    with DatasetWriter(src, "boxes", split_overrides={"e1": "train"}) as w:
        for k in range(2):
            img = np.full((150, 300, 3), 70 + k, np.uint8)
            w.add(img, {"boxes": [box]}, "e1", {"world": "sign_scene", "stamp": float(k)})
    source = open_source(src)
    assert truth_prelabels(source, "boxes") == 2
    store = LabelStore(out, "boxes", sources=[src], split_overrides={"e1": "train"})
    app = LabelApp(
        source, store, "review", classes=list(store.classes), order=review_order(source.items)
    )
    with label_server(app) as url, chromium() as browser:
        page = open_page(browser, url)
        assert page.evaluate("window.labelApp.cur.label.length") == 1
        page.keyboard.press("Enter")  # accept the simulator's box
        wait_shown(page, 2)
        v = page.evaluate("window.labelApp.view")
        o = page.locator("#canvas").bounding_box()
        cx = o["x"] + v["ox"] + v["s"] * 85.0
        cy = o["y"] + v["oy"] + v["s"] * 70.0
        page.mouse.click(cx, cy)  # select the pre-labelled box, then drag it 10 image px right
        page.mouse.move(cx, cy)
        page.mouse.down()
        page.mouse.move(cx + 5 * v["s"], cy)
        page.mouse.move(cx + 10 * v["s"], cy)
        page.mouse.up()
        page.keyboard.press("Enter")
        page.wait_for_function("window.labelApp.summary.items[1].status === 'labelled'")
    ds = Dataset.open(out)
    by_id = {s.provenance["label_key"]: s for s in ds}
    first, second = by_id[source.items[0].key], by_id[source.items[1].key]
    assert first.boxes() == [(8, 50.0, 40.0, 120.0, 100.0)]
    assert first.provenance["labelled_by"] == "auto" and first.provenance["verified"] is True
    ((cls, x1, y1, x2, y2),) = second.boxes()
    assert cls == 8 and abs(x1 - 60.0) <= 0.5 and abs(x2 - 130.0) <= 0.5 and y1 == 40.0
    assert second.provenance["labelled_by"] == "human"
    assert second.provenance["corrected_from"] == "simulator ground truth"
