"""Simulation at scale: episodes side by side on the local process pool or as Ray tasks
(the ``ray`` extra). See docs/scaling.md."""

from edgedrive.episodes import (
    ENGINES,
    Episode,
    Placement,
    episode_grid,
    iter_episodes,
    ray_session,
    run_episodes,
)
from edgedrive.scale.record import bag_digest, record_episode, record_episodes

__all__ = [
    "ENGINES",
    "Episode",
    "Placement",
    "bag_digest",
    "episode_grid",
    "iter_episodes",
    "ray_session",
    "record_episode",
    "record_episodes",
    "run_episodes",
]
