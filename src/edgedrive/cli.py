"""The ``edgedrive`` command: one verb per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from edgedrive import __version__
from edgedrive.config import ConfigError

Handler = Callable[[argparse.Namespace], int]


def _cmd_sim(a: argparse.Namespace) -> int:
    from edgedrive.sim.demo import run_sim_demo

    s = run_sim_demo(a.out, world=a.world, laps=a.laps, condition=a.condition, seed=a.seed)
    print(
        f"{s['world']}: {s['laps_completed']} laps, {s['sim_time_s']:.1f} s simulated in "
        f"{s['wall_time_s']:.1f} s ({s['steps_per_s']:.0f} steps/s); cross-track error "
        f"mean {100 * s['mean_abs_cross_track_error_m']:.1f} cm, max {100 * s['max_abs_cross_track_error_m']:.1f} cm"
    )
    print(f"wrote {a.out}/topdown.png, conditions.png, camera.gif, summary.json")
    return 0


def _cmd_worlds(a: argparse.Namespace) -> int:
    from edgedrive.sim.conditions import load_conditions
    from edgedrive.sim.world import BUILTIN_WORLDS, load_world

    print("worlds:")
    for name in BUILTIN_WORLDS:
        w = load_world(name)
        print(f"  {name:12s} {w.path.length:5.1f} m a lap  {' '.join(w.description.split())}")
    print("conditions:")
    for name, c in load_conditions().items():
        print(f"  {name:12s} {c.description}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="edgedrive",
        description="From camera frames to autonomous driving for small wheeled robots.",
    )
    p.add_argument("--version", action="version", version=f"edgedrive {__version__}")
    sub = p.add_subparsers(dest="verb", metavar="VERB")

    s = sub.add_parser("sim", help="the expert drives a world in the simulator; writes pictures")
    s.add_argument(
        "--world", default="oval", help="built-in world name or world YAML (default: oval)"
    )
    s.add_argument("--laps", type=int, default=3)
    s.add_argument(
        "--condition", default="nominal", help="appearance condition (see `edgedrive worlds`)"
    )
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", default="runs/sim", help="output directory (default: runs/sim)")
    s.set_defaults(func=_cmd_sim)

    s = sub.add_parser("worlds", help="list the built-in worlds and appearance conditions")
    s.set_defaults(func=_cmd_worlds)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except ConfigError as err:
        print(f"edgedrive {args.verb}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
