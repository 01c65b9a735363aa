"""``dataset build`` with one task per bag (``--jobs N`` or ``--engine ray``).

Each task builds its bag into a part of its own with the settings the serial build would use
(the same splits, sample ids and JPEG quality), so the merged dataset is the serial one:
the parts are merged in the bags' order, image files copied byte for byte.

With a bucket ``--out``, a task uploads its part as a shard (:mod:`edgedrive.storage.shards`)
into a staging prefix of the dataset, ``<url>/_staging-<token>/``, which readers never list.
Only once every task has succeeded are the shards copied under ``<url>/shards/`` and committed,
so a failed build adds nothing to the dataset, and machines share nothing but the bucket.
"""

from __future__ import annotations

import json
import secrets
import shutil
import tempfile
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass, replace
from pathlib import Path

from edgedrive.data.build import BagPlan, BuildOptions, build_one, dataset_writer, nothing_usable
from edgedrive.data.dataset import Dataset, DatasetWriter, Task
from edgedrive.data.importers import ImportReport
from edgedrive.data.importers.common import ImportSkipError
from edgedrive.episodes import LOCAL, Placement, iter_episodes
from edgedrive.errors import UserError
from edgedrive.progress import progress_bar

STAGING_PREFIX = "_staging-"


@dataclass(frozen=True)
class PartOptions:
    """The build settings every task shares (see ``build_from_bags``)."""

    task: str
    options: BuildOptions  # split overrides included: the user's and those the plan added
    cut: tuple | None  # the time split: (bag plan, gap start s, val start s, note)


@dataclass(frozen=True)
class BagJob:
    """One task: a bag, where it came from, and where its part goes (a local folder, or a
    bucket staging dataset URL)."""

    plan: BagPlan
    source: str
    opts: PartOptions
    part_dir: str | None = None
    stage_url: str | None = None


def build_part(job: BagJob) -> tuple[ImportReport, dict | None]:
    """Build one bag into its part (a pool worker or a Ray task): the bag's report, and the
    shard's commit when the part went to a bucket (None for a local part or no samples)."""
    from edgedrive.storage.urls import is_remote

    plan, o = job.plan, job.opts
    if is_remote(job.source):
        from edgedrive.storage.paths import input_folder

        plan = replace(plan, path=input_folder(job.source))  # this machine's copy
    t = Task.parse(o.task)
    report = ImportReport(source=job.source, fmt="bag")
    tmp = None if job.part_dir else Path(tempfile.mkdtemp(prefix="edgedrive-part-"))
    folder = Path(job.part_dir) if job.part_dir else tmp / "dataset"
    bar = progress_bar(total=plan.frames, disable=True)
    try:
        with dataset_writer(folder, t, o.options, [plan.path]) as writer:
            try:
                build_one(plan, t, writer, report, o.options, o.cut, bar)
            except ImportSkipError as err:
                # Re-raised as a plain UserError: it crosses a process boundary by pickle.
                raise UserError(str(err)) from None
            if report.imported == 0:
                writer.abort()  # nothing to merge or commit; the totals decide what that means
            report.splits = writer.split_counts
        commit = None
        if job.stage_url and report.imported:
            from edgedrive.storage.shards import default_writer_id, write_shard

            name = f"{plan.session}-{default_writer_id()}"
            commit = write_shard(folder, job.stage_url, writer=name)
        return report, commit
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def build_in_parts(
    plans: Sequence[BagPlan],
    sources: Sequence[str],
    opts: PartOptions,
    report: ImportReport,
    out: str | Path,
    *,
    overwrite: bool = False,
    shard_url: str | None = None,
    placement: Placement = LOCAL,
    progress: bool = True,
) -> ImportReport:
    """Run :func:`build_part` for every bag where ``placement`` says and merge the parts into ``out``
    (or commit them to ``shard_url``); ``report`` (the plan's notes) gets every bag's counts."""
    if len(sources) != len(plans):
        raise ValueError(f"{len(sources)} sources for {len(plans)} bags")
    token = secrets.token_hex(4)
    t = Task.parse(opts.task)
    stage = f"{shard_url.rstrip('/')}/{STAGING_PREFIX}{token}" if shard_url else None
    writer = None
    part_root = None
    if stage is None:
        out = Path(out)
        # The merged writer first: an --out that may not be replaced fails before any work.
        writer = dataset_writer(out, t, opts.options, [p.path for p in plans], overwrite)
        part_root = out.parent / f".{out.name}.parts-{token}"
    jobs_ = [
        BagJob(p, src, opts, str(part_root / f"{i:05d}") if part_root else None, stage)
        for i, (p, src) in enumerate(zip(plans, sources, strict=True))
    ]
    bar = progress_bar(total=len(jobs_), desc="dataset build", unit="bag", disable=not progress)
    try:
        results = []
        for r in iter_episodes(build_part, jobs_, placement):
            results.append(r)
            bar.update(1)
        bar.close()
        for part, _ in results:
            _fold(report, part)
        if report.imported == 0:
            raise UserError(nothing_usable(plans, report))
        if writer is not None:
            with writer:
                for job, (part, _) in zip(jobs_, results, strict=True):
                    if (Path(job.part_dir) / "dataset.json").is_file():
                        _copy_part(Path(job.part_dir), writer)
                    elif part.imported:
                        raise UserError(
                            f"{job.source}: its part {job.part_dir} is not on this machine; on "
                            "a Ray cluster of several machines give a bucket --out (s3://, gs://)"
                        )
                report.splits = writer.split_counts
        else:
            commits = [c for _, c in results if c]
            _commit_staged(stage, shard_url, commits)
            report.splits = _sum_splits(part for part, _ in results)
            report.notes.append(
                f"{len(commits)} shards committed to {shard_url} (one per bag with samples)"
            )
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    finally:
        bar.close()
        if part_root is not None:
            shutil.rmtree(part_root, ignore_errors=True)
        if stage is not None:
            _remove_remote(stage)
    return report


