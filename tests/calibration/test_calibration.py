"""Camera calibration: boards rendered through known lenses are recovered, the mount from a
board on the floor, the lens model's round trips, the collection feedback and the outputs.

The boards are drawn by edgedrive.calibration.synth through the simulator's camera model and
its LensWarp (the renderer's distortion), so a recovered profile checks both directions.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from edgedrive.calibration.boards import Board
from edgedrive.calibration.intrinsics import (
    Collector,
    calibrate,
    camera_info_dict,
    camera_info_yaml,
    profile_from,
    profile_yaml,
    residual_image,
)
from edgedrive.calibration.mount import solve_mount
from edgedrive.calibration.synth import floor_board_pose, random_views, render_board
from edgedrive.camera import Camera, CameraSpec, load_camera
from edgedrive.config import ConfigError

PINHOLE_D = [-0.28, 0.09, 0.0008, -0.0006, -0.012]  # a wide-ish webcam's barrel
FISHEYE_D = [0.06, -0.03, 0.01, -0.002]


def _spec(**kw) -> CameraSpec:
    return CameraSpec(**{**load_camera("originbot_x3").model_dump(), **kw})


def _collect(cam: Camera, board: Board, n: int, seed: int) -> Collector:
    rng = np.random.default_rng(seed)
    col = Collector(board)
    for i, (r, t) in enumerate(random_views(cam, board, n, rng)):
        col.add(f"view{i:02d}", render_board(cam, board, r, t, rng, noise_std=0.5))
    return col


def _assert_recovered(res, spec: CameraSpec) -> None:
    cx, cy = spec.principal_point
    assert abs(res.fx / spec.fx - 1) < 0.005, (res.fx, spec.fx)
    assert abs(res.fy / spec.fy - 1) < 0.005, (res.fy, spec.fy)
    assert abs(res.cx - cx) < 0.5, (res.cx, cx)
    assert abs(res.cy - cy) < 0.5, (res.cy, cy)


def test_pinhole_lens_is_recovered_from_a_checkerboard():
    spec = _spec(cx=470.0, cy=280.0, distortion_model="plumb_bob", distortion=PINHOLE_D)
    cam = Camera(spec)
    board = Board("checkerboard", 10, 7, 0.03)
    col = _collect(cam, board, 24, seed=11)
    assert len(col.views) >= 20, col.rejection_lines()
    res = calibrate(col.views, col.names, col.size, "plumb_bob")
    _assert_recovered(res, spec)
    assert res.distortion[0] == pytest.approx(PINHOLE_D[0], abs=0.01)
    assert res.rms_px < 0.3
    assert len(res.frame_rms_px) == len(res.names) == len(col.views) - len(res.dropped)


def test_fisheye_lens_is_recovered_from_a_charuco_board():
    spec = _spec(
        fx=340.0, fy=338.0, cx=485.0, cy=266.0, distortion_model="equidistant",
        distortion=FISHEYE_D,
    )  # fmt: skip
    cam = Camera(spec)
    board = Board("charuco", 10, 7, 0.03, 0.022, "4x4_50")
    col = _collect(cam, board, 24, seed=1)
    assert len(col.views) >= 18, col.rejection_lines()
    res = calibrate(col.views, col.names, col.size, "equidistant")
    _assert_recovered(res, spec)
    assert res.model == "equidistant" and len(res.distortion) == 4


def test_a_pinhole_fit_of_a_fisheye_is_worse_than_the_fisheye_fit():
    """The model matters: the wrong one leaves a larger reprojection error."""
    spec = _spec(
        fx=300.0, fy=300.0, distortion_model="equidistant", distortion=[0.1, -0.05, 0.02, -0.005]
    )
    board = Board("checkerboard", 10, 7, 0.03)
    col = _collect(Camera(spec), board, 14, seed=3)
    fish = calibrate(col.views, col.names, col.size, "equidistant", outlier_factor=0)
    pin = calibrate(col.views, col.names, col.size, "plumb_bob", outlier_factor=0)
    assert fish.rms_px < pin.rms_px


@pytest.mark.parametrize("kind", ["checkerboard", "charuco"])
def test_mount_is_recovered_from_a_board_on_the_floor(kind):
    spec = _spec(
        distortion_model="plumb_bob", distortion=PINHOLE_D, height_m=0.137, pitch_deg=23.5,
        roll_deg=1.8, yaw_deg=2.0, x_m=0.05, y_m=-0.01,
    )  # fmt: skip
    cam = Camera(spec)
    board = Board(kind, 8, 6, 0.025, 0.018)
    r, t = floor_board_pose(cam, board, 0.42, 0.03)
    img = render_board(cam, board, r, t, np.random.default_rng(0), noise_std=0.5)
    det = board.detect(img)
    assert det is not None
    # The profile the mount calibration starts from: the lens, not the mount.
    m = solve_mount(Camera(_spec(distortion_model="plumb_bob", distortion=PINHOLE_D)), board,
                    det, 0.42, 0.03)  # fmt: skip
    assert abs(m.height_m - spec.height_m) < 0.005
    assert abs(m.pitch_deg - spec.pitch_deg) < 0.5
    assert abs(m.roll_deg - spec.roll_deg) < 0.5
    assert abs(m.yaw_deg - spec.yaw_deg) < 0.5
    assert abs(m.x_m - spec.x_m) < 0.005 and abs(m.y_m - spec.y_m) < 0.005


def test_mount_thickness_raises_the_floor():
    spec = _spec()
    cam = Camera(spec)
    board = Board("checkerboard", 8, 6, 0.025)
    r, t = floor_board_pose(cam, board, 0.4, 0.0)
    det = board.detect(render_board(cam, board, r, t))
    thin = solve_mount(cam, board, det, 0.4, 0.0)
    thick = solve_mount(cam, board, det, 0.4, 0.0, thickness_m=0.004)
    assert thick.height_m - thin.height_m == pytest.approx(0.004)


# -- the lens model -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("model", "coeffs"),
    [("plumb_bob", PINHOLE_D), ("equidistant", FISHEYE_D),
     ("rational_polynomial", [-0.2, 0.05, 0.001, 0.0005, 0.0, 0.02, 0.0, 0.0])],
)  # fmt: skip
def test_distortion_matches_opencv_and_inverts(model, coeffs):
    spec = _spec(distortion_model=model, distortion=coeffs)
    cam = Camera(spec)
    rng = np.random.default_rng(0)
    pts_c = np.column_stack([rng.uniform(-0.4, 0.4, (200, 2)), np.ones(200)])  # optical frame
    if model == "equidistant":
        ref, _ = cv2.fisheye.projectPoints(
            pts_c.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K, np.array(coeffs)
        )
    else:
        ref, _ = cv2.projectPoints(pts_c, np.zeros(3), np.zeros(3), cam.K, np.array(coeffs))
    ideal = pts_c[:, :2] @ np.diag([cam.K[0, 0], cam.K[1, 1]]) + cam.K[:2, 2]
    mine = cam.distort_pixels(ideal)
    assert np.abs(mine - ref.reshape(-1, 2)).max() < 1e-6
    assert np.abs(cam.undistort_pixels(mine) - ideal).max() < 1e-6


def test_render_undistort_project_round_trip():
    """A board on the floor through the lens: each found corner, undistorted and put on the
    floor, lies where it was; and projecting the floor point gives the corner back."""
    spec = _spec(distortion_model="plumb_bob", distortion=PINHOLE_D, roll_deg=2.0)
    cam = Camera(spec)
    board = Board("checkerboard", 8, 6, 0.025)
    r, t = floor_board_pose(cam, board, 0.35, 0.12, yaw_deg=10.0)  # left: more distortion
    det = board.detect(render_board(cam, board, r, t))
    assert det is not None
    # The true floor points: board coordinates -> optical frame -> world (robot at origin).
    r_cw, t_cw = cam.world_to_camera((0.0, 0.0, 0.0))
    world = (det.object_points @ r.T + t - t_cw) @ r_cw  # r_cw.T applied to each row
    assert np.abs(world[:, 2]).max() < 1e-9
    # The finder's corner order of a symmetric board may be turned by half a turn: pair each
    # corner with its nearest truth.
    floor = cam.pixel_to_floor((0.0, 0.0, 0.0), det.image_points)
    pair = np.linalg.norm(floor[:, None, :] - world[None, :, :2], axis=2).argmin(axis=1)
    assert len(set(pair.tolist())) == len(pair)
    truth = world[pair]
    assert np.linalg.norm(floor - truth[:, :2], axis=1).max() < 0.002  # m
    uv = cam.project((0.0, 0.0, 0.0), truth)[:, :2]
    assert np.linalg.norm(uv - det.image_points, axis=1).max() < 0.5  # px
    # Without the lens model the same corners land elsewhere: the undistortion does the work.
    off = Camera(_spec(roll_deg=2.0)).pixel_to_floor((0.0, 0.0, 0.0), det.image_points)
    assert np.linalg.norm(off - truth[:, :2], axis=1).max() > 0.01


def test_pursuit_back_projection_undistorts(tmp_path):
    """The pursuit controller's floor point of a projected floor point is that point."""
    from edgedrive.control.line import load_line_controller

    prof = tmp_path / "lens.yaml"
    spec = _spec(distortion_model="plumb_bob", distortion=PINHOLE_D)
    prof.write_text(profile_yaml(spec, ["test"]))
    cfg = yaml.safe_load(_pursuit_yaml().read_text())
    cfg["camera"] = str(prof)
    path = tmp_path / "pursuit.yaml"
    path.write_text(yaml.safe_dump(cfg))
    ctl = load_line_controller(path)
    pt = np.array([[0.3, 0.2, 0.0]])  # ahead and to the left, where the lens bends rays
    u, v, _ = Camera(spec).project((0.0, 0.0, 0.0), pt)[0]
    x, y = ctl.floor_point(u, v)
    assert (x, y) == pytest.approx((0.3, 0.2), abs=1e-6)
    # The same pixel through a lens-free camera is another floor point.
    plain = Camera(_spec()).pixel_to_floor((0.0, 0.0, 0.0), np.array([[u, v]]))[0]
    assert np.hypot(plain[0] - 0.3, plain[1] - 0.2) > 0.01


