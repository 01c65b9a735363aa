"""Collision monitor: the front_sector profile, zones, LaserScan semantics, timeouts, configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from edgedrive.config import ConfigError, validate
from edgedrive.control.collision import (
    COLLISION_PROFILES,
    CollisionConfig,
    CollisionMonitor,
    load_collision_config,
)
from edgedrive.types import LaserScan, Twist

DEG = math.pi / 180.0


def make_scan(
    obstacles: dict[tuple[float, float], float] | None = None,
    *,
    stamp: float = 0.0,
    angle_min_deg: float = 0.0,
    inc_deg: float = 0.5,
    n: int = 720,
    range_min: float = 0.12,
    range_max: float = 12.0,
    fill: float = math.inf,
) -> LaserScan:
    """A scan with ``fill`` everywhere and ``value`` on beams whose lidar-frame angle (deg) lies
    in [lo, hi] (mod 360) for each ``(lo, hi): value`` in obstacles."""
    ang = angle_min_deg + inc_deg * np.arange(n)
    ranges = np.full(n, fill)
    for (lo, hi), value in (obstacles or {}).items():
        sel = np.mod(ang - lo, 360.0) <= (hi - lo)
        ranges[sel] = value
    return LaserScan(
        stamp=stamp,
        angle_min=angle_min_deg * DEG,
        angle_max=(angle_min_deg + inc_deg * (n - 1)) * DEG,
        angle_increment=inc_deg * DEG,
        range_min=range_min,
        range_max=range_max,
        ranges=ranges,
    )


def front_sector_monitor(**overrides) -> CollisionMonitor:
    data = load_collision_config("front_sector").model_dump()
    data.update(overrides)
    return CollisionMonitor(validate(CollisionConfig, data, "test"))


def zone_cfg(*zones: dict, yaw_deg: float = 0.0, **kw) -> CollisionConfig:
    data = {"lidar": {"yaw_deg": yaw_deg}, "source_timeout_s": 0.5, "zones": list(zones), **kw}
    return validate(CollisionConfig, data, "test")


BOX_AHEAD = {"type": "polygon", "points_m": [[0.1, 0.2], [0.5, 0.2], [0.5, -0.2], [0.1, -0.2]]}


# -------------------------------------------------------- the front_sector profile


def test_shipped_profiles_load():
    for name, path in COLLISION_PROFILES.items():
        assert path.is_file()
        cfg = load_collision_config(name)
        assert cfg.profile == name
    assert load_collision_config(COLLISION_PROFILES["zones"]).profile == "zones"


def test_front_sector_front_obstacle_stops_and_side_one_does_not():
    # The front_sector profile's lidar: front = lidar 90 deg.
    mon = front_sector_monitor()
    rep = mon.update_scan(make_scan({(85.0, 95.0): 0.3}))
    assert rep.zone_counts["front"] == 21
    assert mon.obstacle
    v = mon.step(Twist(0.2, 0.3), now=0.1)
    assert v.stopped and v.action == "stop" and v.cmd == Twist(0.0, 0.0)

    mon = front_sector_monitor()
    mon.update_scan(make_scan({(0.0, 10.0): 0.3}))  # the robot's right side
    assert not mon.obstacle
    assert mon.step(Twist(0.2, 0.3), now=0.1).cmd == Twist(0.2, 0.3)


def test_front_sector_sector_edges_and_distance():
    # Sector is +-45 deg in the robot frame = lidar 45..135 deg.
    for lo, hi, expect in [
        (131.0, 134.0, True),
        (46.0, 49.0, True),
        (137.0, 140.0, False),
        (40.0, 43.0, False),
    ]:
        mon = front_sector_monitor()
        mon.update_scan(make_scan({(lo, hi): 0.3}))
        assert mon.obstacle is expect, (lo, hi)
    mon = front_sector_monitor()
    mon.update_scan(make_scan({(85.0, 95.0): 0.45}))
    assert not mon.obstacle


def test_front_sector_min_points_is_four():
    mon = front_sector_monitor()
    mon.update_scan(make_scan({(90.0, 91.0): 0.3}))  # 3 beams at 0.5 deg
    assert mon.last_report.zone_counts["front"] == 3
    assert not mon.obstacle
    mon.update_scan(make_scan({(90.0, 91.5): 0.3}))  # 4 beams
    assert mon.obstacle


def test_other_scan_geometry_same_answer():
    # A driver that reports -180..180 deg at 1 deg: no beam index is hard-coded.
    mon = front_sector_monitor()
    mon.update_scan(make_scan({(85.0, 95.0): 0.3}, angle_min_deg=-180.0, inc_deg=1.0, n=360))
    assert mon.obstacle
    mon.update_scan(make_scan({(-95.0, -85.0): 0.3}, angle_min_deg=-180.0, inc_deg=1.0, n=360))
    assert not mon.obstacle
    # Clockwise scans (negative increment) are placed by angle too.
    mon.update_scan(make_scan({(85.0, 95.0): 0.3}, angle_min_deg=359.5, inc_deg=-0.5))
    assert mon.obstacle


def test_mounting_yaw_180_sees_obstacle_at_the_rear_beams():
    mon = front_sector_monitor(lidar={"x_m": 0.0, "y_m": 0.0, "yaw_deg": 180.0})
    mon.update_scan(make_scan({(175.0, 185.0): 0.3}))
    assert mon.obstacle
    pts = mon.points
    assert np.all(pts[:, 0] > 0.29)  # in front of the robot in the base frame
    mon.update_scan(make_scan({(-5.0, 5.0): 0.3}))
    assert not mon.obstacle


def test_mount_offset_moves_points_into_base_frame():
    zone = {"name": "box", "action": "stop", "shape": BOX_AHEAD, "min_points": 1}
    # Lidar 0.3 m ahead of base, yaw 90 deg: the lidar's -90 deg beam points forward.
    cfg = zone_cfg(zone, yaw_deg=90.0)
    data = cfg.model_dump()
    data["lidar"]["x_m"] = 0.3
    mon = CollisionMonitor(validate(CollisionConfig, data, "test"))
    mon.update_scan(make_scan({(269.5, 270.5): 0.15}))  # 0.15 m in front of the lidar
    np.testing.assert_allclose(mon.points, [[0.45, 0.0]] * 3, atol=2e-3)
    assert mon.obstacle
    mon.update_scan(make_scan({(269.5, 270.5): 0.25}))  # 0.55 m from base: outside
    assert not mon.obstacle


# ---------------------------------------------------------------- LaserScan semantics


@pytest.mark.parametrize(
    ("value", "field"),
    [
        (math.nan, "n_nan"),
        (math.inf, "n_pos_inf"),
        (-math.inf, "n_neg_inf"),
        (0.05, "n_below_min"),  # finite but < range_min = 0.12
    ],
)
def test_invalid_ranges_are_not_points_and_are_counted(value, field):
    mon = front_sector_monitor()
    rep = mon.update_scan(make_scan({(80.0, 100.0): value}, fill=2.0))
    assert getattr(rep, field) == 41
    assert rep.n_points == 720 - 41
    assert rep.zone_counts["front"] == 0
    assert not mon.obstacle
    assert getattr(mon.totals, field.removeprefix("n_")) == 41


def test_above_range_max_is_not_a_point():
    mon = front_sector_monitor()
    rep = mon.update_scan(make_scan({(80.0, 100.0): 0.35}, range_max=0.3))
    assert rep.n_above_max == 41 and not mon.obstacle
    rep = mon.update_scan(make_scan({(80.0, 100.0): 0.35}, range_max=0.5))
    assert rep.n_above_max == 0 and mon.obstacle


def test_negative_inf_as_point_option():
    mon = front_sector_monitor(negative_inf_as_point=True)
    rep = mon.update_scan(make_scan({(80.0, 100.0): -math.inf}))
    assert rep.n_neg_inf == 41 and rep.zone_counts["front"] == 41
    assert mon.obstacle


def test_bad_scan_raises():
    mon = front_sector_monitor()
    scan = make_scan()
    scan.angle_increment = 0.0
    with pytest.raises(ValueError, match="angle_increment"):
        mon.update_scan(scan)
    scan = make_scan()
    scan.ranges = np.zeros((2, 3))
    with pytest.raises(ValueError, match="1-D"):
        mon.update_scan(scan)


# ---------------------------------------------------------------- debounce, timeout, resume


def test_debounce_and_release():
    zone = {
        "name": "box",
        "action": "stop",
        "shape": BOX_AHEAD,
        "min_points": 2,
        "debounce_scans": 3,
        "release_scans": 2,
    }
    mon = CollisionMonitor(zone_cfg(zone))
    seen = []
    for k in range(5):
        mon.update_scan(make_scan({(-2.0, 2.0): 0.3}, stamp=0.1 * k))
        seen.append(mon.obstacle)
    assert seen == [False, False, True, True, True]
    mon.update_scan(make_scan({(-2.0, 2.0): 0.3}))
    seen = []
    for _ in range(3):
        mon.update_scan(make_scan())
        seen.append(mon.obstacle)
    assert seen == [True, False, False]
    # An interrupted run of hits starts counting again.
    mon.update_scan(make_scan({(-2.0, 2.0): 0.3}))
    mon.update_scan(make_scan({(-2.0, 2.0): 0.3}))
    mon.update_scan(make_scan())
    mon.update_scan(make_scan({(-2.0, 2.0): 0.3}))
    assert not mon.obstacle


def test_obstacle_stop_then_resume():
    mon = front_sector_monitor()
    cmd = Twist(0.2, 0.0)
    mon.update_scan(make_scan(stamp=0.0))
    assert mon.step(cmd, 0.05).cmd == cmd
    mon.update_scan(make_scan({(85.0, 95.0): 0.3}, stamp=0.1))
    assert mon.step(cmd, 0.15).stopped
    mon.update_scan(make_scan(stamp=0.2))
    v = mon.step(cmd, 0.25)
    assert v.action == "none" and v.cmd == cmd


def test_source_timeout_stops():
    mon = front_sector_monitor()
    cmd = Twist(0.2, 0.1)
    v = mon.step(cmd, 0.0)
    assert v.stopped and v.action == "no_scan"
    mon.update_scan(make_scan(stamp=1.0))
    assert mon.step(cmd, 1.49).cmd == cmd
    v = mon.step(cmd, 1.51)
    assert v.stopped and v.action == "timeout"
    assert mon.totals.timeouts == 2
    mon.update_scan(make_scan(stamp=1.6))
    assert mon.step(cmd, 1.6).cmd == cmd


def test_non_finite_command_stops():
    mon = front_sector_monitor()
    mon.update_scan(make_scan())
    assert mon.step(Twist(math.nan, 0.0), 0.0).action == "invalid_cmd"


# ---------------------------------------------------------------- zones


def test_slowdown_limit_and_most_restrictive_wins():
    slow = {
        "name": "slow",
        "action": "slowdown",
        "shape": BOX_AHEAD,
        "min_points": 3,
        "slowdown_ratio": 0.5,
    }
    limit = {
        "name": "limit",
        "action": "limit",
        "min_points": 3,
        "linear_limit_mps": 0.05,
        "angular_limit_radps": 1.0,
        "shape": {"type": "circle", "radius_m": 1.0},
    }
    stop = {
        "name": "stop",
        "action": "stop",
        "min_points": 3,
        "shape": {
            "type": "polygon",
            "points_m": [[0.1, 0.1], [0.2, 0.1], [0.2, -0.1], [0.1, -0.1]],
        },
    }
    cmd = Twist(0.2, 0.4)

    mon = CollisionMonitor(zone_cfg(slow))
    mon.update_scan(make_scan({(-3.0, 3.0): 0.4}))
    v = mon.step(cmd, 0.0)
    assert v.action == "slowdown" and v.cmd == pytest.approx(Twist(0.1, 0.2))

    mon = CollisionMonitor(zone_cfg(slow, limit))
    mon.update_scan(make_scan({(-3.0, 3.0): 0.4}))
    v = mon.step(cmd, 0.0)
    # limit: 0.05 / 0.2 = 0.25 beats slowdown's 0.5; the arc (w / v) is kept.
    assert v.action == "limit" and v.zone == "limit"
    assert v.cmd.linear_x == pytest.approx(0.05) and v.cmd.angular_z == pytest.approx(0.1)
    # A command already under the caps passes the limit zone; slowdown still applies.
    v = mon.step(Twist(0.04, 0.0), 0.0)
    assert v.action == "slowdown" and v.cmd.linear_x == pytest.approx(0.02)

    mon = CollisionMonitor(zone_cfg(slow, limit, stop))
    mon.update_scan(make_scan({(-3.0, 3.0): 0.15}))
    v = mon.step(cmd, 0.0)
    assert v.action == "stop" and v.cmd == Twist(0.0, 0.0)


def test_min_points_per_zone():
    zone = {"name": "box", "action": "stop", "shape": BOX_AHEAD, "min_points": 5}
    mon = CollisionMonitor(zone_cfg(zone))
    mon.update_scan(make_scan({(-1.0, 1.0): 0.3}))  # 5 beams
    assert mon.last_report.zone_counts["box"] == 5 and mon.obstacle
    mon.update_scan(make_scan({(-0.5, 1.0): 0.3}))  # 4 beams
    assert mon.last_report.zone_counts["box"] == 4 and not mon.obstacle


APPROACH = {
    "name": "fp",
    "action": "approach",
    "min_points": 1,
    "shape": {"type": "circle", "radius_m": 0.18},
    "time_before_collision_s": 1.5,
    "simulation_time_step_s": 0.05,
}


def test_approach_scales_by_time_to_collision():
    mon = CollisionMonitor(zone_cfg(APPROACH))
    mon.update_scan(make_scan({(-0.2, 0.2): 0.6}))  # a post 0.6 m ahead
    v = mon.step(Twist(0.5, 0.0), 0.0)
    # Contact after 0.6 - 0.18 = 0.42 m, i.e. 0.84 s at 0.5 m/s, found on the 0.05 s grid.
    assert v.action == "approach"
    assert 0.84 <= v.time_to_collision_s <= 0.84 + 0.05 + 1e-9
    assert v.cmd.linear_x == pytest.approx(0.5 * v.time_to_collision_s / 1.5)
    # At the scaled speed, time to collision equals the limit (d / v_out = 1.5 s), to a step.
    assert 0.42 / v.cmd.linear_x == pytest.approx(1.5, abs=0.1)
    # Slow commands see no collision within the horizon and pass.
    assert mon.step(Twist(0.1, 0.0), 0.0).action == "none"
    # Inside the footprint now: ttc = 0, stop.
    mon.update_scan(make_scan({(-0.2, 0.2): 0.15}))
    v = mon.step(Twist(0.1, 0.0), 0.0)
    assert v.stopped and v.time_to_collision_s == 0.0


def test_approach_follows_the_arc_and_the_direction():
    mon = CollisionMonitor(zone_cfg(APPROACH))
    mon.update_scan(make_scan({(-0.2, 0.2): 0.6}))
    # A tight left arc (radius 0.2 m) never reaches a post 0.6 m straight ahead.
    assert mon.step(Twist(0.3, 1.5), 0.0).action == "none"
    # Reversing away from it is free; an obstacle behind slows reversing.
    assert mon.step(Twist(-0.5, 0.0), 0.0).action == "none"
    mon.update_scan(make_scan({(179.8, 180.2): 0.6}))
    assert mon.step(Twist(0.5, 0.0), 0.0).action == "none"
    v = mon.step(Twist(-0.5, 0.0), 0.0)
    assert v.action == "approach" and -0.5 < v.cmd.linear_x < 0.0


def test_vectorized_counts_match_a_per_point_loop():
    rng = np.random.default_rng(3)
    poly = {
        "type": "polygon",
        "points_m": [[0.0, 0.0], [0.6, -0.3], [0.8, 0.2], [0.3, 0.5], [0.4, 0.1]],
    }  # concave
    zones = [
        {"name": "poly", "action": "stop", "shape": poly},
        {
            "name": "circ",
            "action": "stop",
            "shape": {"type": "circle", "center_m": [0.2, 0.1], "radius_m": 0.3},
        },
        {
            "name": "sect",
            "action": "stop",
            "shape": {
                "type": "sector",
                "angle_min_deg": 150,
                "angle_max_deg": 250,
                "range_max_m": 0.7,
                "range_min_m": 0.2,
            },
        },
    ]
    mon = CollisionMonitor(zone_cfg(*zones, yaw_deg=30.0))
    scan = make_scan()
    scan.ranges = rng.uniform(0.0, 1.0, 720)
    rep = mon.update_scan(scan)

    def in_poly(x, y, v):
        inside = False
        for i in range(len(v)):
            (x1, y1), (x2, y2) = v[i], v[(i + 1) % len(v)]
            if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside

    expect = {"poly": 0, "circ": 0, "sect": 0}
    for i, r in enumerate(scan.ranges):
        if not scan.range_min <= r <= scan.range_max:
            continue
        a = scan.angle_min + i * scan.angle_increment + 30.0 * DEG
        x, y = r * math.cos(a), r * math.sin(a)
        expect["poly"] += in_poly(x, y, poly["points_m"])
        expect["circ"] += (x - 0.2) ** 2 + (y - 0.1) ** 2 <= 0.09
        bearing = math.degrees(math.atan2(y, x)) % 360.0
        expect["sect"] += 150.0 <= bearing <= 250.0 and 0.2 <= math.hypot(x, y) <= 0.7
    assert rep.zone_counts == expect
    assert min(expect.values()) > 5  # the shapes are actually exercised


# ---------------------------------------------------------------- configuration errors


def test_config_errors_name_the_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        "source_timeout_s: 0.5\nzones:\n  - name: a\n    action: stop\n    min_pts: 3\n"
        "    shape: {type: circle, radius_m: 0.3}\n"
    )
    with pytest.raises(ConfigError, match=r"bad\.yaml: zones\[0\]\.stop\.min_pts: unknown key"):
        load_collision_config(bad)
    dup = {"name": "a", "action": "stop", "shape": BOX_AHEAD}
    with pytest.raises(ConfigError, match="repeated"):
        zone_cfg(dup, dup)
    with pytest.raises(ConfigError, match="angle_max_deg"):
        zone_cfg(
            {
                "name": "s",
                "action": "stop",
                "shape": {
                    "type": "sector",
                    "angle_min_deg": 10,
                    "angle_max_deg": -10,
                    "range_max_m": 1,
                },
            }
        )
    with pytest.raises(ConfigError, match="slowdown_ratio"):
        zone_cfg({"name": "s", "action": "slowdown", "shape": BOX_AHEAD, "slowdown_ratio": 1.5})
    with pytest.raises(ConfigError, match="file not found"):
        load_collision_config(tmp_path / "nope.yaml")


@pytest.mark.parametrize(
    "shape",
    [
        {"type": "circle", "center_m": [0.05, 0.0], "radius_m": 0.18},
        {"type": "polygon", "points_m": [[0.2, 0.17], [-0.15, 0.17], [-0.15, -0.17], [0.2, -0.17]]},
    ],
)
def test_time_to_collision_matches_brute_force(shape):
    rng = np.random.default_rng(7)
    zone = {**APPROACH, "shape": shape, "min_points": 2}
    mon = CollisionMonitor(zone_cfg(zone))
    z = mon.config.zones[0]
    hits = 0
    for _ in range(30):
        scan = make_scan(inc_deg=3.0, n=120)
        scan.ranges = rng.uniform(0.2, 1.2, 120)
        mon.update_scan(scan)
        cmd = Twist(float(rng.uniform(-0.5, 0.5)), float(rng.choice([0.0, rng.uniform(-2, 2)])))
        expect = None
        for k in range(31):
            t = k * 0.05
            th = cmd.angular_z * t
            if cmd.angular_z:
                rx = cmd.linear_x / cmd.angular_z * math.sin(th)
                ry = cmd.linear_x / cmd.angular_z * (1 - math.cos(th))
            else:
                rx, ry = cmd.linear_x * t, 0.0
            n_in = 0
            for x, y in mon.points:
                dx, dy = x - rx, y - ry
                qx, qy = (
                    math.cos(th) * dx + math.sin(th) * dy,
                    math.cos(th) * dy - math.sin(th) * dx,
                )
                if shape["type"] == "circle":
                    n_in += (qx - 0.05) ** 2 + qy**2 <= 0.18**2
                else:
                    n_in += -0.15 < qx < 0.2 and -0.17 < qy < 0.17
            if n_in >= 2:
                expect = t
                break
        got = mon.time_to_collision(z, cmd)
        hits += expect is not None and expect > 0
        assert (got is None) == (expect is None)
        assert got is None or got == pytest.approx(expect)
    assert hits >= 3  # some collisions happen in the future, not only at t = 0
