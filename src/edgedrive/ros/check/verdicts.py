"""Measured topic statistics turned into PASS/FAIL :class:`Verdict` lines (no ROS)."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from edgedrive.ros.check.needs import MIN_SAMPLES, STOP_TOPICS, TWISTS, Expected, ModelUse, Needs


@dataclass
class TopicStats:
    """What was seen of one topic while listening. Times on the check's clock, s.

    ``publishers`` / ``subscribers``: (node, type name) of the other endpoints; ``arrivals``:
    when each message came; ``offsets``: header stamp minus the clock at arrival, s;
    ``size``: (width, height) of the first frame; ``info``: the first camera_info's
    (width, height, fx, fy, cx, cy)."""

    topic: str
    publishers: list[tuple[str, str]] = field(default_factory=list)
    subscribers: list[tuple[str, str]] = field(default_factory=list)
    arrivals: list[float] = field(default_factory=list)
    offsets: list[float] = field(default_factory=list)
    size: tuple[int, int] | None = None
    encoding: str = ""
    info: tuple[float, ...] | None = None
    note: str = ""  # why its messages could not be read here
    best_effort: list[str] = field(default_factory=list)  # publishers that offer best effort

    @property
    def count(self) -> int:
        return len(self.arrivals)

    def rate_hz(self) -> float | None:
        """Messages per s over the span they came in (None below :data:`MIN_SAMPLES`)."""
        if len(self.arrivals) < MIN_SAMPLES:
            return None
        span = self.arrivals[-1] - self.arrivals[0]
        return (len(self.arrivals) - 1) / span if span > 0 else math.inf

    def max_gap_s(self) -> float | None:
        if len(self.arrivals) < 2:
            return None
        return max(b - a for a, b in zip(self.arrivals, self.arrivals[1:], strict=False))


@dataclass(frozen=True)
class Verdict:
    """One line of the report: what was checked, PASS or FAIL, the finding and the fix."""

    check: str
    passed: bool
    detail: str
    fix: str = ""

    def line(self) -> str:
        text = f"{'PASS' if self.passed else 'FAIL'}  {self.check}: {self.detail}"
        return text if self.passed or not self.fix else f"{text}\n      -> {self.fix}"


def short_type(type_name: str) -> str:
    return type_name.replace("/msg/", "/")


def type_names(types: Iterable[str]) -> str:
    return " or ".join(short_type(t) for t in types)


@dataclass
class Tolerances:
    """How far a measurement may be from what the profile says."""

    stamp_behind_s: float = 0.5  # a stamp this much behind the clock at arrival is stale
    rate_fraction: float = 1.0  # x the expected minimum rate (a slower robot: lower it)
    intrinsics: float = 0.05  # relative, of fx, fy; of the width / height for cx, cy


class RobotCheck:
    """The verdicts on a profile's needs from measured topics (ROS-free).

    ``clock`` names the clock the stamps were compared with, for the messages."""

    def __init__(
        self,
        needs: Needs,
        tolerances: Tolerances | None = None,
        clock: str = "this machine's clock",
        discovery: str = "",
    ) -> None:
        """``discovery``: a hint for a topic not found (discovery kept on this host)."""
        self.needs = needs
        self.tol = tolerances or Tolerances()
        self.clock = clock
        self.discovery = discovery

    def groups(self) -> list[list[Expected]]:
        """The robot's topics, alternatives (raw or compressed frames) together."""
        out: dict[str, list[Expected]] = {}
        for e in self.needs.expected:
            who = "" if e.publishes else ",".join(e.nodes)  # a node's and the stop's apart
            out.setdefault(f"{e.group or e.topic}:{e.publishes}:{who}", []).append(e)
        return list(out.values())

    def verdicts(self, stats: Mapping[str, TopicStats]) -> list[Verdict]:
        """Every topic, camera and stamp verdict (models and the dry run are separate)."""
        out: list[Verdict] = []
        for name in self.needs.unknown_nodes:
            out.append(
                Verdict(
                    f"node {name}",
                    False,
                    "its topics are not known to the check (not an edgedrive node)",
                    "check its topics yourself (ros2 topic info -v), or leave it out of the "
                    "profile for the check",
                )
            )
        for group in self.groups():
            out.extend(self.group_verdicts(group, stats))
        return out

    def group_verdicts(
        self, group: Sequence[Expected], stats: Mapping[str, TopicStats]
    ) -> list[Verdict]:
        first = group[0]
        empty = TopicStats(first.topic)
        if not first.publishes:
            return [self.taken_verdict(first, stats.get(first.topic, empty))]
        # Of alternatives, the one published (with messages, if any has).
        seen = [e for e in group if stats.get(e.topic, TopicStats(e.topic)).publishers]
        live = [e for e in seen if stats[e.topic].count]
        chosen = (live or seen or [first])[0]
        st = stats.get(chosen.topic, TopicStats(chosen.topic))
        out = [self.published_verdict(chosen, group, st)]
        if not out[0].passed or chosen.port.min_rate_hz is None and not st.count:
            return out
        if chosen.port.stamped and st.offsets:
            out.append(self.stamp_verdict(chosen, st))
        elif chosen.port.stamped and st.count:
            out.append(
                Verdict(
                    f"stamps {chosen.topic}",
                    False,
                    f"none of {st.count} messages is stamped (header stamp 0): "
                    f"{', '.join(chosen.nodes)} cannot tell a stale one",
                    "make the driver stamp each message with its capture time",
                )
            )
        if chosen.port.group == "image":
            out.extend(self.camera_verdicts(chosen, st, stats.get(chosen.camera_info)))
        return out

    def published_verdict(self, e: Expected, group: Sequence[Expected], st: TopicStats) -> Verdict:
        who = ", ".join(e.nodes)
        names = " or ".join(f"{g.topic} ({type_names(g.types)})" for g in group)
        check = f"topic {e.topic}"
        if not st.publishers:
            return Verdict(
                check if len(group) == 1 else f"topic {names}",
                False,
                f"nobody publishes it ({who} needs {type_names(e.types)})",
                "start the robot's driver for it, check ROS_DOMAIN_ID and discovery "
                '(docs/robots.md, "check robot"), or point the profile\'s remap at the topic '
                "the driver uses (`ros2 topic list -t`; here: --topic OLD:=NEW)" + self.discovery,
            )
        types = sorted({t for _, t in st.publishers})
        wrong = [t for t in types if t not in e.types]
        if wrong:
            pubs = ", ".join(f"{n} sends {short_type(t)}" for n, t in st.publishers if t in wrong)
            fix = "make the driver publish the type named, or remap to a topic that carries it"
            if all(t in TWISTS for t in (*wrong, *e.types)):
                fix = "Twist and TwistStamped do not match over DDS: " + fix
            return Verdict(
                check,
                False,
                f"TYPE MISMATCH: {pubs}; {who} takes {type_names(e.types)}",
                fix,
            )
        if e.port.reliable and st.best_effort:
            return Verdict(
                check,
                False,
                f"QoS MISMATCH: {', '.join(st.best_effort)} publishes best effort; {who} reads "
                f"it reliably ({e.port.reliable}) and gets nothing",
                "set image_qos: sensor on the node (best effort, as camera drivers publish)"
                if e.port.reliable.startswith("image_qos")
                else "make the driver publish reliably",
            )
        rate, gap = st.rate_hz(), st.max_gap_s()
        want = e.port.min_rate_hz
        if want is None:
            got = f", {st.count} messages" if st.count else ", no message while listening"
            return Verdict(
                check, True, f"{type_names(types)} published{got} (no rate required){st.note}"
            )
        want *= self.tol.rate_fraction
        if rate is None:
            return Verdict(
                check,
                False,
                f"{type_names(types)} has a publisher but only {st.count} messages arrived "
                f"(at least {MIN_SAMPLES} needed at >= {want:.1f} Hz){st.note}",
                f"the driver is stalled, or publishes only now and then (ros2 topic hz "
                f"{e.topic}); listen longer with --timeout",
            )
        if rate < want:
            return Verdict(
                check,
                False,
                f"{type_names(types)} at {rate:.1f} Hz, below the {want:.1f} Hz {who} needs",
                "raise the driver's rate (or the camera's fps), lower its resolution, or check "
                "the link to the robot (Wi-Fi); a slower robot: --rate-fraction",
            )
        limit = e.port.max_gap_s
        if limit is not None and gap is not None and gap > limit:
            return Verdict(
                check,
                False,
                f"{type_names(types)} at {rate:.1f} Hz, but a gap of {gap:.2f} s between messages "
                f"exceeds {who}'s {e.port.gap_param} {limit:g} s: its watchdog would stop the "
                "robot",
                f"find what stalls the driver, or raise {e.port.gap_param}",
            )
        return Verdict(
            check, True, f"{type_names(types)} at {rate:.1f} Hz (>= {want:.1f} Hz needed by {who})"
        )

    def taken_verdict(self, e: Expected, st: TopicStats) -> Verdict:
        stop = e.nodes == (STOP_TOPICS,)
        check = f"stop topic {e.topic}" if stop else f"topic {e.topic}"
        sends = type_names(e.types)
        who = "the launcher's zero" if stop else f"{', '.join(e.nodes)}'s"
        if not st.subscribers:
            return Verdict(
                check,
                False,
                f"nobody takes {who} {sends} commands: no motor driver listens",
                "start the robot's base driver (the Create 3, originbot_base, ...), check "
                "ROS_DOMAIN_ID and discovery, or remap the command to the topic it takes"
                + self.discovery,
            )
        by_node: dict[str, set[str]] = {}
        for node, type_name in st.subscribers:
            by_node.setdefault(node, set()).add(type_name)
        wrong = {n: ts for n, ts in by_node.items() if not ts & set(e.types)}
        if wrong:
            takes = "; ".join(f"{n} takes {type_names(sorted(ts))}" for n, ts in wrong.items())
            want = {t for ts in wrong.values() for t in ts}
            fix = "make the two types agree"
            from edgedrive.ros.velocity import kind_of_type_name

            kinds = {kind_of_type_name(t) for t in want}
            if len(kinds) == 1 and None not in kinds:
                kind = next(iter(kinds))
                params = ", ".join(e.sender_params) or "the node sending it"
                fix = f"set cmd_type: {kind} on {params}"
                if stop:
                    fix = (
                        f"set type: {kind} on {e.topic} in the profile's stop_topics: the zero "
                        "sent when a node dies must reach the robot"
                    )
            return Verdict(
                check,
                False,
                f"TYPE MISMATCH: the profile sends {sends}, but {takes}",
                fix,
            )
        listeners = ", ".join(sorted(by_node))
        return Verdict(check, True, f"{sends} taken by {listeners}")

    def stamp_verdict(self, e: Expected, st: TopicStats) -> Verdict:
        offset = statistics.median(st.offsets)
        ahead = e.port.future_s
        check = f"stamps {e.topic}"
        where = f"median of {len(st.offsets)}, against {self.clock}"
        if offset < -self.tol.stamp_behind_s:
            never = ""
            if -offset > 86400:  # days: the robot's clock was never set (no NTP, no RTC)
                never = f", {-offset / 86400:.0f} days: the robot's clock was never set"
            return Verdict(
                check,
                False,
                f"{-offset:.3f} s behind{never} ({where}; tolerance {self.tol.stamp_behind_s:g} s)",
                "sync the clocks of the robot and this machine (chrony or NTP on both; a "
                "Raspberry Pi has no battery clock), or find the latency (ros2 topic delay)",
            )
        if ahead is not None and offset > ahead:
            return Verdict(
                check,
                False,
                f"{offset:.3f} s ahead ({where}); {', '.join(e.nodes)} drop frames stamped "
                f"more than future_tolerance {ahead:g} s ahead",
                "sync the clocks of the robot and this machine (chrony or NTP on both)",
            )
        return Verdict(check, True, f"{offset:+.3f} s from the clock ({where})")

    def camera_verdicts(
        self, e: Expected, st: TopicStats, info: TopicStats | None
    ) -> list[Verdict]:
        spec = e.port.camera
        out = []
        if spec is not None and st.size is not None:
            w, h = st.size
            if (w, h) != (spec.width, spec.height):
                out.append(
                    Verdict(
                        f"camera {e.topic}",
                        False,
                        f"frames are {w}x{h} px; camera profile {spec.name} of "
                        f"{', '.join(e.nodes)} expects {spec.width}x{spec.height} px",
                        f"set the camera driver to {spec.width}x{spec.height}, or the node's "
                        "camera parameter to a profile of this camera (and a model trained "
                        "on it)",
                    )
                )
            else:
                out.append(
                    Verdict(f"camera {e.topic}", True, f"{w}x{h} px, as profile {spec.name}")
                )
        out.append(self.info_verdict(e, st, info))
        return out

    def info_verdict(self, e: Expected, st: TopicStats, info: TopicStats | None) -> Verdict:
        check = f"camera_info {e.camera_info}"
        if info is None or info.info is None:
            pubs = info.publishers if info is not None else []
            said = "published, but no message arrived" if pubs else "nobody publishes it"
            return Verdict(
                check,
                False,
                said,
                "start the camera driver with its calibration (camera_info_url), or publish "
                "the camera profile's camera_info (edgedrive node camera does)",
            )
        w, h, fx, fy, cx, cy = info.info
        spec = e.port.camera
        want = (spec.width, spec.height) if spec is not None else st.size
        if want is not None and (int(w), int(h)) != tuple(want):
            whose = f"camera profile {spec.name}" if spec is not None else "the frames"
            return Verdict(
                check,
                False,
                f"says {int(w)}x{int(h)} px; {whose}: {want[0]}x{want[1]} px",
                "calibrate the camera at the size it streams, or set the driver's size",
            )
        if fx <= 0 or fy <= 0:
            return Verdict(
                check,
                False,
                "no intrinsics (K is zero: an uncalibrated camera)",
                "calibrate the camera (`edgedrive calibrate camera`, or ros2 run "
                "camera_calibration cameracalibrator) and give the driver the file",
            )
        if spec is None:
            return Verdict(check, True, f"{int(w)}x{int(h)} px, fx {fx:.1f} fy {fy:.1f} px")
        pcx, pcy = spec.principal_point
        tol = self.tol.intrinsics
        errors = {
            "fx": (fx, spec.fx, abs(fx - spec.fx) / spec.fx),
            "fy": (fy, spec.fy, abs(fy - spec.fy) / spec.fy),
            "cx": (cx, pcx, abs(cx - pcx) / spec.width),
            "cy": (cy, pcy, abs(cy - pcy) / spec.height),
        }
        bad = {k: v for k, v in errors.items() if v[2] > tol}
        if bad:
            said = ", ".join(f"{k} {got:.1f} px (profile {ref:.1f})" for k, (got, ref, _) in
                             bad.items())  # fmt: skip
            return Verdict(
                check,
                False,
                f"intrinsics differ from camera profile {spec.name} by more than "
                f"{100 * tol:g} %: {said}",
                "put this camera's calibration into a copy of the camera profile and give "
                "that file as the node's camera parameter (pursuit back-projects through it)",
            )
        return Verdict(
            check,
            True,
            f"{int(w)}x{int(h)} px, fx {fx:.1f} fy {fy:.1f} cx {cx:.1f} cy {cy:.1f} px within "
            f"{100 * tol:g} % of profile {spec.name}",
        )


