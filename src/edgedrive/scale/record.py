"""Many recordings at once: one bag per episode, on the local pool or on Ray.

``record_episodes(out, cfg, episodes)`` records ``out/<episode name>`` for each episode with
``cfg`` (world, condition and seed replaced by the episode's). With an ``s3://``/``gs://``
``out``, every task records into its machine's staging folder and uploads its own bag when it
is finished (a resumable upload, edgedrive.storage), so N machines never share a file.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from edgedrive.data.record_config import RecordConfig
from edgedrive.episodes import LOCAL, Episode, Placement, run_episodes


@dataclass(frozen=True)
class EpisodeJob:
    """What one task needs: where the bag goes, the config, the episode."""

    out: str
    config: dict[str, Any]
    episode: Episode


def bag_digest(bag_dir: str | Path) -> str:
    """SHA-256 over every message of a bag's MCAP files (topic, log time, serialized bytes),
    in recording order (a split bag's ``_2`` before ``_10``): equal for two recordings of the
    same episode, whatever machine made them (file headers and wall-clock metadata are left
    out)."""
    from mcap.reader import make_reader

    from edgedrive.data.bag.layout import mcap_files

    h = hashlib.sha256()
    for f in mcap_files(Path(bag_dir)):
        with f.open("rb") as fh:
            for _schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
                h.update(channel.topic.encode())
                h.update(message.log_time.to_bytes(8, "little"))
                h.update(hashlib.sha256(message.data).digest())
    return h.hexdigest()


def record_episode(job: EpisodeJob) -> dict[str, Any]:
    """Record one episode's bag (a Ray task or a pool worker); its summary, message digest
    and where it went."""
    from edgedrive.sim.record import record_sim
    from edgedrive.storage.paths import output_folder
    from edgedrive.storage.urls import is_remote

    ep = job.episode
    cfg = RecordConfig(**{**job.config, "world": ep.world, "condition": ep.condition,
                          "seed": ep.seed})  # fmt: skip
    dest = (
        f"{job.out.rstrip('/')}/{ep.name}" if is_remote(job.out) else str(Path(job.out) / ep.name)
    )
    with output_folder(dest, keep_on_failure=True) as local:
        summary, facts = record_sim(local, cfg, progress=False)
        digest = bag_digest(local)
    return {
        "episode": ep.name,
        "bag": dest,
        "digest": digest,
        "messages": dict(summary.messages),
        "dropped": summary.dropped,
        "sim_time_s": facts["sim_time_s"],
        "wall_time_s": facts["wall_time_s"],
        "laps": facts["laps"],
    }


def record_episodes(
    out: str | Path,
    cfg: RecordConfig,
    episodes: list[Episode],
    placement: Placement = LOCAL,
) -> list[dict[str, Any]]:
    """Record every episode into ``out/<episode name>``; the per-episode summaries, in order."""
    from edgedrive.storage.urls import is_remote

    if not is_remote(out):
        Path(out).mkdir(parents=True, exist_ok=True)
    base = cfg.model_dump()
    jobs_ = [EpisodeJob(str(out), base, ep) for ep in episodes]
    return run_episodes(record_episode, jobs_, placement)
