"""``edgedrive demo``: the main jobs end to end (line following, signs)."""

from __future__ import annotations

import argparse
import dataclasses

from edgedrive.cli.common import COUNT, POSITIVE_INT, SEED_HELP, split_list, verb
from edgedrive.errors import UserError

DEFAULT_DEMO_OUT = "runs/demo"


def _cmd_demo(a: argparse.Namespace) -> int:
    from edgedrive.storage.paths import output_folder

    if (a.world or a.eval_world) and a.scenario != "line":
        raise UserError("--world and --eval-world are for the line demo (edgedrive demo line)")
    for w in split_list(a.world or "") + split_list(a.eval_world or ""):
        from edgedrive.sim.world import load_world

        load_world(w)  # a missing file or a bad world fails now, not after the recording
    if a.scenario == "signs" and a.out == DEFAULT_DEMO_OUT:
        a.out = "runs/demo_signs"
    # An s3:// or gs:// --out: the demo writes a staging folder, uploaded when it ends.
    with output_folder(a.out) as out:
        return _run_demo(a, str(out))


def _run_demo(a: argparse.Namespace, out: str) -> int:
    if a.scenario == "pilot":
        from edgedrive.cli.pilot_eval import run_demo_pilot

        return run_demo_pilot(argparse.Namespace(**{**vars(a), "out": out}))
    if a.scenario == "signs":
        from edgedrive.pipelines.signs_demo import run_signs_demo

        run_signs_demo(out, quick=a.quick, jobs=a.jobs, seed=a.seed)
        return 0
    from edgedrive.pipelines.line_demo import QUICK, DemoPlan, run_demo

    plan = QUICK if a.quick else DemoPlan()
    if a.laps is not None:
        plan = dataclasses.replace(plan, laps=a.laps)
    if a.world is not None:  # the user's own floor: train and drive on it
        worlds = tuple(split_list(a.world))
        plan = dataclasses.replace(plan, train_worlds=worlds, eval_world=a.eval_world or worlds[0])
    elif a.eval_world is not None:
        plan = dataclasses.replace(plan, eval_world=a.eval_world)
    run_demo(out, plan=plan, jobs=a.jobs, seed=a.seed)
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add this module's verbs to the top-level ``sub``."""
    # -- demo --------------------------------------------------------------------------------
    s = verb(
        sub,
        "demo",
        "the main job: record, train, export (ONNX, INT8), drive held-out conditions, compare",
        "edgedrive demo --quick          # a one-minute smoke run of every stage\n"
        "edgedrive demo                  # the measured run (about 10 minutes on 2 cores)\n"
        "edgedrive demo signs --quick",
        description="Record simulator data under training conditions, train the fast default line "
        "model, export ONNX and INT8, drive the test track in closed loop under held-out "
        "conditions, and compare the INT8 CNN with a threshold baseline. Writes report.md, "
        "results.json and the models under --out. `edgedrive demo signs` is the TurtleBot 4 "
        "sign course's scenario: sign data from the simulator, the detector trained for a fixed "
        "budget of steps (about 15 minutes idle), the closed-loop sign scenarios and course.",
    )
    s.add_argument(
        "scenario",
        nargs="?",
        default="line",
        choices=["line", "signs", "pilot"],
        help="line: the OriginBot CNN line follower against a threshold; signs: the TurtleBot 4 "
        "course's sign detector and controller; pilot: the Donkey car's behaviour cloning with "
        "DAgger",
    )
    s.add_argument(
        "--out",
        default=DEFAULT_DEMO_OUT,
        help="output folder (or s3://, gs:// URL, uploaded at the end); an earlier demo's output "
        "there is replaced, anything else is refused "
        "(default: runs/demo; runs/demo_signs for signs)",
    )
    s.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run (a minute or two): every stage on tiny data; its figures are not "
        "the claim's",
    )
    s.add_argument(
        "--laps",
        type=POSITIVE_INT,
        default=None,
        help="line: laps per closed-loop run (default: 10; 1 with --quick)",
    )
    s.add_argument(
        "--jobs", type=POSITIVE_INT, default=2, help="processes for recording and closed loop"
    )
    s.add_argument(
        "--world",
        default=None,
        help="line: the world(s) to record and train on, comma-separated names or YAML files "
        "(`edgedrive world from-photos` makes one of your own floor); the closed loop then "
        "drives the first of them (default: the built-in training worlds)",
    )
    s.add_argument(
        "--eval-world",
        default=None,
        help="line: the world the closed loop drives (default: the first --world, else test_track)",
    )
    s.add_argument("--seed", type=COUNT, default=0, help=SEED_HELP)
    s.set_defaults(func=_cmd_demo)
