"""Record, read and recover rosbag2 bags with MCAP storage.

A bag is a directory ``<name>/`` holding ``metadata.yaml`` (rosbag2 format version 8,
``storage_identifier: mcap``) and ``<name>_0.mcap`` (profile ``ros2``, CDR messages, ``ros2msg``
schemas). Messages are serialized with rosbags' CDR serializer and stored with the ``mcap``
library's writer, which does the chunk compression (none, lz4 or zstd).

Crash safety: the MCAP file is written chunk by chunk and each finished chunk is flushed to
the operating system, so a recorder killed with SIGKILL leaves a file whose complete chunks
:func:`recover` turns back into a complete bag. A chunk is finished when it holds
``chunk_size`` bytes, when it spans ``chunk_seconds`` of log time, or when
``max_chunk_interval_s`` of wall-clock time passed since the last one: a kill loses the open
chunk, at most about ``chunk_seconds`` (1 s by default) of recording. Flushing hands the data
to the operating system, which survives the process being killed but not a power loss (no
fsync). Before each chunk the file repeats the Schema and Channel records of the channels in
it, so every chunk can be decoded even when an earlier one is damaged.

Damage: every chunk carries a CRC of its contents. :func:`check_mcap` (used by
:func:`bag_info`) and :func:`recover` verify it; recovery skips a damaged chunk (counted, with
its time span), resynchronizes on the next record that validates, and keeps every intact
chunk. A recording stopped by SIGINT or SIGTERM is closed properly and marked as interrupted
in metadata.yaml (``custom_data``: :data:`INTERRUPTED_KEY`), which :func:`bag_info` reports.

Time: every message has a log time (``stamp_s`` passed to ``write_*``, s) that orders the bag;
the header stamps inside messages keep the stamp of the edgedrive object (sensor time).
"""

from __future__ import annotations

import io
import logging
import math
import mmap
import re
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, Literal, NamedTuple

import yaml
from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, Message
from mcap.records import Schema as McapSchema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from pydantic import Field
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from edgedrive.config import ConfigError, StrictModel, load_yaml, load_yaml_text, validate
from edgedrive.data import bag_messages as bm
from edgedrive.data.bag_messages import BagError
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Twist

__all__ = [
    "BagError",
    "BagMessage",
    "BagRecorder",
    "Damage",
    "McapCheck",
    "RecorderConfig",
    "RecordSummary",
    "RecoveryReport",
    "bag_info",
    "check_mcap",
    "read_bag",
    "recover",
    "recover_bag",
]

log = logging.getLogger(__name__)

METADATA_FILE: Final = "metadata.yaml"
ROSBAG2_VERSION: Final = 8
_MCAP_PROFILE: Final = "ros2"
_MAGIC: Final = b"\x89MCAP0\r\n"
#: metadata.yaml ``custom_data`` keys: how a recording was stopped early, and what recovery did.
INTERRUPTED_KEY: Final = "edgedrive.interrupted"
RECOVERED_KEY: Final = "edgedrive.recovered"
_CDR: Final = "cdr"
_ROS2MSG: Final = "ros2msg"
# mcap's own size trigger is disabled: this module finishes chunks itself so that each one is
# flushed to the OS as soon as it is complete.
_NEVER: Final = 2**62

_COMPRESSION: Final[Mapping[str, CompressionType]] = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}

Compression = Literal["none", "lz4", "zstd"]
ImageFormat = Literal["raw", "jpeg"]


class RecorderConfig(StrictModel):
    """Recorder settings (YAML-loadable). Topic overrides map a kind to a topic name."""

    compression: Compression = "zstd"
    image_format: ImageFormat = "raw"
    jpeg_quality: int = Field(90, ge=1, le=100)
    chunk_size: int = Field(4 * 2**20, ge=1024, description="bytes per MCAP chunk")
    chunk_seconds: float = Field(
        1.0, gt=0.0, le=3600.0, description="finish a chunk once it spans this much log time"
    )
    max_chunk_interval_s: float = Field(
        1.0, gt=0.0, le=3600.0, description="finish a chunk at least this often (wall clock)"
    )
    topics: dict[str, str] = Field(default_factory=dict)
    on_error: Literal["raise", "count"] = "raise"


