"""Where independent simulator episodes run: the local process pool (the default) or Ray.

An episode is one (world, condition, seed); it is a pure function of those and the job's
config, so the engine changes only where it runs, never what it produces: the same seeds give
the same bags on both (tests/scale/test_ray_engine.py). With ``engine="ray"`` each episode is
one Ray task (``num_cpus=1``) on the cluster at ``address`` (None: a Ray started here, on
127.0.0.1, dashboard off, usage statistics off; "auto": the cluster this machine has joined,
e.g. after ``ray start``). Results come back in the episodes' order.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

from edgedrive.errors import UserError

ENGINES = ("local", "ray")
T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Placement:
    """Where a job's tasks run: ``engine`` (local or ray), ``jobs`` (local processes, or a
    local Ray's CPUs) and ``address`` (the Ray cluster; None: a Ray started here)."""

    engine: str = "local"
    jobs: int = 1
    address: str | None = None

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise UserError(f"--engine {self.engine!r}: expected one of {', '.join(ENGINES)}")

    @property
    def in_process(self) -> bool:
        """Whether the tasks run one after another in this process (local, one job)."""
        return self.engine == "local" and self.jobs <= 1


LOCAL = Placement()


@dataclass(frozen=True)
class Episode:
    """One simulator episode: a world, an appearance condition and a seed."""

    world: str
    condition: str
    seed: int

    @property
    def name(self) -> str:
        """A file-system-safe name, e.g. ``oval-nominal-s3``."""
        from edgedrive.data.dataset.paths import safe_name

        return safe_name(f"{self.world}-{self.condition}-s{self.seed}")


def episode_grid(worlds: Sequence[str], conditions: Sequence[str], seeds: Sequence[int]):
    """Every (world, condition, seed), in that nesting order."""
    return [Episode(w, c, int(s)) for w in worlds for c in conditions for s in seeds]


def loopback_only() -> bool:
    """Whether this process's network namespace has no interface but ``lo``."""
    import socket

    try:  # the namespace's own list (/sys/class/net shows the host's unless remounted)
        return [name for _, name in socket.if_nameindex()] == ["lo"]
    except OSError:
        return False


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray connected for the block: an existing session is used as it is; otherwise a local
    one on 127.0.0.1 (``address`` None) or the cluster at ``address``, shut down after."""
    try:
        import ray
    except ImportError:
        raise UserError(
            "--engine ray: Ray is not installed; pip install 'edgedrive[ray]'"
        ) from None
    if ray.is_initialized():
        yield ray
        return
    # No usage report leaves this machine (Ray otherwise sends one to its authors).
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
    if address is None:
        kw.update(address="local", _node_ip_address="127.0.0.1", num_cpus=num_cpus)
        if not loopback_only():
            print(
                "edgedrive: warning: a local Ray is told to use 127.0.0.1, but Ray 2.61's "
                "raylet, GCS and workers still listen on every interface (docs/scaling.md); "
                "run behind a firewall or under tools/loopback-only",
                file=sys.stderr,
            )
    else:
        kw.update(address=address)
    ray.init(**kw)
    try:
        yield ray
    finally:
        ray.shutdown()


def iter_episodes(
    fn: Callable[[T], R], items: Sequence[T], placement: Placement = LOCAL
) -> Iterator[R]:
    """``fn(item)`` for each item, yielded in the items' order as each is ready: serially
    (local, ``jobs`` 1 or one item), on ``jobs`` spawned processes (local), or as Ray tasks
    (``engine="ray"``; ``jobs`` caps a local Ray's CPUs). ``fn`` must be a module-level
    function (pickled by reference). An error raised by ``fn`` in a Ray task is raised here as
    itself (a UserError stays one), not wrapped in Ray's task error."""
    if not items:
        return
    if placement.in_process or (placement.engine == "local" and len(items) == 1):
        yield from map(fn, items)
        return
    if placement.engine == "local":
        from edgedrive.parallel import process_pool

        with process_pool(min(placement.jobs, len(items))) as pool:
            yield from pool.map(fn, items)
        return
    with ray_session(placement.address, num_cpus=placement.jobs) as ray:
        task = ray.remote(num_cpus=1)(fn)
        refs = [task.remote(x) for x in items]
        try:
            for ref in refs:
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayTaskError as err:
                    cause = getattr(err, "cause", None)
                    if isinstance(cause, BaseException):
                        raise cause from None
                    raise
        except Exception:
            _drain(ray, refs)
            raise


def _drain(ray: Any, refs: list[Any]) -> None:
    """Wait for the tasks still running after one failed, so none is left on the cluster.

    Not ``ray.cancel``: in Ray 2.61 a cancel that races the task's own reply aborts the
    driver process (RAY_CHECK "Tried to complete task that was not pending", seen in this
    project's CI; ray-project/ray#54527). Ctrl-C is left to Ray, whose shutdown of a local
    session ends its workers."""
    _, pending = ray.wait(refs, num_returns=len(refs), timeout=0)
    if pending:
        print(
            f"edgedrive: a Ray task failed; waiting for the {len(pending)} still running "
            "before reporting it",
            file=sys.stderr,
        )
        ray.wait(pending, num_returns=len(pending))


def run_episodes(fn: Callable[[T], R], items: Sequence[T], placement: Placement = LOCAL) -> list[R]:
    """``[fn(item) for item in items]``, run side by side (see :func:`iter_episodes`)."""
    return list(iter_episodes(fn, items, placement))
