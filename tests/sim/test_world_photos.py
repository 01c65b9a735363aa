"""`edgedrive world from-photos`: a world photographed by the simulator's own camera (a pinhole
phone camera, from known poses, with an ArUco marker printed on its floor) is reconstructed with
its line within 2 cm of the truth; photos without the marker are counted and named; none usable
is exit 1 with the reason."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edgedrive.cli import main
from edgedrive.errors import UserError
from edgedrive.sim import floor_photos as fp
from edgedrive.sim.path import Path as LinePath
from edgedrive.sim.world import load_world

MARKER = fp.MarkerSpec("aruco", 0.18, marker_id=3)
TOLERANCE_M = 0.02


def _truth(folder: Path) -> Path:
    """A 3.2 x 2.4 m wood floor, the marker at (0.2, -0.1), a 6 m loop with tight-ish bends."""
    folder.mkdir()
    img = fp.floor_with_marker((3.2, 2.4), 0.002, MARKER, (0.2, -0.1), seed=4)
    cv2.imwrite(str(folder / "floor.png"), img)
    t = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    wps = [[round(1.1 * math.cos(a) + 0.15 * math.cos(3 * a), 4), round(0.75 * math.sin(a), 4)]
           for a in t]  # fmt: skip
    world = {
        "name": "truth",
        "floor": {"size": [3.2, 2.4], "image": "floor.png", "image_resolution": 0.002},
        "line": {"waypoints": wps, "width": 0.02, "color": [25, 25, 25]},
    }
    (folder / "world.yaml").write_text(yaml.safe_dump(world))
    return folder / "world.yaml"


def _distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each point of ``a`` to the closed polyline ``b`` (m)."""
    b2 = np.vstack([b, b[:1]])
    p0, seg = b2[:-1], np.diff(b2, axis=0)
    t = np.clip(((a[:, None] - p0[None]) * seg[None]).sum(-1) / (seg**2).sum(-1), 0, 1)
    near = p0[None] + t[..., None] * seg[None]
    return np.linalg.norm(near - a[:, None], axis=-1).min(axis=1)