@dataclass(frozen=True)
class RecordSummary:
    """What a recorder wrote. Byte counts are of the MCAP file; ratio = payload / file size."""

    path: Path
    messages: dict[str, int]
    dropped: int
    dropped_by_topic: dict[str, int]
    errors: list[str]
    payload_bytes: int
    bytes_written: int
    compression_ratio: float
    duration_s: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "messages": dict(self.messages),
            "total_messages": sum(self.messages.values()),
            "dropped": self.dropped,
            "dropped_by_topic": dict(self.dropped_by_topic),
            "errors": list(self.errors),
            "payload_bytes": self.payload_bytes,
            "bytes_written": self.bytes_written,
            "compression_ratio": self.compression_ratio,
            "duration_s": self.duration_s,
        }


class _Channel(NamedTuple):
    id: int
    topic: str
    msgtype: str
    rihs01: str


class _BagWriter:
    """A rosbag2 directory with one MCAP file, written from already serialized CDR messages."""

    def __init__(
        self,
        out_dir: str | Path,
        compression: Compression,
        chunk_size: int,
        chunk_seconds: float = math.inf,
    ) -> None:
        self.dir = Path(out_dir)
        if self.dir.exists() and (not self.dir.is_dir() or any(self.dir.iterdir())):
            raise BagError(f"{self.dir}: already exists and is not an empty directory")
        if compression not in _COMPRESSION:
            raise BagError(f"{self.dir}: compression must be one of {', '.join(_COMPRESSION)}")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.dir / f"{self.dir.name}_0.mcap"
        # A BufferedWriter of our own: mcap's flush() then pushes every finished chunk to the OS.
        self._file = open(self.mcap_path, "xb")  # noqa: SIM115 - closed in close()
        self._writer = McapWriter(
            self._file, chunk_size=_NEVER, compression=_COMPRESSION[compression]
        )
        self._writer.start(profile=_MCAP_PROFILE, library="edgedrive")
        self.chunk_size = chunk_size
        self._chunk_ns = math.inf if math.isinf(chunk_seconds) else int(chunk_seconds * 1e9)
        self._chunk_first_ns: int | None = None
        self.compression = compression
        self._schemas: dict[tuple[str, str], int] = {}
        self.channels: dict[str, _Channel] = {}
        # The records repeated before each chunk, by channel id; and the ids in the open chunk.
        self._defs: dict[int, bytes] = {}
        self._in_chunk: set[int] = set()
        self.custom_data: dict[str, str] = {}
        self.counts: Counter[str] = Counter()
        self._seq: Counter[int] = Counter()
        self.payload_bytes = 0
        self._pending = 0
        self._last_flush = time.monotonic()
        self.min_ns: int | None = None
        self.max_ns: int | None = None
        self.closed = False
        self._final_size = 0

    def add_channel(self, topic: str, msgtype: str, msgdef: str, rihs01: str) -> _Channel:
        if topic in self.channels:
            raise BagError(f"{self.dir}: topic {topic} registered twice")
        key = (msgtype, msgdef)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._writer.register_schema(msgtype, _ROS2MSG, msgdef.encode())
            self._schemas[key] = sid
        # rosbag2's mcap plugin stores the QoS profiles as channel metadata; none are offered.
        meta = {"offered_qos_profiles": ""}
        cid = self._writer.register_channel(topic, _CDR, sid, meta)
        rb = RecordBuilder()
        McapSchema(id=sid, name=msgtype, encoding=_ROS2MSG, data=msgdef.encode()).write(rb)
        McapChannel(id=cid, topic=topic, message_encoding=_CDR, metadata=meta, schema_id=sid).write(
            rb
        )
        self._defs[cid] = rb.end()
        ch = _Channel(cid, topic, msgtype, rihs01)
        self.channels[topic] = ch
        return ch

    def write(self, ch: _Channel, log_ns: int, data: bytes | memoryview) -> None:
        payload = bytes(data) if isinstance(data, memoryview) else data
        self._writer.add_message(
            ch.id, log_time=log_ns, data=payload, publish_time=log_ns, sequence=self._seq[ch.id]
        )
        self._seq[ch.id] += 1
        self.counts[ch.topic] += 1
        self.payload_bytes += len(payload)
        self.min_ns = log_ns if self.min_ns is None else min(self.min_ns, log_ns)
        self.max_ns = log_ns if self.max_ns is None else max(self.max_ns, log_ns)
        self._pending += len(payload)
        self._in_chunk.add(ch.id)
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_ns
        if self._pending >= self.chunk_size or log_ns - self._chunk_first_ns >= self._chunk_ns:
            self.flush()

    def maybe_flush(self, max_interval_s: float) -> None:
        if self._pending and time.monotonic() - self._last_flush >= max_interval_s:
            self.flush()

    def flush(self) -> None:
        """Finish the open chunk and hand it to the OS (survives SIGKILL, not power loss)."""
        if self._pending:
            # The chunk's channel definitions go just before it, as top-level records (the
            # writer keeps them only in the chunk where a channel first appeared). Written
            # between the writer's records, so its offsets, taken with tell(), stay right.
            for cid in sorted(self._in_chunk):
                self._file.write(self._defs[cid])
        self._writer.flush()
        self._pending = 0
        self._in_chunk.clear()
        self._chunk_first_ns = None
        self._last_flush = time.monotonic()

    def bytes_written(self) -> int:
        return self._final_size if self.closed else self._file.tell()

    def metadata(self) -> dict[str, Any]:
        start = self.min_ns or 0
        duration = (self.max_ns - start) if self.max_ns is not None else 0
        total = sum(self.counts.values())
        name = self.mcap_path.name
        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": ch.topic,
                        "type": ch.msgtype,
                        "serialization_format": _CDR,
                        "offered_qos_profiles": "",
                        "type_description_hash": ch.rihs01,
                    },
                    "message_count": self.counts[ch.topic],
                }
                for ch in self.channels.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
            "custom_data": {"edgedrive.mcap_compression": self.compression, **self.custom_data},
            "ros_distro": "edgedrive",
        }

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.flush()  # the last chunk gets its definitions like every other
        info = self.metadata()
        # rosbag2's mcap plugin keeps a copy of the metadata inside the file as well.
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)}
        )
        self._writer.finish()
        self._final_size = self._file.tell()
        self._file.close()
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        tmp = self.dir / (METADATA_FILE + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(self.dir / METADATA_FILE)


def _msgdef(msgtype: str) -> str:
    """The ros2msg schema text of ``msgtype``; custom types keep their commented definition."""
    text, _ = bm.TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    custom = bm.CUSTOM_MSGS.get(msgtype)
    if custom is None:
        return text
    sep = "=" * 80 + "\n"
    parts = text.split(sep)
    return sep.join([custom.rstrip("\n") + "\n", *parts[1:]])


class BagRecorder:
    """Write edgedrive messages to a rosbag2/MCAP bag; use as a context manager.

    ``out_dir`` must not exist (or be empty). ``topics`` overrides the topic name per kind
    (keys of :data:`edgedrive.data.bag_messages.DEFAULT_TOPICS`); ``image_format`` "raw" writes
    sensor_msgs/Image on the ``image`` topic, "jpeg" sensor_msgs/CompressedImage on
    ``image_jpeg``. With ``on_error="raise"`` a message that cannot be written raises
    :class:`BagError` after being counted as dropped; with "count" it is only counted (and
    its reason kept in :meth:`summary`), for live recording that must not stop.

    Leaving the ``with`` block on KeyboardInterrupt (Ctrl-C; an exception with a
    ``signal_name`` attribute names another signal) or on an error closes the bag marked as
    interrupted (:meth:`mark_interrupted`), so it is not taken for a complete session.
    """

    def __init__(
        self,
        out_dir: str | Path,
        topics: Mapping[str, str] | None = None,
        compression: Compression = "zstd",
        image_format: ImageFormat = "raw",
        jpeg_quality: int = 90,
        *,
        chunk_size: int = 4 * 2**20,
        chunk_seconds: float = 1.0,
        max_chunk_interval_s: float = 1.0,
        on_error: Literal["raise", "count"] = "raise",
    ) -> None:
        cfg = validate(
            RecorderConfig,
            {
                "compression": compression,
                "image_format": image_format,
                "jpeg_quality": jpeg_quality,
                "chunk_size": chunk_size,
                "chunk_seconds": chunk_seconds,
                "max_chunk_interval_s": max_chunk_interval_s,
                "topics": dict(topics or {}),
                "on_error": on_error,
            },
            source="BagRecorder",
        )
        unknown = sorted(set(cfg.topics) - set(bm.DEFAULT_TOPICS))
        if unknown:
            raise BagError(
                f"BagRecorder: topics: unknown kind(s) {', '.join(unknown)}; "
                f"expected: {', '.join(bm.DEFAULT_TOPICS)}"
            )
        self.config = cfg
        self.topics = {**bm.DEFAULT_TOPICS, **cfg.topics}
        self._bag = _BagWriter(out_dir, cfg.compression, cfg.chunk_size, cfg.chunk_seconds)
        self._channels: dict[str, _Channel] = {}
        self.dropped: Counter[str] = Counter()
        self.errors: list[str] = []
        self._t0 = time.monotonic()

    @classmethod
    def from_config(cls, out_dir: str | Path, cfg: RecorderConfig) -> BagRecorder:
        return cls(out_dir, **cfg.model_dump())

    @property
    def path(self) -> Path:
        return self._bag.dir

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: object, tb: object) -> None:
        if exc_type is not None and not self._bag.closed and self.interrupted is None:
            if issubclass(exc_type, KeyboardInterrupt):
                how = getattr(exc, "signal_name", "SIGINT")
            else:
                how = f"error: {exc_type.__name__}: {str(exc)[:200]}"
            self.mark_interrupted(how)
        self.close()

    def mark_interrupted(self, how: str) -> None:
        """Record in metadata.yaml (custom_data :data:`INTERRUPTED_KEY`) and the log that the
        recording stopped early, ``how`` (e.g. "SIGINT"); the bag is still closed properly."""
        self._bag.custom_data[INTERRUPTED_KEY] = how
        log.warning(
            "%s: recording interrupted (%s); the bag is closed but the session is incomplete",
            self.path,
            how,
        )

    @property
    def interrupted(self) -> str | None:
        """How the recording was interrupted, or None."""
        return self._bag.custom_data.get(INTERRUPTED_KEY)

    # --- writing ---------------------------------------------------------------------------

    def _channel(self, kind: str) -> _Channel:
        ch = self._channels.get(kind)
        if ch is None:
            msgtype = bm.KIND_TYPES[kind]
            ch = self._bag.add_channel(
                self.topics[kind], msgtype, _msgdef(msgtype), bm.TYPESTORE.hash_rihs01(msgtype)
            )
            self._channels[kind] = ch
        return ch

    def _write(self, kind: str, stamp_s: float, build: Callable[[], Any]) -> None:
        topic = self.topics[kind]
        try:
            if self._bag.closed:
                raise BagError(f"{self.path}: the recorder is closed")
            log_ns = bm.to_ns(stamp_s)
            msg = build()
            ch = self._channel(kind)
            data = bm.TYPESTORE.serialize_cdr(msg, ch.msgtype)
            self._bag.write(ch, log_ns, data)
            self._bag.maybe_flush(self.config.max_chunk_interval_s)
        except Exception as err:  # every failure is counted, then raised or kept
            self.dropped[topic] += 1
            reason = f"{topic} at {stamp_s!r} s: {err}"
            if len(self.errors) < 100:
                self.errors.append(reason)
            if self.config.on_error == "raise":
                if isinstance(err, BagError):
                    raise
                raise BagError(f"{self.path}: cannot write {reason}") from err
            log.warning("dropped %s", reason)

    def write_image(self, stamp_s: float, image: Image) -> None:
        """A camera frame; raw or JPEG according to ``image_format``."""
        if self.config.image_format == "jpeg":
            q = self.config.jpeg_quality
            self._write("image_jpeg", stamp_s, lambda: bm.image_to_jpeg_msg(image, q))
        else:
            self._write("image", stamp_s, lambda: bm.image_to_msg(image))

    def write_scan(self, stamp_s: float, scan: LaserScan) -> None:
        self._write("scan", stamp_s, lambda: bm.scan_to_msg(scan))

    def write_twist(self, stamp_s: float, cmd: Twist) -> None:
        self._write("cmd_vel", stamp_s, lambda: bm.twist_to_msg(cmd))

    def write_car(self, stamp_s: float, cmd: CarCommand) -> None:
        self._write("car", stamp_s, lambda: bm.car_to_msg(stamp_s, cmd))

    def write_odom(self, stamp_s: float, odom: Odometry) -> None:
        self._write("odom", stamp_s, lambda: bm.odom_to_msg(odom))

    def write_truth(self, stamp_s: float, truth: Mapping[str, Any] | Any) -> None:
        """Simulator ground truth: a dict (or dataclass) with the fields of TRUTH_FIELDS."""
        self._write("truth", stamp_s, lambda: bm.truth_to_msg(stamp_s, truth))

    def flush(self) -> None:
        """Finish the open chunk now (e.g. before a risky operation)."""
        self._bag.flush()

    def close(self) -> None:
        """Finish the MCAP file and write metadata.yaml. Safe to call twice."""
        self._bag.close()

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (written on close)."""
        self._bag.custom_data[key] = value

    def summary(self) -> RecordSummary:
        written = self._bag.bytes_written()
        payload = self._bag.payload_bytes
        bag = self._bag
        dur = 0.0 if bag.min_ns is None or bag.max_ns is None else (bag.max_ns - bag.min_ns) * 1e-9
        return RecordSummary(
            path=self.path,
            messages={t: bag.counts[t] for t in bag.channels},
            dropped=sum(self.dropped.values()),
            dropped_by_topic=dict(self.dropped),
            errors=list(self.errors),
            payload_bytes=payload,
            bytes_written=written,
            compression_ratio=payload / written if written else math.nan,
            duration_s=dur,
        )


# --- reading -------------------------------------------------------------------------------


class BagMessage(NamedTuple):
    """One message read back: topic, log time (s) and the converted object."""

    topic: str
    stamp: float
    msg: Any


def _locate(path: Path) -> Path:
    """Check that ``path`` looks like a readable bag; return what to hand to rosbags."""
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path}: not a bag (expected a rosbag2 directory or an .mcap file)")
        _check_magic(path)
        return path
    from edgedrive.data.dataset import UnsafePathError, safe_path

    try:
        # A metadata.yaml or .mcap that is a link may point anywhere: never read it.
        meta = safe_path(path, METADATA_FILE)
        mcaps = sorted(safe_path(path, f.name) for f in path.glob("*.mcap"))
    except UnsafePathError as err:
        raise BagError(f"{err.path}: {err.reason}: {err.detail}") from None
    if not meta.is_file():
        if mcaps:
            raise BagError(
                f"{path}: missing {METADATA_FILE}; the recording was probably interrupted. "
                f"Run `edgedrive bag recover {path}` to rebuild it from its complete chunks."
            )
        raise BagError(f"{path}: not a rosbag2 directory (no {METADATA_FILE}, no .mcap file)")
    storage = _bag_metadata(meta).get("storage_identifier")
    if storage == "mcap":
        for f in mcaps:
            _check_magic(f)
    elif storage != "sqlite3":
        raise BagError(f"{meta}: storage_identifier {storage!r}; expected mcap or sqlite3")
    return path


def _bag_metadata(meta: Path) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of a metadata.yaml, read within the limits
    of the project's YAML loader."""
    try:
        info = load_yaml(meta)
    except ConfigError as err:
        raise BagError(f"{meta}: not a rosbag2 metadata file ({err})") from None
    body = info.get("rosbag2_bagfile_information") if isinstance(info, dict) else None
    if not isinstance(body, dict) or "storage_identifier" not in body:
        raise BagError(
            f"{meta}: not a rosbag2 metadata file (expected a rosbag2_bagfile_information "
            "mapping with a storage_identifier)"
        )
    return body