def _fold(report: ImportReport, part: ImportReport) -> None:
    """Add a bag's counts to the build's report (its notes are the plan's already)."""
    report.imported += part.imported
    report.skipped.update(part.skipped)
    report.excluded.update(part.excluded)
    report.problems.extend(part.problems)
    report.sessions.update(part.sessions)


def _sum_splits(parts) -> dict[str, int]:
    total: dict[str, int] = {}
    for p in parts:
        for k, v in p.splits.items():
            total[k] = total.get(k, 0) + v
    return total


def _copy_part(part: Path, writer: DatasetWriter) -> None:
    ds = Dataset.open(part)
    for s in ds:
        size = (s.width, s.height) if s.width and s.height else None
        writer.add_file(ds.image_path(s), s.label, s.session, s.provenance, sample_id=s.id,
                        size=size)  # fmt: skip


def _commit_staged(stage_url: str, url: str, commits: list[dict]) -> None:
    """Copy the staged shards under ``url``'s shards/ and write their commits (commits last)."""
    from edgedrive.storage.shards import COMMITS_DIR
    from edgedrive.storage.urls import remote, storage_errors

    src, dest = remote(stage_url), remote(url)
    with storage_errors(dest.url, "committing the dataset's shards"):
        for c in commits:
            dest.fs.copy(src.child(c["shard"]).path, dest.child(c["shard"]).path)
        for c in commits:
            name = c["shard"].rsplit("/", 1)[-1].removesuffix(".tar")
            dest.fs.pipe_file(
                dest.child(f"{COMMITS_DIR}/{name}.json").path,
                (json.dumps(c, indent=1) + "\n").encode(),
            )


def _remove_remote(url: str) -> None:
    from edgedrive.storage.urls import remote

    with suppress(Exception):  # best effort: readers never list the staging prefix
        loc = remote(url)
        if loc.fs.exists(loc.path):
            loc.fs.rm(loc.path, recursive=True)