def _pursuit_yaml():
    from edgedrive.control.line import CONFIG_DIR, PROFILES

    return CONFIG_DIR / PROFILES["pursuit"]


def test_roll_turns_the_image_counter_clockwise():
    """The camera's right side down: a point ahead and to the right, at the camera's height,
    appears higher in the image (the picture turns counter-clockwise)."""
    cam = Camera(_spec(pitch_deg=0.0, roll_deg=5.0))
    uvz = cam.project((0.0, 0.0, 0.0), np.array([[2.0, -0.5, 0.12]]))  # right, at camera height
    cx, cy = cam.spec.principal_point
    # x_m = 0.06: the point is 1.94 m ahead of the lens; its angle below the axis is the roll's.
    expect = math.atan2(0.5, 1.94)
    assert uvz[0, 1] < cy
    assert math.atan2(cy - uvz[0, 1], uvz[0, 0] - cx) == pytest.approx(math.radians(5.0))
    assert math.atan2(uvz[0, 0] - cx, 600.0) == pytest.approx(expect, abs=0.01)
    level = Camera(_spec(pitch_deg=0.0))
    assert level.project((0.0, 0.0, 0.0), np.array([[2.0, -0.5, 0.12]]))[0, 1] == pytest.approx(
        level.spec.principal_point[1]
    )