def _custom_data(path: Path) -> dict[str, str]:
    """metadata.yaml's ``custom_data`` of a bag folder, or the copy inside a finished .mcap."""
    if path.is_dir():
        data = _bag_metadata(path / METADATA_FILE).get("custom_data")
        return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}
    try:
        with open(path, "rb") as fh:
            for m in make_reader(fh).iter_metadata():
                if m.name == "rosbag2":
                    text = m.metadata.get("serialized_metadata", "")
                    inner = load_yaml_text(text, f"{path} (rosbag2 metadata record)") or {}
                    data = inner.get("custom_data") if isinstance(inner, dict) else None
                    return {str(k): str(v) for k, v in (data or {}).items()}
    except Exception:  # a foreign or unfinished file simply has none
        return {}
    return {}


def _check_magic(f: Path) -> None:
    with open(f, "rb") as fh:
        head = fh.read(8)
        tail = b""
        if f.stat().st_size >= 16:
            fh.seek(-8, io.SEEK_END)
            tail = fh.read(8)
    if head != b"\x89MCAP0\r\n":
        raise BagError(f"{f}: not an MCAP file (bad magic bytes)")
    if tail != b"\x89MCAP0\r\n":
        raise BagError(
            f"{f}: truncated MCAP file (no footer; the recording did not finish). "
            f"Run `edgedrive bag recover {f.parent}` to rebuild it from its complete chunks."
        )


