"""Record the simulator into a rosbag2/MCAP bag: camera, scan, command, odometry, ground truth.

The simulator is the message source here; a ROS 2 topic source writes through the same
:class:`~edgedrive.data.bag.BagRecorder`. Every message of a step carries the step's simulated
time, so image, command and ground truth of one step share one stamp.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from edgedrive.data.bag import BagRecorder, RecordSummary
from edgedrive.data.record_config import RecordConfig
from edgedrive.errors import UserError
from edgedrive.progress import progress_bar
from edgedrive.runconfig import save_config
from edgedrive.sim.expert import PurePursuitExpert, WanderingExpert
from edgedrive.sim.simulator import Simulator
from edgedrive.types import CarCommand

DRIVERS = ("expert", "wander", "human")


class Terminated(KeyboardInterrupt):
    """SIGTERM during a recording, raised like Ctrl-C's KeyboardInterrupt so the bag is closed
    (MCAP footer, metadata.yaml) on the way out. systemd and process launchers send SIGTERM."""

    signal_name = "SIGTERM"  # what BagRecorder writes as the interruption


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` (once; a second one is ignored, so
    it cannot cut the bag's closing short). Only in the main thread, where Python runs signal
    handlers; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    raised = False

    def handler(signum: int, frame: object) -> None:
        nonlocal raised
        if not raised:
            raised = True
            raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def make_driver(name: str, sim: Simulator, seed: int = 0, speed: float | None = None):
    """A driver by name: ``expert`` (pure pursuit), ``wander`` (expert plus a random weave) or
    ``human`` (the simulated human: delay, drift, uneven speed; sim.human)."""
    kw = {"speed": speed} if speed is not None else {}
    expert = PurePursuitExpert(sim.path, sim.robot_spec, **kw)
    if name == "expert":
        return expert
    if name == "wander":
        return WanderingExpert(expert, np.random.default_rng(seed + 7919), sim.dt)
    if name == "human":
        from edgedrive.sim.human import SimulatedHuman

        rng = np.random.default_rng(seed + 104729)
        return SimulatedHuman(sim.path, sim.robot_spec, rng, sim.dt, **kw)
    raise UserError(f"unknown driver {name!r}: choose one of {', '.join(DRIVERS)}")


def record_sim(
    out: str | Path,
    config: RecordConfig | None = None,
    *,
    progress: bool = True,
    split_seconds: float | None = None,
    split_bytes: int | None = None,
    on_file: Callable[[Path], None] | None = None,
) -> tuple[RecordSummary, dict]:
    """Drive the simulator for ``config.duration_s`` simulated seconds and record every message
    into the bag folder ``out`` (see :class:`RecordConfig`; None: the defaults).

    The config is saved in the bag folder as ``config.yaml`` (rosbag2 tools ignore files they
    do not know), so ``edgedrive record --config <bag>/config.yaml`` repeats the recording.
    Returns the recorder's summary and run facts (wall time, real-time factor, laps). Ctrl-C or
    SIGTERM stops the recording with the bag closed and marked as interrupted in its
    metadata.yaml, with the simulated time reached (KeyboardInterrupt, :class:`Terminated` for
    SIGTERM). ``split_seconds`` (simulated s) / ``split_bytes`` split the bag into several MCAP
    files, each given to ``on_file`` once finished (see :class:`BagRecorder`).
    """
    cfg = config if config is not None else RecordConfig()
    duration_s, condition, driver = cfg.duration_s, cfg.condition, cfg.driver
    sim = Simulator(
        cfg.world, robot=cfg.robot, camera=cfg.camera, condition=condition, seed=cfg.seed
    )
    drv = make_driver(driver, sim, cfg.seed, cfg.speed)
    steps = int(round(duration_s / sim.dt))
    obs = sim.reset()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    with (
        sigterm_as_interrupt(),
        BagRecorder(
            out,
            topics=cfg.topics,
            compression=cfg.compression,
            image_format=cfg.image_format,
            jpeg_quality=cfg.jpeg_quality,
            chunk_seconds=cfg.chunk_seconds,
            split_seconds=split_seconds,
            split_bytes=split_bytes,
            on_file=on_file,
        ) as rec,
    ):
        # Written first, so an interrupted or killed recording says how it was made too.
        save_config(cfg, rec.path)
        bar = progress_bar(
            total=steps, desc=f"recording {Path(out).name}", unit="frame", disable=not progress
        )
        try:
            for _ in range(steps):
                cmd = drv.step(obs, obs.stamp)
                # The command decided on this frame is stamped with the frame's time.
                if isinstance(cmd, CarCommand):
                    rec.write_car(obs.stamp, cmd)
                else:
                    rec.write_twist(obs.stamp, cmd)
                obs = sim.step(cmd)
                rec.write_image(obs.stamp, obs.image)
                rec.write_odom(obs.stamp, obs.odom)
                rec.write_truth(obs.stamp, obs.truth.message_fields())
                if obs.scan is not None:
                    rec.write_scan(obs.stamp, obs.scan)
                bar.update(1)
        except KeyboardInterrupt as err:
            how = getattr(err, "signal_name", "SIGINT")
            rec.mark_interrupted(f"{how} at {obs.stamp:.2f} s of {duration_s:g} s simulated")
            raise
        finally:
            bar.close()
    wall = time.perf_counter() - t0
    facts = {
        "world": sim.world.name,
        "condition": condition,
        "driver": driver,
        "sim_time_s": obs.stamp,
        "wall_time_s": wall,
        "cpu_time_s": time.process_time() - cpu0,
        "real_time_factor": obs.stamp / wall if wall > 0 else math.inf,
        "laps": obs.truth.laps,
    }
    return rec.summary(), facts


def format_summary(summary: RecordSummary, facts: dict) -> str:
    """A human summary: messages per topic, drops, bytes and compression."""
    lines = [
        f"recorded {summary.path}: {facts['sim_time_s']:.1f} s simulated in {facts['wall_time_s']:.1f} s "
        f"({facts['real_time_factor']:.1f}x real time), {facts['laps']} laps on {facts['world']} "
        f"under {facts['condition']}"
    ]
    for topic, n in sorted(summary.messages.items()):
        lines.append(f"  {topic:24s} {n:7d} messages")
    lines.append(
        f"  dropped: {summary.dropped}   file: {summary.bytes_written / 1e6:.1f} MB   "
        f"payload: {summary.payload_bytes / 1e6:.1f} MB   compression {summary.compression_ratio:.2f}x"
    )
    for err in summary.errors[:10]:
        lines.append(f"  error: {err}")
    return "\n".join(lines)
