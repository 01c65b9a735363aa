"""Recovery: a complete bag rebuilt from every intact chunk of an unfinished or damaged one."""

from __future__ import annotations

import logging
import shutil
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Schema as McapSchema
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from edgedrive.data.bag.damage import Damage, McapCheck, _scan_mcap
from edgedrive.data.bag.layout import (
    _CDR,
    _MAGIC,
    _ROS2MSG,
    RECOVERED_KEY,
    mcap_files,
)
from edgedrive.data.bag.writer import BagChannel, BagWriter
from edgedrive.data.bag_messages import BagError

log = logging.getLogger(__name__)


@dataclass
class RecoveryReport:
    """What :func:`recover` salvaged: per-topic counts, what it could not keep, and why.

    ``damaged`` lists the skipped spans (a chunk whose CRC failed, unreadable bytes);
    ``lost`` counts messages by reason (``no_channel_definition``: their channel was defined
    only in a damaged chunk); ``lost_in_damage`` is how many messages the damaged spans held
    when the file's summary says (None when it cannot be known).
    """

    out_dir: Path
    counts: dict[str, int] = field(default_factory=dict)
    undecodable: dict[str, int] = field(default_factory=dict)
    skipped_non_ros2: dict[str, int] = field(default_factory=dict)
    discarded_tail_bytes: int = 0
    stop_reason: str = ""
    files: list[str] = field(default_factory=list)
    damaged: list[Damage] = field(default_factory=list)
    lost: dict[str, int] = field(default_factory=dict)
    lost_in_damage: int | None = None


def _default_recovery_dir(src: Path) -> Path:
    base = src.parent / (src.stem if src.is_file() else src.name)
    return base.with_name(base.name + "_recovered")


def _summary_defs(path: Path) -> tuple[dict[int, Any], dict[int, Any], int | None]:
    """Schemas, channels and the message count from a finished file's summary, if readable."""
    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
    except Exception:  # an unfinished or damaged file has no usable summary; that is expected
        return {}, {}, None
    if summary is None:
        return {}, {}, None
    total = summary.statistics.message_count if summary.statistics is not None else None
    return dict(summary.schemas), dict(summary.channels), total


def recover(path: str | Path, out_dir: str | Path | None = None) -> RecoveryReport:
    """Rebuild a complete bag from an unfinished or damaged recording.

    ``path`` is the bag directory (its ``.mcap`` files are read in name order) or one
    ``.mcap`` file. Every intact chunk (its CRC checked) is kept; a damaged one is skipped and
    counted, and reading resumes at the next record that validates. Every message is checked
    to decode with its own schema and copied, bytes unchanged, into a new bag at ``out_dir``
    (default: a sibling ``<name>_recovered``); the original is left untouched. The new bag's
    metadata.yaml says it was recovered (custom_data :data:`RECOVERED_KEY`). When no message
    could be kept, or reading fails, ``out_dir`` is removed again: no empty bag is left to read
    as one (the report then has no counts).
    """
    src = Path(path)
    if not src.exists():
        raise BagError(f"{src}: no such file or directory")
    files = [src] if src.is_file() else mcap_files(src)
    if not files:
        raise BagError(f"{src}: no .mcap file to recover")
    dst = Path(out_dir) if out_dir is not None else _default_recovery_dir(src)
    if len(files) > 1 and files[-1].stat().st_size == 0:
        # A split recording killed as it opened its next file: that file holds nothing yet.
        files = files[:-1]
    for f in files:
        with open(f, "rb") as fh:
            if fh.read(8) != _MAGIC:
                raise BagError(f"{f}: not an MCAP file (bad magic bytes); nothing to recover")
    existed = dst.is_dir()
    out = BagWriter(dst, "zstd", 4 * 2**20)
    report = RecoveryReport(out_dir=dst, files=[str(f) for f in files])
    decoders: dict[tuple[str, bytes], Any] = {}
    channels: dict[str, BagChannel] = {}
    counts: Counter[str] = Counter()
    bad: Counter[str] = Counter()
    foreign: Counter[str] = Counter()
    lost: Counter[str] = Counter()
    reasons: list[str] = []
    lost_known = True
    lost_in_damage = 0
    kept = False
    try:
        for f in files:
            schemas, chans, total = _summary_defs(f)
            check = McapCheck(str(f))
            seen = 0
            for records in _scan_mcap(f, check):
                for rec in records:
                    if isinstance(rec, McapSchema):
                        schemas[rec.id] = rec
                        continue
                    if isinstance(rec, McapChannel):
                        chans[rec.id] = rec
                        continue
                    seen += 1
                    channel = chans.get(rec.channel_id)
                    if channel is None:
                        lost["no_channel_definition"] += 1
                        continue
                    topic = channel.topic
                    schema = schemas.get(channel.schema_id)
                    if (
                        schema is None
                        or schema.encoding != _ROS2MSG
                        or channel.message_encoding != _CDR
                    ):
                        foreign[topic] += 1
                        continue
                    key = (schema.name, schema.data)
                    if key not in decoders:
                        decoders[key] = _schema_store(schema.name, schema.data)
                    store = decoders[key]
                    ch = channels.get(topic)
                    if store is None or (ch is not None and ch.msgtype != schema.name):
                        # An unparsable schema, or a second type on one topic.
                        bad[topic] += 1
                        continue
                    try:
                        store.deserialize_cdr(rec.data, schema.name)
                    except Exception:
                        bad[topic] += 1
                        continue
                    if ch is None:
                        ch = out.add_channel(
                            topic, schema.name, schema.data.decode(), store.hash_rihs01(schema.name)
                        )
                        channels[topic] = ch
                    out.write(ch, rec.log_time, rec.data)
                    counts[topic] += 1
            report.damaged.extend(check.damaged)
            report.discarded_tail_bytes += check.tail_bytes
            if check.damaged and total is not None:
                lost_in_damage += max(0, total - seen)
            elif check.damaged:
                lost_known = False
            if check.damaged:
                reasons.append(f"{f.name}: {len(check.damaged)} damaged span(s) skipped")
            if not check.complete:
                reasons.append(f"{f.name}: {check.stop_reason}")
        out.custom_data[RECOVERED_KEY] = (
            f"from {src}: " + ("; ".join(reasons) if reasons else "complete, undamaged")
        )[:1000]
        kept = bool(counts)
    finally:
        out.close()
        if not kept:
            shutil.rmtree(dst, ignore_errors=True)
            if existed:
                dst.mkdir()
    report.counts = dict(counts)
    report.undecodable = dict(bad)
    report.skipped_non_ros2 = dict(foreign)
    report.lost = dict(lost)
    report.lost_in_damage = lost_in_damage if report.damaged and lost_known else None
    report.stop_reason = "; ".join(reasons) or "complete file"
    log.info(
        "recovered %d messages into %s (%d damaged spans, %d tail bytes discarded: %s)",
        sum(counts.values()),
        dst,
        len(report.damaged),
        report.discarded_tail_bytes,
        report.stop_reason,
    )
    return report


def _schema_store(name: str, data: bytes) -> Any:
    """A typestore holding the types of one ros2msg schema, or None if it does not parse."""
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(data.decode(), name))
        store.hash_rihs01(name)
    except Exception as err:  # rosbags' parser raises several kinds for bad text
        log.warning("schema %s does not parse (%s); its messages count as undecodable", name, err)
        return None
    return store


def recover_bag(path: str | Path, out_dir: str | Path | None = None) -> dict[str, int]:
    """Recover an unfinished recording (see :func:`recover`); return messages kept per topic."""
    return recover(path, out_dir).counts