def _open_reader(path: Path) -> Any:
    from rosbags.highlevel import AnyReader

    target = _locate(path)
    reader = AnyReader([target], default_typestore=bm.TYPESTORE)
    try:
        reader.open()
    except Exception as err:  # rosbags raises several kinds; all mean "cannot read this bag"
        raise BagError(f"{path}: cannot open bag: {err}") from None
    return reader


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """Yield ``(topic, stamp_s, msg)`` in log-time order, converted to edgedrive types.

    Image (CompressedImage decoded with OpenCV), LaserScan, Twist (also from TwistStamped),
    Odometry, CarCommand and the ground-truth dict come back as edgedrive objects; other types
    as rosbags' decoded message. ``topics`` restricts the topics (an unknown name is an error).
    A missing, truncated or foreign bag raises :class:`BagError`.
    """
    p = Path(path)
    reader = _open_reader(p)
    try:
        wanted = None if topics is None else set(topics)
        conns = reader.connections
        if wanted is not None:
            missing = sorted(wanted - {c.topic for c in conns})
            if missing:
                have = ", ".join(sorted({c.topic for c in conns}))
                raise BagError(f"{p}: no topic(s) {', '.join(missing)} in bag (has: {have})")
            conns = [c for c in conns if c.topic in wanted]
        it = reader.messages(connections=conns)
        while True:
            try:
                conn, ts, raw = next(it)
            except StopIteration:
                return
            except Exception as err:
                raise BagError(
                    f"{p}: corrupt bag data: {err}. `edgedrive bag info {p}` lists the damage; "
                    f"`edgedrive bag recover {p}` keeps every intact chunk"
                ) from None
            try:
                obj = bm.from_ros(conn.msgtype, reader.deserialize(raw, conn.msgtype))
            except Exception as err:
                raise BagError(
                    f"{p}: cannot decode {conn.msgtype} on {conn.topic} at {ts * 1e-9:.9f} s: {err}"
                ) from None
            yield BagMessage(conn.topic, ts * 1e-9, obj)
    finally:
        reader.close()


