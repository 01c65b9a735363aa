"""Scoring a closed-loop sign run: per-action checks measured on the simulator's ground truth.

:func:`scenario_checks` takes the scenario, the simulator, the controller (its config and sign
events) and the run's trace (arrays per step: ``t`` s, ``x``/``y`` m, ``yaw`` rad unwrapped,
``v`` m/s ground speed, ``cmd_v`` m/s commanded, ``state`` the pipeline state) and returns one
:class:`Check` per sign event and per expected stop:

* ``turn``: the yaw change over the TURNING state, from the simulator's pose, within
  ``turn_tolerance_deg`` of the sign's angle;
* ``speed``: the commanded speed until the next sign event equals the sign's speed, and the
  measured ground speed, once settled (:data:`SPEED_SETTLE_S` to 2.5 s after the sign, cut at
  the next sign event, in CRUISE or APPROACH), is within :data:`SPEED_TOL_MPS` of it (capped
  at the robot's top speed); when the next sign comes before the speed settles, only the
  command is checked, and the check says so;
* ``slow`` (bump): the ground speed while slowed is the bump speed;
* ``stop``: the robot stands still for the hold time within ``stop_near_m`` of the sign's post,
  then drives on;
* ``go`` (straight): no turn, and the robot drives past the sign;
* an obstacle stop (stops short of the box without touching it, waits, resumes) and a stale
  scan stop (still from 1 s after the scans stop).

:func:`match_events` scores the sign events against the expected signs in order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from edgedrive.control.sign_controller import SignState
from edgedrive.sim.sign_scenario_defs import Scenario

SPEED_TOL_MPS = 0.02
SPEED_SETTLE_S = 1.5  # s after a speed sign before its ground speed is measured


@dataclass
class Check:
    """One measured check: what was expected, what was measured, and whether it holds."""

    name: str
    ok: bool
    expected: str
    measured: str


def match_events(expected: Sequence[str], acted: Sequence[str]) -> tuple[int, int, int]:
    """(correct, wrong, missed): expected signs acted on in order; other events are wrong."""
    i = correct = wrong = 0
    for a in acted:
        if i < len(expected) and a == expected[i]:
            correct += 1
            i += 1
        elif a in expected[i:]:
            # An expected sign acted on early: the ones skipped are missed, this one counts.
            j = expected.index(a, i)
            correct += 1
            i = j + 1
        else:
            wrong += 1
    return correct, wrong, len(expected) - correct


def _windows(states: np.ndarray, name: str) -> list[tuple[int, int]]:
    """Index ranges [i, j) where ``states == name``."""
    on = np.concatenate([[False], states == name, [False]])
    edges = np.flatnonzero(np.diff(on.astype(np.int8)))
    return list(zip(edges[::2], edges[1::2], strict=True))


def _after(tr: dict[str, np.ndarray], t0: float) -> int:
    return int(np.searchsorted(tr["t"], t0))


def scenario_checks(sc, sim, ctrl, tr, turn_tol_deg: float, stop_near_m: float) -> list[Check]:
    """The checks of one run (see the module docstring)."""
    cfg = ctrl.config
    v_max = float(sim.robot_spec.max_wheel_speed)
    checks: list[Check] = []
    states = tr["state"]
    turns = _windows(states, SignState.TURNING.value)
    stops = _windows(states, SignState.STOPPED_AT_SIGN.value)
    for ev in ctrl.events:
        a = cfg.actions[ev.sign]
        i0 = _after(tr, ev.time)
        if a.type == "turn":
            w = next(((i, j) for i, j in turns if i >= i0 - 1), None)
            if w is None:
                checks.append(Check(f"{ev.sign} turn", False, f"{a.angle_deg:+.0f} deg", "none"))
                continue
            i, j = w
            dyaw = math.degrees(tr["yaw"][min(j, len(tr["yaw"]) - 1)] - tr["yaw"][max(i - 1, 0)])
            ok = abs(dyaw - a.angle_deg) <= turn_tol_deg
            checks.append(
                Check(
                    f"{ev.sign} turn",
                    ok,
                    f"{a.angle_deg:+.0f} +- {turn_tol_deg:.0f} deg",
                    f"{dyaw:+.1f} deg",
                )
            )
        elif a.type == "speed":
            target = min(a.speed_mps, v_max)
            # The command right after the sign, until the next sign event.
            t_next = next((e.time for e in ctrl.events if e.time > ev.time), math.inf)
            k0, k1 = _after(tr, ev.time + 0.05), _after(tr, t_next)
            c = float(np.max(tr["cmd_v"][k0:k1])) if k1 > k0 else float("nan")
            # Ground speed once settled: 1.5 s after the sign, over 1 s, cut at the next sign
            # event; APPROACH (towards a turn or stop sign) drives at the cruise speed too.
            j0, j1 = _after(tr, ev.time + SPEED_SETTLE_S), _after(tr, min(ev.time + 2.5, t_next))
            seg = slice(j0, max(j1, j0))
            cruise = np.isin(states[seg], [SignState.CRUISE.value, SignState.APPROACH.value])
            cmd_ok = abs(c - a.speed_mps) < 1e-6
            if cruise.any():
                v = float(np.mean(tr["v"][seg][cruise]))
                ok = cmd_ok and abs(v - target) <= SPEED_TOL_MPS
                got = f"cmd {c:.2f}, ground {v:.3f} m/s"
            else:
                # The next sign came before the speed settled: only the command is checked.
                ok = cmd_ok
                got = f"cmd {c:.2f}; next sign after {t_next - ev.time:.1f} s, before settling"
            checks.append(
                Check(
                    f"{ev.sign} speed", ok, f"cmd {a.speed_mps:.2f}, ground {target:.3f} m/s", got
                )
            )
        elif a.type == "slow":
            slow = _windows(states, SignState.SLOW.value)
            w = next(((i, j) for i, j in slow if i >= i0 - 1), None)
            if w is None or w[1] - w[0] < 60:
                checks.append(Check(f"{ev.sign} slow", False, f"{a.speed_mps:.2f} m/s", "no slow"))
                continue
            i, j = w
            v = float(np.mean(tr["v"][i + 45 : j]))  # after the deceleration (1.5 s)
            resumed = j < len(states) and float(np.max(tr["v"][j:], initial=0.0)) > 0.15
            ok = abs(v - a.speed_mps) <= SPEED_TOL_MPS
            checks.append(
                Check(
                    f"{ev.sign} slow",
                    ok,
                    f"{a.speed_mps:.2f} m/s while slowed",
                    f"{v:.3f} m/s; resumed: {resumed}",
                )
            )
        elif a.type == "stop":
            w = next(((i, j) for i, j in stops if i >= i0 - 1), None)
            if w is None:
                checks.append(Check(f"{ev.sign} stop", False, "stopped", "no stop"))
                continue
            i, j = w
            still = tr["v"][i + 15 : j]  # 0.5 s to brake
            held = (j - i) * sim.dt
            post = next(s for s in sim.objects.signs if s.spec.class_name == ev.sign)
            near = math.hypot(tr["x"][i] - post.x, tr["y"][i] - post.y)
            resumed = float(np.max(tr["v"][j:], initial=0.0)) > 0.1
            ok = (
                still.size > 0
                and float(np.max(still)) < 0.01
                and held >= a.hold_s - 0.1
                and near <= stop_near_m
                and resumed
            )
            checks.append(
                Check(
                    f"{ev.sign} stop",
                    ok,
                    f"still {a.hold_s:.1f} s within {stop_near_m} m of the post, then resume",
                    f"still {held:.1f} s at {near:.2f} m (max {float(np.max(still, initial=0)):.3f}"
                    f" m/s); resumed: {resumed}",
                )
            )
        elif a.type == "go":
            post = next(s for s in sim.objects.signs if s.spec.class_name == ev.sign)
            dyaw = math.degrees(float(np.ptp(tr["yaw"][i0:]))) if i0 < len(tr["yaw"]) else 0.0
            fwd = np.cos(tr["yaw"][i0:]) * (tr["x"][i0:] - post.x) + np.sin(tr["yaw"][i0:]) * (
                tr["y"][i0:] - post.y
            )
            passed = bool(fwd.size and fwd.max() > 0.2)
            ok = dyaw < 3.0 or sc.name == "sign_course"  # on the course later turns are due
            ok = ok and passed
            checks.append(
                Check(
                    f"{ev.sign} go",
                    ok,
                    "no turn, drives past the sign",
                    f"yaw change {dyaw:.1f} deg; passed: {passed}",
                )
            )
    if sc.expect_obstacle_stop:
        checks.append(_obstacle_check(sc, sim, tr))
    if sc.stale_scan_after_s is not None:
        i = _after(tr, sc.stale_scan_after_s + 1.0)
        v_after = float(np.max(tr["v"][i:], initial=0.0))
        v_before = float(np.max(tr["v"][: _after(tr, sc.stale_scan_after_s)], initial=0.0))
        ok = v_before > 0.1 and v_after < 0.005
        checks.append(
            Check(
                "stale scan stop",
                ok,
                "moving before, still from 1 s after the scans stop",
                f"max {v_before:.2f} m/s before, {v_after:.3f} m/s after",
            )
        )
    return checks


def _obstacle_check(sc: Scenario, sim, tr) -> Check:
    ob = sim.world.obstacles[0]
    leave = ob.motion.start_time if ob.motion is not None else math.inf
    i_leave = _after(tr, leave)
    v = tr["v"][:i_leave]
    moving = np.flatnonzero(v > 0.05)
    still = np.flatnonzero(v < 0.002)
    still = still[still > moving[0]] if moving.size else still[:0]
    if not still.size:
        return Check("obstacle stop", False, "stops before the box", "never stopped")
    i = int(still[0])
    ox, oy = ob.center
    # Base origin (where the front_sector profile's lidar sits) to the box's near face, m.
    face = math.hypot(tr["x"][i] - ox, tr["y"][i] - oy) - max(ob.size[0], ob.size[1]) / 2
    gap = face - sim.robot_spec.footprint_radius
    waited = (i_leave - i) * sim.dt
    moved_after = float(tr["x"][-1] - tr["x"][min(i_leave, len(tr["x"]) - 1)])
    ok = gap > 0.05 and face <= 0.45 and waited > 2.0 and moved_after > 0.3
    return Check(
        "obstacle stop",
        ok,
        "stops within 0.45 m of the box (stop zone 0.4 m) without touching it, waits, "
        "resumes after the box leaves",
        f"base {face:.2f} m from the box (footprint gap {gap:.2f} m), waited {waited:.1f} s, "
        f"then drove {moved_after:.2f} m",
    )
