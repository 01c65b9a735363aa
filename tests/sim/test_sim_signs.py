"""Signs and obstacles in the simulator: rendering, ground truth, lidar, motion and collisions."""

import math

import numpy as np
import pytest

from edgedrive.camera import CameraSpec
from edgedrive.config import ConfigError, validate
from edgedrive.signs import SIGN_CLASSES, sign_index
from edgedrive.sim.lidar import LidarSpec
from edgedrive.sim.objects import Route, WorldObjects
from edgedrive.sim.sign_data import LABEL_MIN_HEIGHT_PX, LABEL_MIN_VISIBLE_FRACTION, in_label_view
from edgedrive.sim.sign_faces import SIGN_CENTER_HEIGHT_M, SIGN_SIZE_M, draw_sign_face
from edgedrive.sim.simulator import Simulator
from edgedrive.sim.world import MotionSpec, WorldSpec, load_world
from edgedrive.types import Twist

# A level camera at the height of a sign's centre, so a sign straight ahead is centred.
CAM = CameraSpec(
    width=300, height=150, fx=190.0, fy=190.0, height_m=SIGN_CENTER_HEIGHT_M, pitch_deg=0.0
)
NO_NOISE = LidarSpec(noise_std=0.0)


def _world(signs=(), obstacles=(), walls=False) -> WorldSpec:
    return WorldSpec(
        name="t",
        floor={"size": [6.0, 3.0], "texture": "plain"},
        line={"closed": False, "waypoints": [[-2.8, 0.0], [0.0, 0.0], [2.8, 0.0]]},
        signs=list(signs),
        obstacles=list(obstacles),
        walls=walls,
    )


def _sim(world: WorldSpec, **kw) -> Simulator:
    # A coarse floor texture: these tests are about the objects, and baking it is the slow part.
    kw = {"texture_resolution": 0.01, **kw}
    return Simulator(world, camera=CAM, lidar=NO_NOISE, condition="nominal", seed=0, **kw)


def _shape_extent(name: str) -> tuple[float, float]:
    """Horizontal and vertical extent of a face's shape, as fractions of the face."""
    a = draw_sign_face(name, 256)[..., 3] > 127
    cols, rows = np.flatnonzero(a.any(axis=0)), np.flatnonzero(a.any(axis=1))
    return (cols[-1] - cols[0] + 1) / 256, (rows[-1] - rows[0] + 1) / 256


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 0


def test_sign_straight_ahead_has_the_pinhole_box():
    depth = 1.2
    sign = {"class_name": "left_Uturn", "x": depth, "y": 0.0, "yaw_deg": 180}
    sim = _sim(_world([sign]))
    obs = sim.reset(pose=(0.0, 0.0, 0.0))
    assert len(obs.signs) == 1
    st = obs.signs[0]
    ex, ey = _shape_extent("left_Uturn")
    assert st.class_id == sign_index("left_Uturn") and st.class_name == "left_Uturn"
    assert st.height_px == pytest.approx(CAM.fy * SIGN_SIZE_M * ey / depth, rel=0.02)
    assert st.width_px == pytest.approx(CAM.fx * SIGN_SIZE_M * ex / depth, rel=0.02)
    # Centred on the principal point (pixel-edge coordinates: centre of pixel i is i + 0.5).
    cx, cy = CAM.principal_point
    assert (st.box_xyxy[0] + st.box_xyxy[2]) / 2 == pytest.approx(cx + 0.5, abs=0.3)
    assert (st.box_xyxy[1] + st.box_xyxy[3]) / 2 == pytest.approx(cy + 0.5, abs=0.3)
    assert st.distance_m == pytest.approx(depth, abs=1e-6)
    assert st.depth_m == pytest.approx(depth, abs=1e-6)
    assert st.facing and st.view_angle_deg == pytest.approx(0.0, abs=1e-6)
    assert st.visible_fraction == pytest.approx(1.0, abs=1e-6)
    assert not st.truncated and in_label_view(st)
    # The rendered pixels agree: what changed against the same episode without the sign is
    # the face (and its post below it), inside the box.
    bare = _sim(_world()).reset(pose=(0.0, 0.0, 0.0)).image.data
    diff = _changed(obs.image.data, bare)
    rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
    assert cols[0] >= st.box_xyxy[0] - 1 and cols[-1] + 1 <= st.box_xyxy[2] + 1
    assert abs(rows[0] - st.box_xyxy[1]) <= 1
    assert rows[-1] > st.box_xyxy[3]  # the post goes on down to the floor