def bag_info(path: str | Path, check: bool = True) -> dict[str, Any]:
    """Topics (type, count), start and duration (s) of a bag, and whether it can be trusted.

    ``interrupted`` is how a recording was stopped early (None if it was not), ``recovered``
    what :func:`recover` did to make it. With ``check`` every chunk's CRC is verified (the whole
    file is read): ``damage`` lists the damaged spans (see :func:`check_mcap`) and ``damaged``
    says whether there are any.
    """
    p = Path(path)
    reader = _open_reader(p)
    try:
        topics = {
            name: {"type": info.msgtype, "count": info.msgcount}
            for name, info in reader.topics.items()
        }
        info: dict[str, Any] = {
            "path": str(p),
            "topics": topics,
            "messages": sum(v["count"] for v in topics.values()),
            "start_s": reader.start_time * 1e-9,
            "duration_s": (reader.end_time - reader.start_time) * 1e-9,
        }
    finally:
        reader.close()
    custom = _custom_data(p)
    info["interrupted"] = custom.get(INTERRUPTED_KEY)
    info["recovered"] = custom.get(RECOVERED_KEY)
    if check:
        files = [p] if p.is_file() else sorted(p.glob("*.mcap"))
        damage = [d for f in files for d in check_mcap(f).damaged]
        info["damage"] = [d.describe() for d in damage]
        info["damaged"] = bool(damage)
    return info