@pytest.fixture(scope="module")
def photographed(tmp_path_factory):
    """The truth world, 4 photos of it with the marker, one without, one unreadable file, and
    the CLI run over all of them."""
    root = tmp_path_factory.mktemp("wp")
    truth = _truth(root / "truth")
    world = load_world(truth)
    shots = root / "photos"
    shots.mkdir()
    for k in range(4):
        yaw = k * math.pi / 2 + 0.3
        pose = (0.2 - 1.4 * math.cos(yaw), -0.1 - 1.4 * math.sin(yaw), yaw)
        img = fp.render_photo(world, pose, 1.3, 45, seed=k)
        cv2.imwrite(str(shots / f"p{k}.jpg"), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    # Looking out over the floor's corner, far from the marker: no marker in view.
    away = fp.render_photo(world, (1.0, 0.8, math.radians(40)), 1.3, 45, seed=9)
    cv2.imwrite(str(shots / "away.jpg"), away)
    (shots / "broken.jpg").write_bytes(b"not a jpeg")
    out = root / "recon"
    return root, truth, shots, out


@pytest.fixture(scope="module")
def cli_run(photographed):
    import contextlib
    import io

    root, truth, shots, out = photographed
    err, stdout = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(stdout):
        code = main(["world", "from-photos", str(shots), "--marker", "aruco:0.18:id=3",
                     "--out", str(out)])  # fmt: skip
    return code, stdout.getvalue(), err.getvalue()


def test_line_is_within_2cm_of_the_truth(photographed, cli_run) -> None:
    root, truth, _, out = photographed
    code, stdout, err = cli_run
    assert code == 0, err
    report = json.loads((out / "report.json").read_text())
    rec = load_world(out / "world.yaml")  # what sim, record and eval read
    assert rec.floor.image == str((out / "floor.png").resolve())
    assert rec.line.closed
    marker_xy = np.array(report["marker_xy_m"])
    # Reconstructed world frame -> the truth's: the marker lies at (0.2, -0.1) there.
    got = rec.path.points - marker_xy + np.array([0.2, -0.1])
    true = load_world(truth).path.points
    d = np.concatenate([_distances(got, true), _distances(true, got)])
    assert d.mean() <= TOLERANCE_M and d.max() <= TOLERANCE_M, (d.mean(), d.max())
    assert abs(rec.path.length - load_world(truth).path.length) < 0.05
    assert report["line"]["tape"] == "dark" and 0.012 <= rec.line.width <= 0.03
    assert max(rec.line.color) < 90  # the tape's own (dark) colour
    assert (out / "check.png").stat().st_size > 10_000


def test_skipped_photos_are_counted_and_named(cli_run, photographed) -> None:
    out = photographed[3]
    code, stdout, err = cli_run
    assert code == 0
    assert "6 photos: 4 used, 2 skipped (no marker 1, other marker 0, unreadable 1)" in stdout
    assert "skipped away.jpg: no marker" in err and "skipped broken.jpg: unreadable" in err
    report = json.loads((out / "report.json").read_text())
    status = {p["name"]: p["status"] for p in report["photos"]}
    assert status == {"away.jpg": "no_marker", "broken.jpg": "unreadable", "p0.jpg": "used",
                      "p1.jpg": "used", "p2.jpg": "used", "p3.jpg": "used"}  # fmt: skip


def test_the_world_renders_with_the_photographed_floor(photographed, cli_run) -> None:
    """The simulator drives the reconstruction; its camera sees the photographed floor."""
    from edgedrive.sim.simulator import Simulator

    out = photographed[3]
    sim = Simulator(out / "world.yaml", condition="nominal", seed=0)
    obs = sim.reset()
    assert obs.image is not None and obs.truth is not None
    floor = cv2.imread(str(out / "floor.png"))
    # The baked texture is the floor image (under nominal light's small gain) with the line.
    tex = sim.scene.texture.astype(np.float32)
    ratio = np.median(tex[..., 1]) / np.median(floor[..., 1].astype(np.float32))
    assert 0.9 < ratio < 1.1


def test_zero_usable_photos_is_exit_1_with_the_reason(photographed, capsys) -> None:
    root, _, shots, _ = photographed
    only = root / "only_away"
    only.mkdir()
    (only / "away.jpg").write_bytes((shots / "away.jpg").read_bytes())
    code = main(["world", "from-photos", str(only), "--marker", "aruco:0.18",
                 "--out", str(root / "none")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 1
    assert err.count("\n") == 0 and "no usable photo" in err and "away.jpg" in err, err
    assert not (root / "none").exists()


def test_trace_follows_an_open_line_through_its_crossing() -> None:
    """A top-down image of an open figure eight (its ends at one lobe's tip): traced end to end,
    straight through the crossing, to a fraction of the tape's width."""
    res = 0.002
    img = np.full((700, 1000, 3), (150, 170, 190), np.uint8)
    u = np.linspace(np.pi / 2 + 0.5, 2.5 * np.pi - 0.5, 400)
    path = LinePath(np.stack([1.0 + 0.6 * np.sin(u), 0.7 + 0.3 * np.sin(2 * u)], axis=1), False)
    px = path.points / res
    px[:, 1] = 1.4 / res - px[:, 1]  # texel rows go down, y up
    thick = int(0.02 / res)
    cv2.polylines(img, [np.round(px * 16).astype(np.int32)], False, (30, 30, 30), thick,
                  cv2.LINE_AA, 4)  # fmt: skip
    tape = fp.trace_tape(img, np.ones(img.shape[:2], bool), res, None, "dark", 0.02)
    assert not tape.closed
    got = tape.points_px
    d = np.linalg.norm(got[:, None] - px[None], axis=-1).min(axis=1) * res
    # Only the ends stray: the tape's round cap reaches half a width past the centreline.
    assert d.mean() < 0.003 and d.max() < 0.012, (d.mean(), d.max())
    length = np.hypot(*np.diff(got, axis=0).T).sum() * res
    assert abs(length - path.length) < 0.04, (length, path.length)  # both ends reached


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("aruco", "expected aruco:SIZE_M"),
        ("aruco:big", "must be a number"),
        ("aruco:5", "0.01 to 2 m"),
        ("aruco:0.1:dict=9x9_7", "unknown ArUco dictionary"),
        ("aruco:0.1:colour=red", "unknown option"),
        ("checkerboard:8x6:0.03", "COLS + ROWS is odd"),
        ("checkerboard:9:0.03", "COLSxROWS"),
    ],
)
def test_bad_marker_text_is_one_clear_error(text: str, expect: str) -> None:
    with pytest.raises(UserError, match=re.escape(expect)):
        fp.parse_marker(text)


def test_marker_and_tape_colour_parse() -> None:
    assert fp.parse_marker("aruco:0.15:dict=5x5_100:id=7") == fp.MarkerSpec(
        "aruco", 0.15, "5x5_100", 7
    )
    assert fp.parse_marker("checkerboard:9x6:0.025").corners == (9, 6)
    assert fp.parse_tape_color("#2040C0") == (32, 64, 192)
    assert fp.parse_tape_color("Dark") == "dark"
    with pytest.raises(UserError, match="#RRGGBB"):
        fp.parse_tape_color("blue")


def test_world_marker_prints_a_detectable_marker_at_its_size(tmp_path, capsys) -> None:
    from PIL import Image

    out = tmp_path / "m.png"
    assert main(["world", "marker", "--out", str(out), "--size", "0.1", "--id", "7"]) == 0
    assert "--marker aruco:0.1" in capsys.readouterr().out
    with Image.open(out) as im:
        dpi = im.info["dpi"]
    assert round(dpi[0]) == 300
    img = cv2.imread(str(out))
    dets = fp.detect_markers(img, fp.MarkerSpec("aruco", 0.1))
    assert [d.marker_id for d in dets] == [7]
    side_px = np.linalg.norm(dets[0].image_points[1] - dets[0].image_points[0])
    assert side_px / 300 * 0.0254 == pytest.approx(0.1, rel=0.01)


def test_checkerboard_is_found_the_same_way_round_from_every_side(tmp_path) -> None:
    """A 9x6 board photographed from four sides: each photo's homography maps the floor as
    the camera truly does (the detector's row order and the board's 180-degree symmetry are
    resolved the same way in every photo), within a pixel across the board."""
    from edgedrive.camera import Camera, CameraSpec

    board = fp.parse_marker("checkerboard:9x6:0.03")
    center = (0.3, 0.1)
    cv2.imwrite(str(tmp_path / "floor.png"),
                fp.floor_with_marker((2.0, 1.6), 0.002, board, center, texture="tiles"))  # fmt: skip
    world = {
        "name": "board",
        "floor": {"size": [2.0, 1.6], "image": "floor.png", "image_resolution": 0.002},
        "line": {"waypoints": [[-0.8, -0.7], [0.8, -0.7]], "closed": False},
    }
    (tmp_path / "w.yaml").write_text(yaml.safe_dump(world))
    w = load_world(tmp_path / "w.yaml")
    cam = Camera(CameraSpec(name="phone", width=960, height=720, fx=750, fy=750, height_m=1.0,
                            pitch_deg=50))  # fmt: skip
    probe = fp.marker_square(board) * 1.5
    for k in range(4):
        yaw = k * math.pi / 2 + 0.4
        pose = (center[0] - 1.0 * math.cos(yaw), center[1] - 1.0 * math.sin(yaw), yaw)
        img = fp.render_photo(w, pose, 1.0, 50, size=(960, 720), fx=750, seed=k)
        (det,) = fp.detect_markers(img, board)
        true = fp._apply(cam.floor_homography(pose), probe + np.array(center))
        got = fp._apply(det.homography, probe)
        assert np.abs(got - true).max() < 1.0, (k, got - true)
