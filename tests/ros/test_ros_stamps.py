"""Out-of-order header stamps: counted, never used to drive, never a crash."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from edgedrive import messages as m
from edgedrive.ros.stamps import StampGuard
from edgedrive.types import Image
from ros_support import Harness, start_node, stop_node, with_harness


def test_older_stamps_are_rejected_until_the_rearm_time_has_passed():
    g = StampGuard(rearm_after_s=0.25)
    assert g.accept(10.0, now=100.0)
    assert g.accept(10.0, now=100.01)  # the same frame again is not older
    assert not g.accept(9.9, now=100.02) and g.rejected == 1
    assert g.behind_s(9.9) == pytest.approx(0.1)
    assert g.accept(10.1, now=100.03)
    assert not g.accept(5.0, now=100.2)  # 0.17 s since the last accepted: still rejected
    assert g.accept(5.0, now=100.29) and g.rearmed == 1  # 0.26 s: the old clock is followed
    assert g.accept(5.05, now=100.3)
    assert not g.accept(math.nan, now=100.31) and not g.accept(math.inf, now=100.32)


def test_a_node_clock_that_went_back_rearms_at_once():
    g = StampGuard(rearm_after_s=0.25)
    assert g.accept(50.0, now=50.0)
    assert g.accept(0.1, now=0.1)  # simulated time restarted: node clock and stamps
    assert g.rearmed == 1 and g.rejected == 0


def _frame_msg(h: Harness, stamp: float, line_col: int):
    data = np.full((544, 960, 3), 200, np.uint8)
    data[:, line_col - 10 : line_col + 10] = 30
    return m.image_to_msg(Image(stamp=stamp, data=data, encoding="bgr8"), h.classes)


def _diag_drops(msgs: list, node: str, reason: str) -> int:
    best = 0
    for arr in msgs:
        for st in arr.status:
            if st.name.endswith(node):
                for kv in st.values:
                    if kv.key == f"dropped.{reason}":
                        best = max(best, int(kv.value))
    return best


def _diag_last(msgs: list, node: str) -> dict[str, str]:
    """The values of ``node``'s newest status in the /diagnostics messages ``msgs`` ({} if none)."""
    for arr in reversed(msgs):
        for st in arr.status:
            if st.name.endswith(node):
                return {kv.key: kv.value for kv in st.values}
    return {}


def _unused(values: dict[str, str]) -> int:
    """Frames that reached the node (``received``) and were not answered (``processed``)."""
    return int(values["received"]) - int(values["processed"])


@pytest.mark.ros
def test_frames_from_the_past_never_steer_the_line_follower_and_are_counted():
    # The rearm time (image_timeout) well above the gaps between the current frames on a loaded
    # machine (0.3 s seen at load 10): an old frame after a rearm is followed, by design
    # (StampGuard's unit test above), and would turn the robot.
    proc = start_node("line_follower", "controller:=pd", "image_timeout:=5.0")
    diags: list = []

    def run(h: Harness) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        h.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        # The line in the middle: straight ahead, once the node (slow to start under load) answers.
        assert h.spin_until(lambda: h.log, 60.0, h.send_frame), "no cmd_vel in 60 s"
        assert abs(h.log[-1][1].angular_z) < 0.1, h.log[-3:]
        newest = h.now()
        h.spin(0.3, h.send_frame)
        # Frames stamped 5 s before the newest, the line far to the left: a hard left turn if
        # used. Best effort loses some 1.5 MB frames, and a loaded machine sends a few per
        # second: sent until the node has counted 3 (what reached it is in its diagnostics).
        t_old = time.monotonic()
        tick, old_sent = [0], [0]

        def send_old() -> None:
            tick[0] += 1
            if tick[0] % 2:  # current frames in between, so the old ones are never rearmed
                h.send_frame()
            else:
                h.image.publish(_frame_msg(h, newest - 5.0 + 1e-4 * tick[0], 120))
                old_sent[0] += 1

        def turned() -> list:
            return [c for tt, c in h.log if tt >= t_old and abs(c.angular_z) > 0.3]

        def counted() -> bool:
            return _diag_drops(diags, "line_follower", "out_of_order") >= 3

        h.spin_until(lambda: counted() or turned(), 90.0, send_old)
        assert not turned(), turned()[:3]
        assert counted(), (old_sent, diags[-1:])
        # What reached the node: each status is one consistent snapshot of its counters (the
        # timer never runs inside a frame's callback), and every frame it received but did not
        # answer is counted, as out_of_order, never more than the old frames sent.
        for values in filter(None, (_diag_last([arr], "line_follower") for arr in diags)):
            drops = {k: int(v) for k, v in values.items() if k.startswith("dropped.")}
            assert set(drops) <= {"dropped.out_of_order"}, values
            assert drops.get("dropped.out_of_order", 0) == _unused(values) <= old_sent[0], values

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert "frame dropped (out_of_order)" in out