# --- damage: scanning an MCAP file record by record ----------------------------------------

# The records a resynchronization may land on: a chunk (trusted once its CRC matches) or the
# data section's end. Schema and channel records are not: a compressor stores such short
# records verbatim inside chunk data, so a damaged chunk's bytes hold look-alikes.
_SYNC = re.compile(rb"\x06[\x00-\xff]{5}\x00\x00\x00|\x0f\x04\x00\x00\x00\x00\x00\x00\x00")
_OPCODES: Final = frozenset(int(o) for o in Opcode)
# Larger than any chunk a recorder writes; a header claiming more is damaged (and decompressing
# to a size read from damaged bytes could exhaust the memory).
_MAX_CHUNK_BYTES: Final = 1 << 30


@dataclass(frozen=True)
class Damage:
    """Bytes of an MCAP file that could not be used: where, how many, why, and the log-time span
    (s) of the chunk when its header was still readable."""

    file: str
    offset: int
    length: int
    reason: str
    start_s: float | None = None
    end_s: float | None = None

    def describe(self) -> str:
        span = (
            f", messages {self.start_s:.3f}-{self.end_s:.3f} s"
            if self.start_s is not None and self.end_s is not None
            else ""
        )
        return f"{self.file}: {self.length} bytes at offset {self.offset}{span}: {self.reason}"


