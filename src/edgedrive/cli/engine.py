"""Where many simulator runs go: ``record``'s episode flags (``--episodes``, ``--engine``,
``--jobs``, ``--ray-address``) and what they run, and the eval verbs' engine flags."""

from __future__ import annotations

import argparse
from typing import Any

from edgedrive.cli.common import POSITIVE_INT, split_list


def add_episode_flags(parser: argparse.ArgumentParser) -> None:
    """Add the episode flags to ``record``'s parser."""
    parser.add_argument(
        "--episodes",
        type=POSITIVE_INT,
        default=1,
        help="record this many episodes, seeds --seed, --seed+1, ...; each a bag "
        "--out/<world>-<condition>-s<seed> (with --episode-conditions: per condition)",
    )
    parser.add_argument(
        "--episode-conditions",
        default=None,
        help="comma-separated conditions, each recorded for every seed of --episodes "
        "(default: --condition alone)",
    )
    parser.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help="where episodes run: local (a process pool of --jobs) or ray (Ray tasks; the "
        "ray extra)",
    )
    parser.add_argument(
        "--jobs", type=POSITIVE_INT, default=2, help="episodes at once (local), CPUs of a local Ray"
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="a Ray cluster to run on, e.g. auto or ray://HEAD:10001 (default: a Ray started "
        "here on 127.0.0.1)",
    )


def placement_of(a: argparse.Namespace) -> Any:
    """The :class:`~edgedrive.episodes.Placement` of ``--engine``, ``--jobs``, ``--ray-address``."""
    from edgedrive.episodes import Placement

    return Placement(a.engine, a.jobs, a.ray_address)


def wants_episodes(a: argparse.Namespace) -> bool:
    return a.episodes > 1 or a.engine != "local" or a.episode_conditions is not None


def run_record_episodes(a: argparse.Namespace, cfg) -> int:
    """``record --episodes N [--engine ray]``: one bag per episode under --out."""
    from edgedrive.episodes import episode_grid
    from edgedrive.scale.record import record_episodes

    conditions = split_list(a.episode_conditions) if a.episode_conditions else [cfg.condition]
    seeds = range(cfg.seed, cfg.seed + a.episodes)
    episodes = episode_grid([cfg.world], conditions, seeds)
    results = record_episodes(a.out, cfg, episodes, placement_of(a))
    for r in results:
        n = sum(r["messages"].values())
        print(
            f"{r['bag']}: {n} messages, {r['sim_time_s']:.1f} s simulated, digest {r['digest'][:16]}"
        )
    dropped = sum(r["dropped"] for r in results)
    print(f"recorded {len(results)} episodes with the {a.engine} engine; {dropped} dropped")
    return 0 if dropped == 0 else 1


def add_engine_flags(parser: argparse.ArgumentParser, what: str) -> None:
    """``--engine`` and ``--ray-address`` for a verb whose ``what`` (bags, runs) are tasks;
    the verb's own ``--jobs`` sizes the local pool (and a local Ray's CPUs)."""
    parser.add_argument(
        "--engine",
        choices=["local", "ray"],
        default="local",
        help=f"where the {what} run: local (this machine, --jobs processes) or ray (one Ray "
        "task each; the ray extra); the same results on both",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        help="with --engine ray: a Ray cluster, e.g. auto or ray://HEAD:10001 (default: a Ray "
        "started here on 127.0.0.1)",
    )
