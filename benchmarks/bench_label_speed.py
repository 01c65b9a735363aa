"""The labelling app's speed in a real browser: Enter -> the next 960x544 frame on screen with
its pre-label, and the review rate of a scripted user, against the OriginBot OpenCV window.

What runs: the simulator records a bag (the expert on ``test_track``, 30 frames/s); the label
server serves it in review mode, pre-labelled from the bag's ground truth (or ``--model``, a
line ONNX); headless chromium (Debian's, through Playwright) is the user. For every frame the
scripted user presses Enter when the pre-label is within ``--tolerance`` px of the truth, else
clicks the truth and presses Enter. Times are taken in the page: the Enter key event's
timestamp to the first animation frame after the next image and its pre-label were drawn
(``window.labelApp.painted``), with the save (fsynced) and the next frame's fetch in between.

Review rate: with no think time the rate is the app's own; with a person's, it is
``60 / (app time + action time)`` per image, actions costed at ``--key-s`` per key press and
``--click-s`` per aimed click (assumptions, stated in the output). The OriginBot window has no
pre-labels: every frame costs a click and Enter, plus its own save (a crop, an ``xy_`` JPEG
written with OpenCV: measured here, on this machine). The window itself is not run (it needs a
display); its figure is the same model with its measured save cost.

    .venv/bin/python benchmarks/bench_label_speed.py              # 150 frames
    .venv/bin/python benchmarks/bench_label_speed.py --frames 60 --model runs/line/model.onnx
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "browser"))


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def originbot_save_s(frames: list[np.ndarray], out: Path) -> float:
    """Mean s per frame of the OriginBot window's own work after the click: crop, name, imwrite."""
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    for k, f in enumerate(frames):
        crop = f[160:384]
        cv2.imwrite(str(out / f"xy_{480 + k % 10:03d}_112_{uuid.uuid1()}.jpg"), crop)
    return (time.perf_counter() - t0) / len(frames)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=150, help="frames to review (default 150)")
    ap.add_argument("--model", default=None, help="a line ONNX for the pre-labels")
    ap.add_argument("--tolerance", type=float, default=5.0, help="px a pre-label may be off")
    ap.add_argument("--key-s", type=float, default=0.5, help="s per key press (assumed)")
    ap.add_argument("--click-s", type=float, default=1.5, help="s per aimed click (assumed)")
    a = ap.parse_args()

    from label_support import chromium, label_server, skip_reason

    reason = skip_reason()
    if reason:
        print(f"skipped: {reason}")
        return 1
    from edgedrive.data.record_config import RecordConfig
    from edgedrive.label import prelabels as pl
    from edgedrive.label.bag_source import BagSource
    from edgedrive.label.server import LabelApp
    from edgedrive.label.store import LabelStore
    from edgedrive.sim.record import record_sim

    tmp = Path(tempfile.mkdtemp(prefix="bench_label_"))
    bag = tmp / "track"
    cfg = RecordConfig(world="test_track", driver="expert", duration_s=a.frames / 30.0)
    record_sim(bag, cfg, progress=False)
    source = BagSource(bag)
    items = source.items[: a.frames]
    source.items = items
    truth = [it.prelabel for it in items]
    if a.model:
        t0 = time.perf_counter()
        pl.run_prelabeler(source, pl.line_model_prelabeler(a.model))
        print(f"model pre-labels: {(time.perf_counter() - t0) / len(items) * 1e3:.1f} ms/frame")
    order = pl.review_order(items)
    store = LabelStore(tmp / "ds", "line", split_overrides={"track": "train"})
    app = LabelApp(source, store, "review", order=order)

    actions: list[tuple[int, int]] = []  # (keys, clicks) per frame
    with label_server(app) as url, chromium() as browser:
        page = browser.new_page(viewport={"width": 1400, "height": 900}, device_scale_factor=1)
        page.goto(url)
        page.wait_for_selector("body[data-ready='1']")
        page.evaluate(
            "window.enterAt = []; window.addEventListener('keydown', (e) => {"
            " if (e.key === 'Enter') window.enterAt.push(e.timeStamp); }, true)"
        )
        for n, i in enumerate(order):
            page.wait_for_function(f"window.labelApp.painted.length >= {n + 1}")
            pre, gt = items[i].prelabel, truth[i]
            off = _miss(pre, gt, a.tolerance)
            if off and gt and gt["kind"] == "point":
                x, y = gt["label"]["x"], gt["label"]["y"] + 160
                box = page.locator("#canvas").bounding_box()
                v = page.evaluate("window.labelApp.view")
                page.mouse.click(box["x"] + v["ox"] + v["s"] * x, box["y"] + v["oy"] + v["s"] * y)
                actions.append((1, 1))
            elif off:  # truth says no line: Delete
                page.keyboard.press("Delete")
                actions.append((1, 0))
                continue
            else:
                actions.append((1, 0))
            page.keyboard.press("Enter")
        page.wait_for_function("!window.labelApp.busy")
        keys = page.evaluate("window.enterAt")
        painted = page.evaluate("window.labelApp.painted.map((p) => p.t)")
        browser_ver = browser.version
    lat = [painted[k + 1] - keys[k] for k in range(min(len(keys), len(painted) - 1))]
    span_s = (painted[-1] - painted[0]) / 1000.0
    app_s = span_s / max(len(painted) - 1, 1)
    n_keys = statistics.mean(k for k, _ in actions)
    n_clicks = statistics.mean(c for _, c in actions)
    human_s = n_keys * a.key_s + n_clicks * a.click_s
    frames = [source.load(it) for it in items[:50]]
    win_s = originbot_save_s(frames, tmp / "originbot_xy")
    win_rate = 60.0 / (win_s + a.key_s + a.click_s)
    counts = store.counts()
    print(
        f"chromium {browser_ver}; {len(items)} frames 960x544 ({'model' if a.model else 'truth'}"
        f" pre-labels); saved: {counts}"
    )
    print(
        f"Enter -> next frame with its pre-label on screen (n={len(lat)}): "
        f"median {_pct(lat, 50):.1f} ms, p95 {_pct(lat, 95):.1f} ms, max {max(lat):.1f} ms"
        f"  (target p95 <= 100 ms)"
    )
    print(f"app alone (no think time): {60.0 / app_s:.0f} images/min ({app_s * 1e3:.0f} ms each)")
    print(
        f"actions per frame: {n_keys:.2f} keys, {n_clicks:.2f} clicks; assumed {a.key_s} s per "
        f"key, {a.click_s} s per click"
    )
    print(f"scripted user, review: {60.0 / (app_s + human_s):.1f} images/min (target >= 30)")
    print(
        f"OriginBot window, same user: {win_rate:.1f} images/min (a click and Enter each; "
        f"its save {win_s * 1e3:.1f} ms measured)"
    )
    store.close()
    return 0


def _miss(pre: dict | None, gt: dict | None, tol: float) -> bool:
    """Whether the pre-label needs correcting: kind differs, or the point is over tol px off."""
    if pre is None or gt is None:
        return pre is not gt
    if pre["kind"] != gt["kind"]:
        return True
    if gt["kind"] != "point":
        return False
    dx = pre["label"]["x"] - gt["label"]["x"]
    dy = pre["label"]["y"] - gt["label"]["y"]
    return (dx * dx + dy * dy) ** 0.5 > tol


if __name__ == "__main__":
    raise SystemExit(main())
