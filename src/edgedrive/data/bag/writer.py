"""The low-level bag writer: one MCAP file of CDR messages plus metadata.yaml, flushed chunk by chunk."""

from __future__ import annotations

import math
import time
from collections import Counter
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
    text, _ = bm.typestore().generate_msgdef(msgtype, ros_version=2)
    custom = bm.CUSTOM_MSGS.get(msgtype)
    if custom is None:
        return text
    sep = "=" * 80 + "\n"
    parts = text.split(sep)
    return sep.join([custom.rstrip("\n") + "\n", *parts[1:]])
