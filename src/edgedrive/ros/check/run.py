"""``check_robot``: the whole check, one PASS/FAIL line per check and a verdict."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping, Sequence

from edgedrive.ros.check.dry_run import dry_run, dry_run_verdicts
from edgedrive.ros.check.needs import (
    STOP_TOPICS,
    Needs,
    parse_renames,
    profile_needs,
    profile_node_names,
    rename_topics,
)
from edgedrive.ros.check.probe import TopicProbe
from edgedrive.ros.check.verdicts import (
    RobotCheck,
    Tolerances,
    Verdict,
    model_verdict,
    type_names,
    verdict_line,
)


def _needs_lines(needs: Needs) -> list[str]:
    lines = []
    for group in RobotCheck(needs).groups():
        first = group[0]
        what = "publish" if first.publishes else "take"
        topics = " or ".join(f"{e.topic} ({type_names(e.types)})" for e in group)
        who = (
            "the launcher's zero command"
            if first.nodes == (STOP_TOPICS,)
            else ", ".join(first.nodes)
        )
        lines.append(f"  the robot must {what} {topics} for {who}")
    return lines


def check_robot(
    profile_name: str,
    overrides: Sequence[str] = (),
    renames: Sequence[str] = (),
    timeout_s: float = 5.0,
    use_sim_time: bool | None = None,
    tolerances: Tolerances | None = None,
    dry: bool = True,
    dry_timeout_s: float = 30.0,
    threads: int = 1,
    domain_id: int | None = None,
    env: Mapping[str, str] | None = None,
    say: Callable[[str], None] | None = None,
) -> int:
    """Every check of the module docstring on ``profile_name`` (a built-in profile, a file or
    URL, with ``-p`` ``overrides`` and ``--topic`` ``renames``); each line to ``say``; 0 when
    all pass, 1 otherwise. ``use_sim_time``: None takes the profile's."""
    from edgedrive.ros.context import describe_discovery, ros_context
    from edgedrive.ros.launch import load_profile, with_overrides

    say = say or (lambda text: print(text, flush=True))
    name, profile = load_profile(profile_name)
    profile = rename_topics(with_overrides(profile, overrides), parse_renames(renames))
    needs = profile_needs(profile)
    sim = profile.use_sim_time if use_sim_time is None else use_sim_time
    if sim and not profile.use_sim_time:  # a simulator as the robot: its nodes follow /clock too
        profile = profile.model_copy(update={"use_sim_time": True})
    clock = "the simulated /clock" if sim else "this machine's clock"
    checker = RobotCheck(needs, tolerances, clock=clock)
    n = len(profile.nodes)
    say(f"check robot: profile {name}, {n} node{'s' * (n != 1)}; listening up to {timeout_s:g} s")
    for line in _needs_lines(needs):
        say(line)
    verdicts: list[Verdict] = []

    def report(found: Iterable[Verdict]) -> None:
        for v in found:
            verdicts.append(v)
            say(v.line())

    with ros_context(domain_id=domain_id) as ctx:
        found = describe_discovery()
        say(f"  DDS discovery: {found}")
        if found.endswith("this host only"):
            checker.discovery = (
                "; discovery is kept on this host: from a PC, export "
                "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (Humble: ROS_LOCALHOST_ONLY=0), or "
                "ROS_DISCOVERY_SERVER as the robot uses"
            )
        probe = TopicProbe(ctx, needs, use_sim_time=sim)
        try:
            t0 = time.monotonic()
            stats = probe.listen(timeout_s)
            say(f"  listened {time.monotonic() - t0:.1f} s")
            clock_seen = probe.now() > 0.0
            on_graph = set(getattr(probe, "nodes", set()))
        finally:
            probe.close()
        if sim and not clock_seen:
            report(
                [
                    Verdict(
                        "clock /clock",
                        False,
                        "use_sim_time, but no /clock arrived: no stamp or rate could be measured",
                        "start the simulator, or on a real robot drop use_sim_time from the "
                        "profile (and --use-sim-time)",
                    )
                ]
            )
        report(checker.verdicts(stats))
        report(model_verdict(use, threads) for use in needs.models)
        if dry:
            if needs.unknown_nodes:
                report(
                    [
                        Verdict(
                            "dry run",
                            False,
                            f"not run: the topics of {', '.join(needs.unknown_nodes)} are not "
                            "known, so their commands cannot be kept off the motors",
                            "leave those nodes out of a copy of the profile for the check",
                        )
                    ]
                )
            elif running := sorted(on_graph & profile_node_names(profile)):
                report(
                    [
                        Verdict(
                            "dry run",
                            False,
                            f"not run: {', '.join(running)} already on the DDS graph (is "
                            "`edgedrive up` running this profile?)",
                            "stop it, then run the check again (or --no-dry-run)",
                        )
                    ]
                )
            else:
                result = dry_run(ctx, profile, needs, dry_timeout_s, env=env, say=say)
                report(dry_run_verdicts(result))
    say(verdict_line(verdicts))
    return 0 if all(v.passed for v in verdicts) else 1