@dataclass
class McapCheck:
    """What a scan of one MCAP file found: damaged spans, the unfinished tail, how it ended."""

    file: str
    damaged: list[Damage] = field(default_factory=list)
    tail_bytes: int = 0
    complete: bool = False  # reached the data section's end record
    stop_reason: str = ""
    chunks: int = 0  # intact chunks

    @property
    def ok(self) -> bool:
        return self.complete and not self.damaged


class _Parsed(NamedTuple):
    """A record that read back: where it ends and what it holds (None: nothing to salvage)."""

    end: int
    records: list[Any] | None


class _BadChunk(NamedTuple):
    """A chunk whose framing is intact (its lengths agree) but whose content is not."""

    end: int
    reason: str


def _parse_record(mm: Any, pos: int, size: int, strict: bool) -> _Parsed | _BadChunk | str:
    """The record at ``pos``, parsed with mcap's record readers; a string says why it is not.

    ``strict`` (when resynchronizing) accepts only a chunk whose CRC matches, or the data end.
    """
    if size - pos < 9:
        return "a partial record header"
    opcode = mm[pos]
    length = int.from_bytes(mm[pos + 1 : pos + 9], "little")
    end = pos + 9 + length
    if opcode not in _OPCODES:
        return f"unknown record type 0x{opcode:02x}"
    if end > size:
        return f"a {Opcode(opcode).name.lower()} record that runs past the end of the file"
    if opcode == Opcode.DATA_END:
        return _Parsed(end, None) if length == 4 else "a damaged data-end record"
    if strict and opcode != Opcode.CHUNK:
        return "not a record to resynchronize on"
    if opcode not in (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
        return _Parsed(end, None)  # indexes, metadata, attachments: nothing to salvage
    name = Opcode(opcode).name.lower()
    stream = ReadDataStream(io.BytesIO(mm[pos + 9 : end]))
    try:
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(stream)
        elif opcode == Opcode.SCHEMA:
            rec: Any = McapSchema.read(stream)
        elif opcode == Opcode.CHANNEL:
            rec = McapChannel.read(stream)
        else:
            rec = Message.read(stream, length)
    except Exception as err:  # mcap's readers raise struct, EndOfFile and Unicode errors
        return f"a damaged {name} record ({type(err).__name__})"
    if stream.count != length:
        return f"a damaged {name} record (its fields do not add up to its length)"
    if opcode != Opcode.CHUNK:
        return _Parsed(end, [rec])
    # The chunk's own lengths agree, so its end is trusted even if its content is damaged.
    if chunk.uncompressed_size > _MAX_CHUNK_BYTES:
        return _BadChunk(end, f"a damaged chunk (claims {chunk.uncompressed_size} bytes)")
    try:
        return _Parsed(end, breakup_chunk(chunk, validate_crc=True))
    except Exception as err:  # CRC, decompression or record errors: all mean damage
        return _BadChunk(end, f"a damaged chunk ({type(err).__name__}: {str(err)[:120]})")


def _chunk_span(mm: Any, pos: int, size: int) -> tuple[float | None, float | None]:
    """The log-time span (s) a chunk header at ``pos`` claims, if it is readable."""
    if mm[pos] != Opcode.CHUNK or size - pos < 25:
        return None, None
    start = int.from_bytes(mm[pos + 9 : pos + 17], "little")
    end = int.from_bytes(mm[pos + 17 : pos + 25], "little")
    if start > end or end > 2**63:
        return None, None
    return start * 1e-9, end * 1e-9


def _resync(mm: Any, start: int, size: int) -> tuple[int, _Parsed] | None:
    """The first intact chunk (or the data end) at or after ``start``, parsed; or None."""
    for m in _SYNC.finditer(mm, start):
        got = _parse_record(mm, m.start(), size, strict=True)
        if isinstance(got, _Parsed):
            return m.start(), got
    return None


def _scan_mcap(path: Path, check: McapCheck) -> Iterator[list[Any]]:
    """Yield the records (schemas, channels, messages) of every intact chunk and top-level
    record of one MCAP file, in file order; fill ``check`` with what could not be used.

    A chunk whose CRC fails but whose framing is intact is skipped and counted, and reading
    goes on after it. Any other record that fails (a damaged header, unknown bytes) is counted
    as damage and reading resumes at the next intact chunk, searched from the end of the last
    record known to be good (a skipped index record may have had a wrong length). What is left
    at the end without any intact chunk is the unfinished tail.
    """
    size = path.stat().st_size
    if size < len(_MAGIC):
        check.tail_bytes, check.stop_reason = size, "shorter than the MCAP magic bytes"
        return
    with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(_MAGIC)] != _MAGIC:
            raise BagError(f"{path}: not an MCAP file (bad magic bytes)")
        pos = good_end = len(_MAGIC)
        while True:
            if pos >= size:
                check.stop_reason = "the file ends after its last complete record (no summary)"
                return
            got = _parse_record(mm, pos, size, strict=False)
            if isinstance(got, _BadChunk):
                check.damaged.append(
                    Damage(str(path), pos, got.end - pos, got.reason, *_chunk_span(mm, pos, size))
                )
                pos = good_end = got.end
                continue
            if isinstance(got, str):
                found = _resync(mm, good_end, size)
                span = _chunk_span(mm, pos, size)
                if found is None:
                    if "past the end" in got or "partial record header" in got:
                        check.stop_reason = f"an unfinished record at offset {pos}: {got}"
                        check.tail_bytes = size - good_end
                    else:
                        n = size - good_end
                        check.damaged.append(Damage(str(path), good_end, n, got, *span))
                        check.stop_reason = f"damaged from offset {good_end} to the end"
                    return
                nxt, parsed = found
                reason = f"{got}; resumed at offset {nxt}"
                check.damaged.append(Damage(str(path), good_end, nxt - good_end, reason, *span))
                pos, got = nxt, parsed
            if mm[pos] == Opcode.DATA_END:
                check.complete, check.stop_reason = True, "complete file"
                return
            if mm[pos] == Opcode.CHUNK:
                check.chunks += 1
            pos = good_end = got.end
            if got.records:
                yield got.records