def test_nearer_box_occludes_a_farther_sign_and_a_farther_one_does_not():
    sign = {"class_name": "stop", "x": 1.5, "y": 0.0, "yaw_deg": 180}
    # A 4 cm wide box 0.8 m ahead, shifted left so that it hides part of the face.
    box = {"type": "box", "center": [0.8, 0.02], "size": [0.04, 0.04, 0.3]}
    alone = _sim(_world([sign])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    hidden = _sim(_world([sign], [box])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert alone.visible_fraction == pytest.approx(1.0, abs=1e-6)
    assert 0.2 < hidden.visible_fraction < 0.9
    assert hidden.box_xyxy == alone.box_xyxy  # the box is amodal
    wide = {"type": "box", "center": [0.8, 0.0], "size": [0.04, 0.2, 0.3]}
    gone = _sim(_world([sign], [wide])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert gone.visible_fraction == 0.0 and not in_label_view(gone)
    behind = {"type": "box", "center": [2.0, 0.0], "size": [0.1, 0.6, 0.5]}
    front = _sim(_world([sign], [behind])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert front.visible_fraction == pytest.approx(1.0, abs=1e-6)


def test_sign_behind_the_camera_is_not_drawn():
    bare = _sim(_world()).reset(pose=(0.0, 0.0, 0.0)).image.data
    behind = {"class_name": "stop", "x": -0.5, "y": 0.0, "yaw_deg": 0}
    obs = _sim(_world([behind])).reset(pose=(0.0, 0.0, 0.0))
    assert obs.signs == []
    assert np.array_equal(obs.image.data, bare)
    # A sign beside the camera, half in front of it and half behind: only its front part is
    # drawn, at the left border (it stands on the left), and nothing else changes.
    beside = {"class_name": "speed_10", "x": 0.0, "y": 0.1, "yaw_deg": -90, "size": 0.3}
    obs = _sim(_world([beside])).reset(pose=(0.0, 0.0, 0.0))
    diff = _changed(obs.image.data, bare)
    cols = np.flatnonzero(diff.any(axis=0))
    assert len(cols) > 0 and cols.max() < CAM.principal_point[0]
    assert all(not in_label_view(s) for s in obs.signs)


def test_truncated_sign_at_the_image_border():
    # Left of the view's edge: the camera sees about half of the face.
    half_fov = math.atan2(CAM.width / 2, CAM.fx)
    y = 1.0 * math.tan(half_fov)
    sign = {"class_name": "left_Uturn", "x": 1.0, "y": y, "yaw_deg": 180}
    st = _sim(_world([sign])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert st.truncated and st.box_xyxy[0] == 0.0
    assert 0.3 < st.visible_fraction < 0.7


def test_a_speed_signs_leading_digit_is_accounted_for_apart():
    # Level with the sign, 1 m away; the image border crosses the face 40% from its left
    # edge: the leading digit (on the face's left, the viewer's left) is mostly outside.
    edge = math.tan(math.atan2(CAM.width / 2, CAM.fx))
    left = {"class_name": "speed_30", "x": 1.0, "y": edge - 0.1 * SIGN_SIZE_M, "yaw_deg": 180}
    st = _sim(_world([left])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert st.truncated and in_label_view(st) and st.visible_fraction > 0.55
    assert st.legend_visible_fraction is not None and st.legend_visible_fraction < 0.5
    # The mirror placement cuts the face's right side: the digit is all there.
    right = {**left, "y": -left["y"]}
    st = _sim(_world([right])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert st.truncated and st.legend_visible_fraction == pytest.approx(1.0, abs=1e-6)
    # A thin post in front of the digit's middle hides part of it, and less of the face.
    centred = {**left, "y": 0.0}
    digit_y = (0.5 - 0.37) * SIGN_SIZE_M  # the leading digit's centre, left of the face's
    post = {"type": "cylinder", "center": [0.8, digit_y * 0.8], "radius": 0.006, "height": 0.4}
    clear = _sim(_world([centred])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    st = _sim(_world([centred], [post])).reset(pose=(0.0, 0.0, 0.0)).signs[0]
    assert clear.legend_visible_fraction == pytest.approx(1.0, abs=1e-6)
    assert st.legend_visible_fraction < st.visible_fraction < 1.0
    # Faces named by their shape and whole symbol have no legend.
    stop = _sim(_world([{**centred, "class_name": "stop"}])).reset(pose=(0.0, 0.0, 0.0))
    assert stop.signs[0].legend_visible_fraction is None


def test_label_rule_flags_small_and_back_facing_signs():
    far = {"class_name": "bump", "x": 2.8, "y": 0.0, "yaw_deg": 180}
    back = {"class_name": "bump", "x": 0.8, "y": 0.3, "yaw_deg": 0}
    obs = _sim(_world([far, back])).reset(pose=(0.0, 0.0, 0.0))
    by_index = {s.index: s for s in obs.signs}
    small, rear = by_index[0], by_index[1]
    assert small.height_px < LABEL_MIN_HEIGHT_PX and not in_label_view(small)
    assert small.visible_fraction >= LABEL_MIN_VISIBLE_FRACTION
    assert not rear.facing and rear.view_angle_deg > 90 and not in_label_view(rear)


def test_a_dim_condition_dims_the_sign():
    sign = {"class_name": "straight", "x": 0.6, "y": 0.0, "yaw_deg": 180}
    means = {}
    for cond in ("nominal", "dim"):
        sim = Simulator(_world([sign]), camera=CAM, condition=cond, texture_resolution=0.01)
        obs = sim.reset(pose=(0.0, 0.0, 0.0))
        x0, y0, x1, y1 = (int(round(v)) for v in obs.signs[0].box_xyxy)
        means[cond] = obs.image.data[y0 + 3 : y1 - 3, x0 + 3 : x1 - 3].mean()
    assert means["dim"] < 0.9 * means["nominal"]


def test_lidar_sees_a_box_at_its_range_and_bearing():
    box = {"type": "box", "center": [1.0, 0.5], "size": [0.2, 0.2, 0.2]}
    post = {"class_name": "stop", "x": 1.0, "y": -1.0}
    sim = _sim(_world([post], [box]), render=False)
    scan = sim.reset(pose=(0.0, 0.0, 0.0)).scan
    angles = scan.angle_min + scan.angle_increment * np.arange(len(scan.ranges))
    # The beam towards the box's centre hits its near face, x = 0.9.
    i = int(np.argmin(np.abs(angles - math.atan2(0.5, 1.0))))
    assert scan.ranges[i] == pytest.approx(0.9 / math.cos(angles[i]), abs=1e-4)
    # Beams that pass beside the box see farther (the line is open: no walls here).
    j = int(np.argmin(np.abs(angles - math.atan2(0.5, 0.6))))
    assert not np.isfinite(scan.ranges[j]) or scan.ranges[j] > 1.5
    # A sign is its post for the lidar: a thin circle.
    k = int(np.argmin(np.abs(angles - math.atan2(-1.0, 1.0))))
    r_post = sim.world.signs[0].post_radius
    assert scan.ranges[k] == pytest.approx(math.sqrt(2) - r_post, abs=2e-3)


def test_moving_obstacle_follows_its_motion():
    spec = MotionSpec(waypoints=[(0.0, 0.5)], speed=0.2)  # ping-pong over 1 m from (0, -0.5)
    route = Route((0.0, -0.5), spec)
    for t, y in [(0.0, -0.5), (2.5, 0.0), (5.0, 0.5), (7.5, 0.0), (10.0, -0.5), (11.0, -0.3)]:
        assert route.position(t) == pytest.approx((0.0, y), abs=1e-9)
    loop = Route((0.0, 0.0), MotionSpec(waypoints=[(1.0, 0.0), (1.0, 1.0)], speed=1.0, mode="loop"))
    assert loop.position(1.5) == pytest.approx((1.0, 0.5))
    lap = 2.0 + math.sqrt(2)  # back to the start along the diagonal
    assert loop.position(lap + 2.0 + math.sqrt(2) / 2) == pytest.approx((0.5, 0.5))
    once = Route((0.0, 0.0), MotionSpec(waypoints=[(1.0, 0.0)], speed=1.0, mode="once", phase=0.5))
    assert once.position(0.0) == pytest.approx((0.5, 0.0)) and once.position(9.0) == (1.0, 0.0)
    late = Route((0.0, 0.0), MotionSpec(waypoints=[(1.0, 0.0)], speed=1.0, start_time=2.0))
    assert late.position(1.0) == (0.0, 0.0) and late.position(2.5) == pytest.approx((0.5, 0.0))
    # In the simulator: on the simulated clock, seen by the lidar where it is.
    crossing = {
        "type": "box",
        "center": [1.0, -0.5],
        "size": [0.1, 0.1, 0.1],
        "motion": {"waypoints": [[1.0, 0.5]], "speed": 0.2},
    }
    sim = _sim(_world(obstacles=[crossing]), render=False)
    obs = sim.reset(pose=(0.0, 0.0, 0.0))
    assert obs.obstacles[0].y == pytest.approx(-0.5) and obs.obstacles[0].moving
    ahead = []
    while obs.stamp < 5.0 - 1e-9:
        obs = sim.step(Twist(0.0, 0.0))
        y = 0.2 * obs.stamp - 0.5 if obs.stamp <= 5.0 else 0.5
        assert obs.obstacles[0].y == pytest.approx(y, abs=1e-9)
        if obs.scan is not None:
            sc = obs.scan
            i0 = int(round(-sc.angle_min / sc.angle_increment))  # the beam at bearing 0
            ahead.append((obs.stamp, float(sc.ranges[i0])))
    # Straight ahead (bearing 0) the box is in the way only while it crosses y = 0.
    for t, r in ahead:
        y = 0.2 * t - 0.5
        if abs(y) < 0.04:
            assert r == pytest.approx(0.95, abs=1e-3)
        elif abs(y) > 0.06:
            assert not np.isfinite(r)


def test_driving_into_a_box_is_a_collision():
    box = {"type": "box", "center": [0.6, 0.0], "size": [0.1, 0.3, 0.1]}
    sim = _sim(_world(obstacles=[box]), render=False)
    r = sim.robot_spec.footprint_radius
    obs = sim.reset(pose=(0.0, 0.0, 0.0))
    assert obs.truth.clearance_m == pytest.approx(0.55 - r)
    assert not obs.truth.collision and obs.truth.collisions == 0
    first = None
    while obs.stamp < 4.0:
        obs = sim.step(Twist(0.2, 0.0))
        if obs.truth.collision and first is None:
            first = obs.truth.pose.x
    assert first is not None and first == pytest.approx(0.55 - r, abs=0.2 * sim.dt + 1e-9)
    assert obs.truth.collisions == 1  # one long contact counts once
    assert not obs.truth.collision  # it drove through and out: reported, not prevented
    assert sim.collided
    # With stop_on_collision the robot stays in front of the box.
    sim = _sim(_world(obstacles=[box]), render=False, stop_on_collision=True)
    obs = sim.reset(pose=(0.0, 0.0, 0.0))
    while obs.stamp < 4.0:
        obs = sim.step(Twist(0.2, 0.0))
    assert obs.truth.pose.x < 0.55 - r + 1e-9 and obs.odom.linear_x == 0.0
    assert obs.truth.collision and obs.truth.collisions == 1


def test_sign_posts_and_arena_walls_count_for_collisions():
    objs = WorldObjects(_world([{"class_name": "stop", "x": 1.0, "y": 0.0}], walls=True))
    assert objs.clearance(0.9, 0.0, 0.1) < 0  # the post
    assert objs.clearance(2.95, 1.0, 0.1) < 0  # the arena wall at x = 3
    assert objs.clearance(0.0, 0.0, 0.1) == pytest.approx(0.9 - 0.008)


BAD = [
    ({"signs": [{"class_name": "yield", "s": 1.0}]}, ["signs[0].class_name", "stop"]),
    ({"signs": [{"class_name": "stop", "s": 1.0, "x": 0.0, "y": 0.0}]}, ["signs[0]", "not both"]),
    ({"signs": [{"class_name": "stop"}]}, ["signs[0]", "give s"]),
    ({"signs": [{"class_name": "stop", "s": 9.0}]}, ["signs[0].s", "beyond the end"]),
    ({"signs": [{"class_name": "stop", "x": 5.0, "y": 0.0}]}, ["signs[0]", "outside the floor"]),
    ({"signs": [{"class_name": "stop", "s": 1.0, "size": -1}]}, ["signs[0].size", "greater"]),
    ({"obstacles": [{"type": "crate", "center": [0, 0]}]}, ["obstacles[0]", "box"]),
    (
        {"obstacles": [{"type": "box", "center": [0, 0], "size": [0.1, 0.0, 0.1]}]},
        ["obstacles[0].box.size[1]", "greater than 0"],
    ),
    (
        {"obstacles": [{"type": "box", "center": [9, 0], "size": [0.1, 0.1, 0.1]}]},
        ["obstacles[0].center", "outside the floor"],
    ),
    (
        {
            "obstacles": [
                {
                    "type": "cylinder",
                    "center": [0, 0],
                    "radius": 0.05,
                    "height": 0.1,
                    "motion": {"waypoints": [[0, 1]], "speed": 0},
                }
            ]
        },
        ["obstacles[0].cylinder.motion.speed", "greater than 0"],
    ),
    (
        {
            "obstacles": [
                {
                    "type": "box",
                    "center": [0, 0],
                    "size": [0.1, 0.1, 0.1],
                    "motion": {"waypoints": [[0, 0.5], [0, 7]], "speed": 0.1},
                }
            ]
        },
        ["obstacles[0].motion.waypoints[1]", "outside the floor"],
    ),
    (
        {"obstacles": [{"type": "wall", "start": [0, 0], "end": [0, 0]}]},
        ["obstacles[0].wall", "0.01 m apart"],
    ),
    (
        {"obstacles": [{"type": "box", "center": [0, 0], "size": [1, 1, 1], "colour": 3}]},
        ["obstacles[0].box.colour", "unknown key"],
    ),
]


@pytest.mark.parametrize(("extra", "expect"), BAD)
def test_bad_sign_and_obstacle_entries_name_the_field(extra, expect):
    data = {
        "name": "t",
        "floor": {"size": [6.0, 3.0]},
        "line": {"closed": False, "waypoints": [[-2.8, 0.0], [2.8, 0.0]]},
        **extra,
    }
    with pytest.raises(ConfigError) as e:
        validate(WorldSpec, data, "w.yaml")
    for word in expect:
        assert word in str(e.value), str(e.value)


def test_signs_course_shows_every_class_as_a_label():
    world = load_world("signs_course")
    assert sorted(s.class_name for s in world.signs) == sorted(SIGN_CLASSES)
    assert any(o.motion is None for o in world.obstacles)
    assert any(o.motion is not None for o in world.obstacles)
    sim = Simulator(world, camera="turtlebot4_yolo", render=False, seed=0)
    seen = set()
    for sg in world.signs:
        obs = sim.reset(s=(sg.s - 0.7) % sim.path.length, rebuild_scene=False)
        seen |= {s.class_name for s in obs.signs if in_label_view(s)}
    assert seen == set(SIGN_CLASSES)


def test_worlds_without_objects_take_the_old_path():
    sim = Simulator("oval", seed=0)
    obs = sim.reset()
    assert sim.renderer.objects is None and sim._sign_layer is None
    assert obs.signs == [] and obs.obstacles == []
    assert not obs.truth.collision and obs.truth.clearance_m > 0
