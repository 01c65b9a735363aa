"""``edgedrive calibrate camera`` on 40 frames: the whole command, timed, against its target.

One command::

    nice .venv/bin/python benchmarks/bench_calibrate.py --frames 40 --repeats 3

The frames are boards rendered through a known lens (edgedrive.calibration.synth: the
simulator's camera model and LensWarp), 960x544 JPEG files in a folder, made once before the
timing. Each case runs the command in-process (``edgedrive.cli.main``) ``--repeats`` times;
the medians are printed with the recovered focal length and principal point against the truth:

* ``checkerboard, pinhole``: a 10x7 checkerboard through a plumb_bob lens;
* ``charuco, fisheye``: a 10x7 ChArUco board through an equidistant lens;
* baseline, in the same run on the same files: reading and decoding them
  (``cv2.imread``), what any command that looks at every frame pays.

Target (issue 30): under 60 s for 40 frames on 2 cores.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from edgedrive.calibration.boards import Board
from edgedrive.calibration.synth import random_views, render_board
from edgedrive.camera import Camera, CameraSpec, load_camera
from edgedrive.cli import main

TARGET_S = 60.0

CASES = {
    "checkerboard, pinhole": (
        Board("checkerboard", 10, 7, 0.03),
        {"cx": 470.0, "cy": 280.0, "distortion_model": "plumb_bob",
         "distortion": [-0.28, 0.09, 0.0008, -0.0006, -0.012]},
        "pinhole",
    ),
    "charuco, fisheye": (
        Board("charuco", 10, 7, 0.03, 0.022, "4x4_50"),
        {"fx": 340.0, "fy": 338.0, "cx": 485.0, "cy": 266.0, "distortion_model": "equidistant",
         "distortion": [0.06, -0.03, 0.01, -0.002]},
        "fisheye",
    ),
}  # fmt: skip


def make_frames(folder: Path, cam: Camera, board: Board, n: int) -> None:
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True)
    for i, (r, t) in enumerate(random_views(cam, board, n, rng)):
        img = render_board(cam, board, r, t, rng, noise_std=1.0)
        cv2.imwrite(str(folder / f"frame{i:03d}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 95])


def main_bench() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40, help="frames per case (default: 40)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per case (default: 3)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        worst = 0.0
        for name, (board, lens, model) in CASES.items():
            spec = CameraSpec(**{**load_camera("originbot_x3").model_dump(), **lens})
            folder = root / name.replace(", ", "_")
            make_frames(folder, Camera(spec), board, args.frames)
            files = sorted(folder.iterdir())
            decode, full = [], []
            for k in range(args.repeats):
                t0 = time.perf_counter()
                for f in files:
                    cv2.imread(str(f))
                decode.append(time.perf_counter() - t0)
                out = root / f"{folder.name}_{k}.yaml"
                argv = ["calibrate", "camera", str(folder), "--board", board.kind,
                        "--squares", f"{board.cols}x{board.rows}", "--square", str(board.square_m),
                        "--model", model, "--base", "originbot_x3", "--out", str(out)]  # fmt: skip
                if board.kind == "charuco":
                    argv += ["--marker", str(board.marker_m), "--dictionary", board.dictionary]
                t0 = time.perf_counter()
                with contextlib.redirect_stdout(io.StringIO()):
                    code = main(argv)
                full.append(time.perf_counter() - t0)
                if code != 0:
                    print(f"{name}: calibrate camera exited {code}")
                    return 1
            got = load_camera(str(out))
            cx, cy = spec.principal_point
            med = statistics.median(full)
            worst = max(worst, med)
            print(
                f"{name}: calibrate camera {med:.2f} s for {len(files)} frames "
                f"({med / len(files) * 1000:.0f} ms a frame; baseline decode "
                f"{statistics.median(decode) * 1000:.0f} ms in all); fx {got.fx:.2f} "
                f"(truth {spec.fx}), cx {got.cx:.2f} ({cx}), cy {got.cy:.2f} ({cy})"
            )
        verdict = "meets" if worst < TARGET_S else "MISSES"
        print(f"slowest case {worst:.2f} s: {verdict} the {TARGET_S:.0f} s target")
        return 0 if worst < TARGET_S else 1


if __name__ == "__main__":
    raise SystemExit(main_bench())