def test_distortion_fields_are_validated():
    with pytest.raises(ConfigError, match="distortion"):
        from edgedrive.config import validate

        validate(CameraSpec, {**_spec().model_dump(), "distortion_model": "plumb_bob",
                              "distortion": [0.1, 0.0]})  # fmt: skip
    with pytest.raises(ConfigError, match="distortion_model"):
        from edgedrive.config import validate

        validate(CameraSpec, {**_spec().model_dump(), "distortion_model": "kb8"})
    with pytest.raises(ConfigError, match="roll_deg"):
        from edgedrive.config import validate

        validate(CameraSpec, {**_spec().model_dump(), "roll_deg": 90.0})


# -- the renderer -------------------------------------------------------------------------


def _render(spec: CameraSpec, seed: int = 3):
    from edgedrive.sim.conditions import get_condition, sample
    from edgedrive.sim.render import Renderer, Scene
    from edgedrive.sim.world import load_world

    rng = np.random.default_rng(seed)
    app = sample("shadows", get_condition("shadows"), rng)
    world = load_world("oval")
    r = Renderer(Camera(spec), Scene(world, app, rng), rng)
    pose = (float(world.path.points[5][0]), float(world.path.points[5][1]),
            float(world.path.yaw[5]))  # fmt: skip
    crop = Camera(spec).line_crop_rows()
    return r, [r.render(pose, angular_z=0.4), r.render(pose, rows=crop)]


