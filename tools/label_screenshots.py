"""Screenshots of the labelling app's three modes for the README: docs/img/label_*.png.

Frames come from the simulator: a short recording of ``test_track`` (point mode, a point
clicked on the ground truth; review mode, the ground truth as the pre-labels) and a few
rendered sign frames (box mode, boxes dragged on the simulator's sign boxes). Headless
Debian chromium through Playwright, 1400x900.

    .venv/bin/python tools/label_screenshots.py [--out docs/img]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))


def _page(browser, url):
    page = browser.new_page(viewport={"width": 1400, "height": 900}, device_scale_factor=1)
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']")
    return page


def _to_screen(page, x: float, y: float) -> tuple[float, float]:
    box = page.locator("#canvas").bounding_box()
    v = page.evaluate("window.labelApp.view")
    return box["x"] + v["ox"] + v["s"] * x, box["y"] + v["oy"] + v["s"] * y


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", default=str(ROOT / "docs" / "img"), help="folder for the PNGs")
    a = ap.parse_args()
    from label_support import chromium, label_server, skip_reason

    if skip_reason():
        print(f"skipped: {skip_reason()}")
        return 1
    from edgedrive.data.dataset import Dataset
    from edgedrive.data.record_config import RecordConfig
    from edgedrive.label import prelabels as pl
    from edgedrive.label.server import LabelApp
    from edgedrive.label.sources import open_source
    from edgedrive.label.store import LabelStore
    from edgedrive.sim.record import record_sim
    from edgedrive.sim.sign_data import SignDataConfig, build_sign_dataset

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="label_shots_"))
    bag = tmp / "track"
    record_sim(
        bag, RecordConfig(world="test_track", driver="expert", duration_s=2.0), progress=False
    )
    with chromium() as browser:
        # Point mode: the band outlined, a point clicked on the line (here: the ground truth).
        src = open_source(bag)
        truth = [it.prelabel for it in src.items]
        store = LabelStore(tmp / "point", "line", split_overrides={"track": "train"})
        app = LabelApp(src, store, "point")
        with label_server(app) as url:
            page = _page(browser, url)
            for _ in range(3):
                gt = truth[page.evaluate("window.labelApp.cur.i")]
                page.mouse.click(*_to_screen(page, gt["label"]["x"], gt["label"]["y"] + 160))
                page.keyboard.press("Enter")
                page.wait_for_timeout(150)
            gt = truth[page.evaluate("window.labelApp.cur.i")]
            page.mouse.click(*_to_screen(page, gt["label"]["x"], gt["label"]["y"] + 160))
            page.screenshot(path=str(out / "label_point.png"))
        store.close()

        # Review mode: ground-truth pre-labels, lowest confidence first, progress with rate.
        src = open_source(bag)
        pl.truth_prelabels(src, "line")
        store = LabelStore(tmp / "review", "line", split_overrides={"track": "train"})
        app = LabelApp(src, store, "review", order=pl.review_order(src.items))
        with label_server(app) as url:
            page = _page(browser, url)
            for _ in range(12):
                page.keyboard.press("Enter")
                page.wait_for_timeout(120)
            page.screenshot(path=str(out / "label_review.png"))
        store.close()

        # Box mode: rendered sign frames, boxes dragged on the simulator's boxes.
        cfg = SignDataConfig(
            train_episodes=2,
            val_episodes=0,
            test_episodes=0,
            frames_per_episode=6,
            negative_fraction=0.0,
        )
        build_sign_dataset(tmp / "signs", cfg, seed=3)
        ds = Dataset.open(tmp / "signs")
        pick = max(ds.samples, key=lambda s: len(s.boxes()))
        src = open_source(tmp / "signs")
        src.items = [it for it in src.items if it.key == pick.id]
        store = LabelStore(tmp / "box", "boxes", split_overrides={pick.session: "train"})
        app = LabelApp(src, store, "box", classes=list(store.classes))
        with label_server(app) as url:
            page = _page(browser, url)
            for cls, x1, y1, x2, y2 in pick.boxes():
                page.keyboard.press(str((cls + 1) % 10))
                page.mouse.move(*_to_screen(page, x1, y1))
                page.mouse.down()
                page.mouse.move(*_to_screen(page, x2, y2), steps=4)
                page.mouse.up()
            page.screenshot(path=str(out / "label_box.png"))
        store.close()
    for name in ("label_point.png", "label_review.png", "label_box.png"):
        print(f"wrote {out / name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