def check_mcap(path: str | Path) -> McapCheck:
    """Verify every chunk's CRC and every record's framing of one MCAP file; nothing is kept."""
    p = Path(path)
    check = McapCheck(str(p))
    for _ in _scan_mcap(p, check):
        pass
    return check


# --- recovery ------------------------------------------------------------------------------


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
    metadata.yaml says it was recovered (custom_data :data:`RECOVERED_KEY`).
    """
    src = Path(path)
    if not src.exists():
        raise BagError(f"{src}: no such file or directory")
    files = [src] if src.is_file() else sorted(src.glob("*.mcap"))
    if not files:
        raise BagError(f"{src}: no .mcap file to recover")
    dst = Path(out_dir) if out_dir is not None else _default_recovery_dir(src)
    for f in files:
        with open(f, "rb") as fh:
            if fh.read(8) != _MAGIC:
                raise BagError(f"{f}: not an MCAP file (bad magic bytes); nothing to recover")
    out = _BagWriter(dst, "zstd", 4 * 2**20)
    report = RecoveryReport(out_dir=dst, files=[str(f) for f in files])
    decoders: dict[tuple[str, bytes], Any] = {}
    channels: dict[str, _Channel] = {}
    counts: Counter[str] = Counter()
    bad: Counter[str] = Counter()
    foreign: Counter[str] = Counter()
    lost: Counter[str] = Counter()
    reasons: list[str] = []
    lost_known = True
    lost_in_damage = 0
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
    finally:
        out.close()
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