@pytest.mark.ros
def test_an_old_clear_scan_never_releases_a_stop_of_the_collision_monitor():
    proc = start_node("collision_monitor", "profile:=front_sector")
    diags: list = []

    def run(h: Harness) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        from edgedrive.types import LaserScan

        h.node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)
        n = 720
        ahead = 3 * n // 4  # lidar angle +90 deg: dead ahead, the lidar's mounting yaw is -90

        def scan_msg(stamp: float, ranges: np.ndarray):
            scan = LaserScan(
                stamp=stamp,
                angle_min=-np.pi,
                angle_max=np.pi - 2 * np.pi / n,
                angle_increment=2 * np.pi / n,
                range_min=0.1,
                range_max=12.0,
                ranges=ranges,
            )
            return m.scan_to_msg(scan, h.classes)

        def clear_then_cmd() -> None:
            h.send_scan()
            h.send_cmd()

        def driving() -> bool:
            return bool(h.log) and h.log[-1][1].linear_x > 0

        assert h.spin_until(driving, 60.0, clear_then_cmd), h.log[-3:]

        # Cycles of: a box ahead, sent until the monitor has used it; then a clear view 0.2 s
        # before the box was first sent (older than the scan in use, younger than
        # source_timeout_s: only the stamp rule keeps it out) and a command. The box alternates between two
        # ranges, so that the state's min_range_m says which scan is in use: without waiting
        # for it, a box the node missed (the topic keeps the newest 1, and a loaded machine
        # sends slowly) made the next clear view newer than every scan used, and rightly used.
        old_sent = [0]

        def uses(range_m: float) -> bool:
            got = h.states[-1].get("min_range_m") if h.states else None
            return got is not None and abs(got - range_m) < 0.01

        def box(k: int) -> float:
            """A box ahead, sent with a command until the monitor stops on it (restamped when
            0.3 s old, so it is fresh when used); the first stamp it was sent with."""
            range_m = 0.2 if k % 2 else 0.3
            ranges = np.full(n, 3.0, np.float32)
            ranges[ahead - 20 : ahead + 20] = range_m
            first = stamp = h.now()

            def send() -> None:
                nonlocal stamp
                if h.now() - stamp > 0.3:
                    stamp = h.now()
                h.scan.publish(scan_msg(stamp, ranges))
                h.send_cmd()

            def stopped() -> bool:
                return uses(range_m) and h.states[-1]["action"] == "stop" and not driving()

            assert h.spin_until(stopped, 30.0, send), (h.states[-1:], h.log[-3:])
            return first

        def old_clear(box_stamp: float) -> None:
            h.scan.publish(scan_msg(box_stamp - 0.2, np.full(n, 3.0, np.float32)))
            old_sent[0] += 1
            answered = len(h.states)
            h.send_cmd()
            h.spin_until(lambda: len(h.states) > answered, 30.0)

        stamp = box(1)
        since = len(h.log)  # cmd_vel comes in order: any later positive one is a release
        old_clear(stamp)

        def released() -> list:
            return [c for _, c in h.log[since:] if c.linear_x > 0]

        def counted() -> bool:
            return _diag_drops(diags, "collision_monitor", "out_of_order") >= 3

        k, t_end = 2, time.monotonic() + 90.0
        while not (counted() or released()) and time.monotonic() < t_end:
            old_clear(box(k))
            k += 1
        assert not released(), released()[:3]
        assert counted(), (old_sent, diags[-1:])
        assert _diag_drops(diags, "collision_monitor", "out_of_order") <= old_sent[0]

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out


@pytest.mark.ros
@pytest.mark.slow
def test_up_line_in_lock_step_under_sim_time_never_stops_between_frames(tmp_path):
    """The line profile (every node on use_sim_time): 600 steps, each answered by a drive
    command. The follower's /clock can lag its frames; a watchdog that compared the caught-up
    clock with the lagging arrival time stopped the robot between frames (4-7 one-step stops
    in 20 s, in 4 of 7 runs, before it took the newer of the clock and the frame's stamp)."""
    import json
    import threading

    from edgedrive.ros.launch import Launcher, load_profile
    from ros_support import node_env

    _, profile = load_profile("line")
    summary = tmp_path / "sim.json"
    profile.nodes[0].parameters.update(
        max_sim_time=20.0, render_crop_only=True, summary_file=str(summary)
    )
    stop, stopped, out = threading.Event(), [], []

    class Log:
        def write(self, text: str) -> None:
            out.append(text)

        def flush(self) -> None:
            pass

    def watch() -> None:
        t0 = time.monotonic()
        while not summary.exists() and time.monotonic() - t0 < 240:
            time.sleep(0.5)
        stop.set()

    threading.Thread(target=watch, daemon=True).start()
    launcher = Launcher(profile, env=node_env(), out=Log(), stop_robot=stopped.append)  # type: ignore[arg-type]
    assert launcher.run(stop) == 0 and not stopped, "".join(out)[-3000:]
    s = json.loads(summary.read_text())
    assert s["steps"] == 600 and s["lockstep_timeouts"] == 0, s
    assert s["halts"] == [], s