@pytest.mark.parametrize("name", ["originbot_x3", "turtlebot4_yolo", "donkey_160x120"])
def test_profiles_without_distortion_render_on_the_planar_path(name):
    """A profile without distortion (or with all-zero coefficients) keeps the planar path,
    byte for byte."""
    base = load_camera(name)
    r0, plain = _render(base)
    zeros = CameraSpec(**{**base.model_dump(), "distortion_model": "plumb_bob",
                          "distortion": [0.0] * 5, "roll_deg": 0.0})  # fmt: skip
    r1, explicit = _render(zeros)
    assert r0.lens is None and r1.lens is None
    for a, b in zip(plain, explicit, strict=True):
        assert np.array_equal(a, b)


def test_a_distorted_camera_sees_the_line_where_its_label_says():
    """The renderer bends the floor through the lens, and the label (Camera.project) bends
    with it: the dark tape's centre on the crop's middle row is at the label's x."""
    from edgedrive.sim.simulator import Simulator

    spec = _spec(distortion_model="plumb_bob", distortion=PINHOLE_D)
    for camera, distorted in ((spec, True), (_spec(), False)):
        sim = Simulator("oval", camera=camera, condition="nominal", seed=0)
        obs = sim.reset(pose=_off_centre_pose(sim))
        top, _ = sim.crop_rows
        img = getattr(obs.image, "data", obs.image)
        row = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)[top + 112].astype(float)
        dark = np.flatnonzero(row < row.min() + 0.5 * (np.median(row) - row.min()))
        centre = (dark.min() + dark.max()) / 2
        assert obs.truth.line_visible
        assert abs(centre - obs.truth.line_x_px) < 3.0, (distorted, centre, obs.truth.line_x_px)
        if distorted:
            lens_x = obs.truth.line_x_px
        else:
            plain_x = obs.truth.line_x_px
    assert abs(plain_x - 480) > 250  # far from the centre
    assert abs(lens_x - plain_x) > 5.0  # the lens moved the line in the image


def _off_centre_pose(sim) -> tuple[float, float, float]:
    """The start pose turned 0.12 rad to the right, so the line is far left of the image's
    centre, where the lens bends it most."""
    x, y, yaw = sim.start_pose()
    return (x, y, yaw - 0.12)


# -- collection feedback and outputs ------------------------------------------------------


def test_collector_counts_and_names_blurred_duplicate_and_empty_frames():
    cam = Camera(_spec())
    board = Board("checkerboard", 10, 7, 0.03)
    rng = np.random.default_rng(4)
    views = random_views(cam, board, 4, rng)
    col = Collector(board)
    verdicts = [col.add(f"v{i}", render_board(cam, board, r, t)) for i, (r, t) in enumerate(views)]
    assert [v.status for v in verdicts] == ["accepted"] * 4
    assert col.add("same", render_board(cam, board, *views[0])).status == "duplicate"
    blurred = render_board(cam, board, *random_views(cam, board, 1, rng)[0], blur_sigma=3.0)
    assert col.add("soft", blurred).status == "blurred"
    assert col.add("wall", np.full((544, 960), 128, np.uint8)).status == "no board"
    assert col.add("small", np.zeros((100, 100), np.uint8)).status == "wrong size"
    assert col.rejected == {"duplicate": 1, "blurred": 1, "no board": 1, "wrong size": 1}
    lines = "\n".join(col.rejection_lines())
    for name in ("same", "soft", "wall", "small"):
        assert name in lines
    cov = col.coverage()
    assert set(cov) == {"x", "y", "size", "skew"} and all(0 < v <= 1 for v in cov.values())


