"""The recorder: edgedrive messages in, a rosbag2/MCAP bag out (:class:`BagRecorder`)."""

from __future__ import annotations

import logging
import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import Field

from edgedrive.config import StrictModel, validate
from edgedrive.data import bag_messages as bm
from edgedrive.data.bag.layout import (
    INTERRUPTED_KEY,
    Compression,
    ImageFormat,
)
from edgedrive.data.bag.writer import BagChannel, BagWriter, msgdef_text
from edgedrive.data.bag_messages import BagError
from edgedrive.types import CarCommand, Image, LaserScan, Odometry, Twist

log = logging.getLogger(__name__)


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
    split_bytes: int | None = Field(
        None, ge=1024, description="begin a new MCAP file past this size (bytes); None: never"
    )
    split_seconds: float | None = Field(
        None, gt=0.0, description="begin a new MCAP file once one spans this much log time (s)"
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


class BagRecorder:
    """Write edgedrive messages to a rosbag2/MCAP bag; use as a context manager.

    ``out_dir`` must not exist (or be empty). ``topics`` overrides the topic name per kind
    (keys of :data:`edgedrive.data.bag_messages.DEFAULT_TOPICS`); ``image_format`` "raw" writes
    sensor_msgs/Image on the ``image`` topic, "jpeg" sensor_msgs/CompressedImage on
    ``image_jpeg``. With ``on_error="raise"`` a message that cannot be written raises
    :class:`BagError` after being counted as dropped; with "count" it is only counted (and
    its reason kept in :meth:`summary`), for live recording that must not stop.

    ``split_bytes`` / ``split_seconds`` split the bag into several MCAP files (rosbag2's
    ``--max-bag-size`` / ``--max-bag-duration``); ``on_file(path)`` is called as each one is
    finished (a complete MCAP file), the last after metadata.yaml is written.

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
        split_bytes: int | None = None,
        split_seconds: float | None = None,
        on_file: Callable[[Path], None] | None = None,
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
                "split_bytes": split_bytes,
                "split_seconds": split_seconds,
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
        self._bag = BagWriter(
            out_dir,
            cfg.compression,
            cfg.chunk_size,
            cfg.chunk_seconds,
            split_bytes=cfg.split_bytes,
            split_seconds=cfg.split_seconds,
            on_file=on_file,
        )
        self._channels: dict[str, BagChannel] = {}
        self.dropped: Counter[str] = Counter()
        self.errors: list[str] = []
        self._t0 = time.monotonic()

    @classmethod
    def from_config(
        cls,
        out_dir: str | Path,
        cfg: RecorderConfig,
        on_file: Callable[[Path], None] | None = None,
    ) -> BagRecorder:
        return cls(out_dir, **cfg.model_dump(), on_file=on_file)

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

    def _channel(self, kind: str) -> BagChannel:
        ch = self._channels.get(kind)
        if ch is None:
            msgtype = bm.KIND_TYPES[kind]
            ch = self._bag.add_channel(
                self.topics[kind],
                msgtype,
                msgdef_text(msgtype),
                bm.typestore().hash_rihs01(msgtype),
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
            data = bm.typestore().serialize_cdr(msg, ch.msgtype)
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