def model_verdict(use: ModelUse, threads: int = 1) -> Verdict:
    """Load ``use``'s model as its node would (with the node's ``threads``, else
    ``threads``) and run its stored self-check on this CPU."""
    threads = use.threads or threads
    from edgedrive.errors import UserError
    from edgedrive.perception.onnx import check_model_file, open_session
    from edgedrive.perception.selfcheck import cpu_description, run_reference, stored_reference

    check = f"model {use.node}"
    try:
        check_model_file(use.path, flag=f"{use.node}.model", expect=use.kind)  # type: ignore[arg-type]
        session = open_session(use.path, threads=threads, expect=use.kind)  # type: ignore[arg-type]
        ref = stored_reference(session, use.path)
    except (UserError, OSError) as err:
        return Verdict(
            check,
            False,
            str(err),
            "copy the exported .onnx file to this path on the robot, or set the node's model "
            "parameter (-p NODE.model:=PATH)",
        )
    if ref is None:
        return Verdict(
            check,
            True,
            f"{use.path} loads; no self-check reference stored, nothing to compare on "
            f"{cpu_description()}",
        )
    result = run_reference(session, ref)
    return Verdict(
        check,
        result.passed,
        " ".join(result.describe(use.path).split()),
        ""
        if result.passed
        else "use the FP32 model on this CPU, or export the INT8 model "
        "again on a machine with this CPU's kernels (docs/models.md)",
    )


def verdict_line(verdicts: Sequence[Verdict]) -> str:
    """The final line: how many checks passed, and which failed."""
    failed = [v.check for v in verdicts if not v.passed]
    if not failed:
        return f"VERDICT: PASS, all {len(verdicts)} checks passed: ready to drive"
    return (
        f"VERDICT: FAIL, {len(failed)} of {len(verdicts)} checks failed "
        f"({'; '.join(failed)}): do not drive yet"
    )