def test_outputs_profile_camera_info_and_residuals(tmp_path):
    spec = _spec(cx=470.0, cy=280.0, distortion_model="plumb_bob", distortion=PINHOLE_D)
    board = Board("checkerboard", 10, 7, 0.03)
    col = _collect(Camera(spec), board, 8, seed=5)
    res = calibrate(col.views, col.names, col.size, "plumb_bob")
    base = load_camera("originbot_x3")
    out = profile_from(res, base, "my_x3")
    path = tmp_path / "p.yaml"
    path.write_text(profile_yaml(out, ["a header"]))
    back = load_camera(str(path))
    assert back == out
    assert (back.height_m, back.pitch_deg, back.x_m) == (base.height_m, base.pitch_deg, base.x_m)
    assert back.distortion_model == "plumb_bob" and len(back.distortion) == 5
    info = yaml.safe_load(camera_info_yaml(out, "my_x3"))
    assert info == camera_info_dict(out, "my_x3")
    assert (info["image_width"], info["image_height"], info["camera_name"]) == (960, 544, "my_x3")
    k = info["camera_matrix"]
    assert (k["rows"], k["cols"]) == (3, 3)
    assert k["data"][0] == pytest.approx(res.fx, abs=1e-3)
    assert k["data"][2] == pytest.approx(res.cx, abs=1e-3)
    assert info["distortion_coefficients"]["data"] == pytest.approx(list(res.distortion))
    assert info["projection_matrix"]["cols"] == 4 and len(info["projection_matrix"]["data"]) == 12
    assert info["rectification_matrix"]["data"] == [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    png = residual_image(res)
    assert png.shape[1] >= 960 and png.shape[0] > 544 and png.dtype == np.uint8


def test_cli_calibrates_a_folder_and_then_the_mount(tmp_path, capsys):
    from edgedrive.cli import main

    spec = _spec(cx=470.0, cy=280.0, distortion_model="plumb_bob", distortion=PINHOLE_D,
                 height_m=0.13, pitch_deg=21.0, roll_deg=1.0)  # fmt: skip
    cam = Camera(spec)
    board = Board("checkerboard", 10, 7, 0.03)
    rng = np.random.default_rng(2)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i, (r, t) in enumerate(random_views(cam, board, 12, rng)):
        cv2.imwrite(str(frames / f"f{i:02d}.png"), render_board(cam, board, r, t, rng))
    cv2.imwrite(str(frames / "z_blank.png"), np.full((544, 960, 3), 128, np.uint8))
    out = tmp_path / "cal" / "x3.yaml"
    argv = ["calibrate", "camera", str(frames), "--squares", "10x7", "--square", "0.03",
            "--base", "originbot_x3", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "rejected 1 no board: z_blank.png" in text
    assert "RMS reprojection error" in text
    assert (tmp_path / "cal" / "x3.camera_info.yaml").is_file()
    assert cv2.imread(str(tmp_path / "cal" / "x3.residuals.png")) is not None
    got = load_camera(str(out))
    assert abs(got.fx / spec.fx - 1) < 0.005 and got.height_m == 0.12  # the base's mount
    floor = tmp_path / "floor.png"
    cv2.imwrite(str(floor), render_board(cam, board, *floor_board_pose(cam, board, 0.45, 0.0)))
    mounted = tmp_path / "x3m.yaml"
    argv = ["calibrate", "mount", str(floor), "--profile", str(out), "--squares", "10x7",
            "--square", "0.03", "--board-x", "0.45", "--out", str(mounted)]  # fmt: skip
    assert main(argv) == 0
    m = load_camera(str(mounted))
    assert abs(m.height_m - 0.13) < 0.005 and abs(m.pitch_deg - 21.0) < 0.5
    assert abs(m.roll_deg - 1.0) < 0.5 and m.fx == got.fx


def test_cli_refuses_too_few_views_in_one_line(tmp_path, capsys):
    from edgedrive.cli import main

    frames = tmp_path / "frames"
    frames.mkdir()
    cv2.imwrite(str(frames / "a.png"), np.full((120, 160, 3), 128, np.uint8))
    argv = ["calibrate", "camera", str(frames), "--squares", "10x7", "--square", "0.03",
            "--base", "donkey_160x120", "--out", str(tmp_path / "o.yaml")]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "at least 3" in err
    assert not (tmp_path / "o.yaml").exists()


def test_board_arguments_are_checked():
    with pytest.raises(ConfigError, match="--marker"):
        Board("charuco", 7, 5, 0.04, 0.05)
    with pytest.raises(ConfigError, match="--squares"):
        Board("checkerboard", 2, 5, 0.04)
    with pytest.raises(ConfigError, match="--dictionary"):
        Board("charuco", 20, 20, 0.04, 0.03, "4x4_50")  # 200 markers in a 50-marker dictionary
    from edgedrive.calibration.boards import parse_squares

    with pytest.raises(ConfigError, match="COLSxROWS"):
        parse_squares("nine by six")


def test_camera_node_camera_info_carries_the_distortion():
    pytest.importorskip("sensor_msgs.msg")
    from edgedrive.ros.nodes.camera import camera_info_message

    spec = _spec(distortion_model="equidistant", distortion=FISHEYE_D)
    msg = camera_info_message(spec, None)
    assert msg.distortion_model == "equidistant"
    assert list(msg.d) == pytest.approx(FISHEYE_D)
    plain = camera_info_message(load_camera("originbot_x3"), None)
    assert plain.distortion_model == "plumb_bob" and list(plain.d) == [0.0] * 5
    assert list(plain.k) == [600.0, 0.0, 479.5, 0.0, 600.0, 271.5, 0.0, 0.0, 1.0]


def test_cli_draws_a_board_that_is_found_again(tmp_path, capsys):
    from edgedrive.cli import main

    out = tmp_path / "board.png"
    argv = ["calibrate", "board", "--board", "charuco", "--squares", "7x5", "--square", "0.04",
            "--marker", "0.03", "--dpi", "150", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    assert "236 px a square" in capsys.readouterr().out  # 40 mm at 150 dpi
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    board = Board("charuco", 7, 5, 0.04, 0.03)
    det = board.detect(img)
    assert det is not None and det.complete


def test_cli_reads_the_views_from_a_bag(tmp_path, capsys):
    """A bag's image topic through edgedrive.data.bag's reader; every 2nd frame."""
    from edgedrive.cli import main
    from edgedrive.data.bag import BagRecorder
    from edgedrive.types import Image

    spec = _spec(cx=470.0, cy=280.0, distortion_model="plumb_bob", distortion=PINHOLE_D)
    cam = Camera(spec)
    board = Board("checkerboard", 10, 7, 0.03)
    rng = np.random.default_rng(6)
    bag = tmp_path / "bag"
    with BagRecorder(bag, image_format="raw") as rec:
        for i, (r, t) in enumerate(random_views(cam, board, 16, rng)):
            bgr = cv2.cvtColor(render_board(cam, board, r, t, rng), cv2.COLOR_GRAY2BGR)
            rec.write_image(i * 0.1, Image(stamp=i * 0.1, data=bgr))
    out = tmp_path / "x3.yaml"
    argv = ["calibrate", "camera", str(bag), "--image-topic", "/image_raw", "--every", "2",
            "--squares", "10x7", "--square", "0.03", "--base", "originbot_x3", "--out",
            str(out)]  # fmt: skip
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "8 frames read: 8 accepted" in text
    got = load_camera(str(out))
    assert abs(got.fx / spec.fx - 1) < 0.005 and abs(got.cx - 470.0) < 1.0
