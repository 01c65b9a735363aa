"""The low-level bag writer: MCAP files of CDR messages (``<name>_0.mcap``, then ``_1``... when
split by size or time) plus metadata.yaml, flushed chunk by chunk."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.data_stream import RecordBuilder
from mcap.records import Channel as McapChannel
from mcap.records import Schema as McapSchema
from mcap.writer import Writer as McapWriter

from edgedrive.data import bag_messages as bm
from edgedrive.data.bag.layout import (
    _CDR,
    _COMPRESSION,
    _MCAP_PROFILE,
    _NEVER,
    _ROS2MSG,
    METADATA_FILE,
    ROSBAG2_VERSION,
    Compression,
)
from edgedrive.data.bag_messages import BagError


class BagChannel(NamedTuple):
    """One topic of a :class:`BagWriter`'s bag: its MCAP channel id and its type."""

    id: int
    topic: str
    msgtype: str
    rihs01: str


class _FileStats:
    """One MCAP file of a bag: its name, log-time span (ns) and message count."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.min_ns: int | None = None
        self.max_ns: int | None = None
        self.count = 0
        self.size = 0

    def add(self, log_ns: int) -> None:
        self.min_ns = log_ns if self.min_ns is None else min(self.min_ns, log_ns)
        self.max_ns = log_ns if self.max_ns is None else max(self.max_ns, log_ns)
        self.count += 1


class BagWriter:
    """A rosbag2 directory of MCAP files, written from already serialized CDR messages.

    Without a split there is one file, ``<name>_0.mcap``. With ``split_bytes`` (file size) or
    ``split_seconds`` (log time spanned), as rosbag2's ``--max-bag-size`` and
    ``--max-bag-duration``, a file is finished (footer and summary written) at the first chunk
    boundary past either limit and the next one, ``<name>_1.mcap``, begins: every file but the
    open one is a complete MCAP file. ``on_file(path)`` is called for each finished file, the
    last one included (after metadata.yaml is written), from the thread that writes.
    """

    def __init__(
        self,
        out_dir: str | Path,
        compression: Compression,
        chunk_size: int,
        chunk_seconds: float = math.inf,
        *,
        split_bytes: int | None = None,
        split_seconds: float | None = None,
        on_file: Callable[[Path], None] | None = None,
    ) -> None:
        self.dir = Path(out_dir)
        if self.dir.exists() and (not self.dir.is_dir() or any(self.dir.iterdir())):
            raise BagError(f"{self.dir}: already exists and is not an empty directory")
        if compression not in _COMPRESSION:
            raise BagError(f"{self.dir}: compression must be one of {', '.join(_COMPRESSION)}")
        if split_bytes is not None and split_bytes <= 0:
            raise BagError(f"{self.dir}: split_bytes must be > 0 (got {split_bytes})")
        if split_seconds is not None and not split_seconds > 0:
            raise BagError(f"{self.dir}: split_seconds must be > 0 (got {split_seconds})")
        self.dir.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self._split_bytes = split_bytes
        self._split_ns = None if split_seconds is None else int(split_seconds * 1e9)
        self._on_file = on_file
        self.files: list[_FileStats] = []
        # topic -> (msgtype, msgdef, rihs01), in registration order: each new file repeats them.
        self._registered: dict[str, tuple[str, str, str]] = {}
        self._cids: dict[str, int] = {}
        self._open_file()
        self.chunk_size = chunk_size
        self._chunk_ns = math.inf if math.isinf(chunk_seconds) else int(chunk_seconds * 1e9)
        self._chunk_first_ns: int | None = None
        self.channels: dict[str, BagChannel] = {}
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

    @property
    def mcap_path(self) -> Path:
        """The MCAP file being written (the last one once closed)."""
        return self.dir / self.files[-1].name

    def _open_file(self) -> None:
        stats = _FileStats(f"{self.dir.name}_{len(self.files)}.mcap")
        # A BufferedWriter of our own: mcap's flush() then pushes every finished chunk to the OS.
        self._file = open(self.dir / stats.name, "xb")  # noqa: SIM115 - closed in _finish_file()
        self._writer = McapWriter(
            self._file, chunk_size=_NEVER, compression=_COMPRESSION[self.compression]
        )
        self._writer.start(profile=_MCAP_PROFILE, library="edgedrive")
        self._file.flush()  # the header reaches the OS now: a kill leaves a file that begins right
        self.files.append(stats)
        self._schemas: dict[tuple[str, str], int] = {}
        # The records repeated before each chunk, by channel id.
        self._defs: dict[int, bytes] = {}
        for topic, (msgtype, msgdef, _) in self._registered.items():
            self._cids[topic] = self._register(topic, msgtype, msgdef)

    def _finish_file(self, metadata: dict[str, Any] | None = None) -> Path:
        """Write the open file's footer (and the rosbag2 metadata record, if given); close it."""
        if metadata is not None:
            # rosbag2's mcap plugin keeps a copy of the metadata inside the file as well.
            self._writer.add_metadata(
                "rosbag2", {"serialized_metadata": yaml.safe_dump(metadata, sort_keys=False)}
            )
        self._writer.finish()
        self.files[-1].size = self._file.tell()
        self._file.close()
        return self.mcap_path

    def _split_due(self) -> bool:
        f = self.files[-1]
        if not f.count:
            return False
        if self._split_bytes is not None and self._file.tell() >= self._split_bytes:
            return True
        return (
            self._split_ns is not None
            and f.min_ns is not None
            and f.max_ns is not None
            and f.max_ns - f.min_ns >= self._split_ns
        )

    def add_channel(self, topic: str, msgtype: str, msgdef: str, rihs01: str) -> BagChannel:
        if topic in self.channels:
            raise BagError(f"{self.dir}: topic {topic} registered twice")
        self._registered[topic] = (msgtype, msgdef, rihs01)
        cid = self._register(topic, msgtype, msgdef)
        self._cids[topic] = cid
        ch = BagChannel(cid, topic, msgtype, rihs01)
        self.channels[topic] = ch
        return ch

    def _register(self, topic: str, msgtype: str, msgdef: str) -> int:
        """Register ``topic``'s schema and channel in the open file; its channel id there."""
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
        return cid

    def write(self, ch: BagChannel, log_ns: int, data: bytes | memoryview) -> None:
        payload = bytes(data) if isinstance(data, memoryview) else data
        cid = self._cids[ch.topic]  # this file's id of the channel
        self._writer.add_message(
            cid, log_time=log_ns, data=payload, publish_time=log_ns, sequence=self._seq[ch.id]
        )
        self._seq[ch.id] += 1
        self.counts[ch.topic] += 1
        self.files[-1].add(log_ns)
        self.payload_bytes += len(payload)
        self.min_ns = log_ns if self.min_ns is None else min(self.min_ns, log_ns)
        self.max_ns = log_ns if self.max_ns is None else max(self.max_ns, log_ns)
        self._pending += len(payload)
        self._in_chunk.add(cid)
        if self._chunk_first_ns is None:
            self._chunk_first_ns = log_ns
        if self._pending >= self.chunk_size or log_ns - self._chunk_first_ns >= self._chunk_ns:
            self.flush()

    def maybe_flush(self, max_interval_s: float) -> None:
        if self._pending and time.monotonic() - self._last_flush >= max_interval_s:
            self.flush()

    def flush(self) -> None:
        """Finish the open chunk and hand it to the OS (survives SIGKILL, not power loss); past a
        split limit, finish the file too and begin the next."""
        self._flush_chunk()
        if not self.closed and self._split_due():
            done = self._finish_file()
            self._open_file()
            if self._on_file is not None:
                self._on_file(done)

    def _flush_chunk(self) -> None:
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
        """Bytes of every MCAP file so far."""
        done = sum(f.size for f in self.files[:-1])
        return done + (self.files[-1].size if self.closed else self._file.tell())

    def metadata(self) -> dict[str, Any]:
        start = self.min_ns or 0
        duration = (self.max_ns - start) if self.max_ns is not None else 0
        total = sum(self.counts.values())

        def span(f: _FileStats) -> dict[str, Any]:
            first = f.min_ns if f.min_ns is not None else start
            return {
                "path": f.name,
                "starting_time": {"nanoseconds_since_epoch": first},
                "duration": {"nanoseconds": (f.max_ns or first) - first},
                "message_count": f.count,
            }

        return {
            "version": ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [f.name for f in self.files],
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
            "files": [span(f) for f in self.files],
            "custom_data": {"edgedrive.mcap_compression": self.compression, **self.custom_data},
            "ros_distro": "edgedrive",
        }

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._flush_chunk()  # the last chunk gets its definitions like every other
        info = self.metadata()
        last = self._finish_file(info)
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        tmp = self.dir / (METADATA_FILE + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(self.dir / METADATA_FILE)
        if self._on_file is not None:
            self._on_file(last)


def msgdef_text(msgtype: str) -> str:
    """The ros2msg schema text of ``msgtype``; custom types keep their commented definition."""
    text, _ = bm.typestore().generate_msgdef(msgtype, ros_version=2)
    custom = bm.CUSTOM_MSGS.get(msgtype)
    if custom is None:
        return text
    sep = "=" * 80 + "\n"
    parts = text.split(sep)
    return sep.join([custom.rstrip("\n") + "\n", *parts[1:]])
