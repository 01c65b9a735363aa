"""The stale-input watchdog shared by the line follower and pilot nodes (ros/watchdog.py)."""

from __future__ import annotations

from types import SimpleNamespace

from edgedrive.ros.watchdog import InputWatchdog, stop_when_stale


def test_nothing_is_stale_before_the_first_frame() -> None:
    w = InputWatchdog(0.25)
    assert not w.stale(100.0) and not w.tick(100.0) and w.stops == 0
    assert w.health(100.0) == (False, "no frame yet")


def test_a_frame_older_than_the_timeout_stops_on_every_tick_until_the_next() -> None:
    w = InputWatchdog(0.25)
    w.arrived(1.0)
    assert w.health(1.2) == (True, "")
    assert not w.tick(1.25)  # exactly the timeout: still fresh
    assert w.tick(1.26) and w.tick(1.30) and w.stops == 2
    assert w.health(1.3) == (
        False,
        "no frame for more than 0.25 s: stopped (2 stale-input stops since start)",
    )
    w.arrived(1.4)
    assert not w.tick(1.5) and w.stops == 2  # fresh again: ok, the stops still reported
    assert w.health(1.5) == (True, "2 stale-input stops since start")


def test_a_stamp_ahead_of_a_lagging_clock_counts_as_the_arrival() -> None:
    w = InputWatchdog(0.25)
    w.arrived(1.0, stamp=2.0)  # sim time: the clock lags the frame's stamp
    assert not w.tick(2.2) and w.tick(2.3)
    w.arrived(5.0, stamp=3.0)  # an old stamp never moves the arrival back
    assert w.last == 5.0


def test_stop_when_stale_publishes_the_node_s_stop_on_its_timer() -> None:
    timers: list = []
    clock = SimpleNamespace(t=0.0)
    node = SimpleNamespace(create_timer=lambda period, cb: timers.append((period, cb)))
    adapter = SimpleNamespace(node=node, now=lambda: clock.t)
    stops: list[str] = []
    w = stop_when_stale(adapter, 0.25, 0.05, lambda: stops.append("stop"))
    ((period, tick),) = timers
    assert period == 0.05
    tick()
    assert stops == []  # no frame yet
    w.arrived(0.0)
    clock.t = 0.3
    tick()
    tick()
    assert stops == ["stop", "stop"] and w.stops == 2
