"""``edgedrive record --ros TOPIC...``: live topics into a rosbag2/MCAP bag, as ``ros2 bag record``.

Each topic is subscribed raw (the CDR bytes as they arrived, never deserialized) once its type
is known from the graph, with the QoS its publishers offer (``qos.recording_qos``: reliable
from reliable publishers, a history of a second of frames), and written with its ros2msg
schema into the project's bag writer, so the bag has the same chunking and crash behaviour as a
simulator recording: a chunk is finished every ``chunk_seconds``, a SIGKILL loses at most the
open chunk, and ``edgedrive bag recover`` salvages the rest.

The executor's callback only stamps a message and puts it on its topic's queue
(:class:`TopicQueues`, bounded in bytes); a writer thread of its own writes and compresses the
chunks, so a slow chunk never holds up the taking of messages off DDS. A message that finds its
queue full is counted as dropped, per topic, and reported; nothing is dropped silently. When the
writer fails (a full disk), the recording stops: the messages it leaves unwritten (the rest of
its batch, everything still queued) are counted per topic, and the error says how many.

Ctrl-C or SIGTERM closes the bag cleanly. Log times are the arrival times (system clock, ns), as
rosbag2's. A type's schema (:func:`message_schema`) is the typestore's (the standard types, and
edgedrive's own CarCommand and GroundTruth), else the ``.msg`` files its interface package
installed (``share/<package>/msg/<Name>.msg``, with the types it uses, as rosbag2 reads them):
every edgedrive_msgs type (SignDetections on ``/detections``, SignDetection, Command2D) and any
other built interface package. A topic whose type has neither is reported and not recorded. ``split_bytes`` / ``split_seconds`` split the bag into several MCAP
files, each handed to ``on_file`` once finished (the bucket uploader,
``storage.paths.output_recording``).
"""

from __future__ import annotations

import functools
import importlib.util
import logging
import os
import signal
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedrive.data.bag.layout import INTERRUPTED_KEY
from edgedrive.errors import UserError
from edgedrive.ros.context import ros_context

log = logging.getLogger(__name__)

DISCOVERY_POLL_S = 0.2
#: Bytes that may wait per topic for the writer: about 4.5 s of raw 960x544 frames at 30 Hz.
QUEUE_BYTES = 200 * 2**20
WRITER_WAIT_S = 0.05


class TopicQueues:
    """A FIFO queue per topic between the executor and the writer thread, each holding at most
    ``max_bytes``; a message that does not fit is counted in :attr:`overflow`, never queued."""

    def __init__(self, max_bytes: int = QUEUE_BYTES) -> None:
        self.max_bytes = max_bytes
        self._cv = threading.Condition()
        self._queues: dict[str, deque[tuple[int, bytes]]] = {}
        self._bytes: Counter[str] = Counter()
        self.overflow: Counter[str] = Counter()
        #: Messages taken off DDS that no writer will write (it failed): see :meth:`discard`.
        self.unwritten: Counter[str] = Counter()
        self.peak_bytes: Counter[str] = Counter()
        self.closed = False
        self._discarding = False

    def put(self, topic: str, log_ns: int, data: bytes) -> bool:
        """Queue one message; False (and counted) when its topic's queue is full or the writer
        is gone."""
        with self._cv:
            if self._discarding:
                self.unwritten[topic] += 1
                return False
            q = self._queues.setdefault(topic, deque())
            size = self._bytes[topic] + len(data)
            if q and size > self.max_bytes:  # one message alone always fits
                self.overflow[topic] += 1
                return False
            q.append((log_ns, data))
            self._bytes[topic] = size
            self.peak_bytes[topic] = max(self.peak_bytes[topic], size)
            self._cv.notify()
            return True

    def take(self, timeout_s: float) -> list[tuple[int, str, bytes]]:
        """Everything queued, oldest first (waits up to ``timeout_s`` for something)."""
        with self._cv:
            if not any(self._queues.values()) and not self.closed:
                self._cv.wait(timeout_s)
            out = [(t, topic, d) for topic, q in self._queues.items() for t, d in q]
            for q in self._queues.values():
                q.clear()
            self._bytes.clear()
        out.sort(key=lambda item: item[0])
        return out

    def close(self) -> None:
        """No more messages come; the writer drains what is left and ends."""
        with self._cv:
            self.closed = True
            self._cv.notify_all()

    def count_unwritten(self, topics: Iterable[str]) -> None:
        """Count messages taken off the queue that the writer did not write, one per topic."""
        with self._cv:
            self.unwritten.update(topics)

    def discard(self) -> int:
        """The writer is gone: count everything still queued (and every later message) in
        :attr:`unwritten`; returns how many were queued."""
        with self._cv:
            n = 0
            for topic, q in self._queues.items():
                self.unwritten[topic] += len(q)
                n += len(q)
                q.clear()
            self._bytes.clear()
            self.closed = self._discarding = True
            self._cv.notify_all()
            return n


class QueueWriter:
    """The writer thread: writes the queued messages, oldest first, into ``bag`` and finishes
    its chunks as they come due. An error (a full disk) stops the recording (sets ``stop``),
    is kept in :attr:`failure`, and every message of the batch it was writing that did not
    reach the bag is counted in ``queues.unwritten``."""

    def __init__(
        self,
        queues: TopicQueues,
        bag: Any,
        channels: dict[str, Any],
        lock: threading.Lock,
        chunk_seconds: float,
        stop: threading.Event,
    ) -> None:
        self.queues, self.bag, self.channels, self.lock = queues, bag, channels, lock
        self.chunk_seconds, self.stop = chunk_seconds, stop
        self.failure: BaseException | None = None
        self._thread = threading.Thread(
            target=self._run, name="edgedrive-record-writer", daemon=True
        )

    def start(self) -> QueueWriter:
        self._thread.start()
        return self

    def join(self) -> None:
        if self._thread.ident is not None:  # started
            self._thread.join()

    def _run(self) -> None:
        batch: list[tuple[int, str, bytes]] = []
        written = 0
        try:
            while True:
                batch, written = self.queues.take(WRITER_WAIT_S), 0
                with self.lock:
                    for log_ns, topic, data in batch:
                        self.bag.write(self.channels[topic], log_ns, data)
                        written += 1
                    self.bag.maybe_flush(self.chunk_seconds)
                if not batch and self.queues.closed:
                    return
        except BaseException as err:  # a full disk: stop recording, say why
            self.failure = err
            self.queues.count_unwritten(topic for _, topic, _ in batch[written:])
            self.stop.set()


@dataclass
class LiveRecordSummary:
    out: str
    counts: dict[str, int]
    types: dict[str, str]
    unknown: dict[str, str] = field(default_factory=dict)  # topic -> type without a schema
    missing: list[str] = field(default_factory=list)  # topics never seen
    dropped: dict[str, int] = field(default_factory=dict)  # topic -> queue overflows
    unwritten: dict[str, int] = field(default_factory=dict)  # topic -> lost to a writer failure
    reliable: dict[str, bool] = field(default_factory=dict)  # topic -> subscribed reliable
    peak_queue_mb: float = 0.0
    files: list[str] = field(default_factory=list)
    duration_s: float = 0.0
    interrupted: str | None = None

    def describe(self) -> str:
        lines = [
            f"recorded {sum(self.counts.values())} messages in {self.duration_s:.1f} s into "
            f"{self.out} ({len(self.files)} MCAP file(s)); dropped {sum(self.dropped.values())} "
            f"(writer queue full); largest queue {self.peak_queue_mb:.1f} MB"
        ]
        for topic, n in sorted(self.counts.items()):
            qos = "reliable" if self.reliable.get(topic) else "best effort"
            lines.append(f"  {topic:28s} {n:7d}  {self.types[topic]} ({qos})")
        for topic, n in sorted(self.dropped.items()):
            lines.append(f"  {topic:28s} DROPPED {n} messages: the writer queue was full")
        for topic, n in sorted(self.unwritten.items()):
            lines.append(f"  {topic:28s} NOT WRITTEN {n} messages: the bag writer failed")
        for topic, kind in sorted(self.unknown.items()):
            lines.append(f"  {topic:28s} NOT RECORDED: no schema for {kind}")
        for topic in self.missing:
            lines.append(f"  {topic:28s} NOT RECORDED: never published")
        return "\n".join(lines)


def record_topics(
    topics: list[str],
    out: str | Path,
    duration_s: float | None = None,
    compression: str = "zstd",
    chunk_seconds: float = 1.0,
    stop: threading.Event | None = None,
    *,
    split_bytes: int | None = None,
    split_seconds: float | None = None,
    on_file: Callable[[Path], None] | None = None,
    queue_bytes: int = QUEUE_BYTES,
) -> LiveRecordSummary:
    """Record ``topics`` until ``duration_s`` (wall s; None: until SIGINT/SIGTERM or ``stop``)."""
    from edgedrive.data.bag.writer import BagChannel, BagWriter

    stop = stop or threading.Event()
    bag = BagWriter(
        out,
        compression,  # type: ignore[arg-type]
        chunk_size=8 << 20,
        chunk_seconds=chunk_seconds,
        split_bytes=split_bytes,
        split_seconds=split_seconds,
        on_file=on_file,
    )
    how: list[str] = []
    before: dict[int, Any] = {}  # the signal handlers to put back at the end
    if threading.current_thread() is threading.main_thread():

        def on_signal(sig: int, _frame: Any) -> None:
            how.append(signal.Signals(sig).name)
            stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            before[sig] = signal.signal(sig, on_signal)
    queues = TopicQueues(queue_bytes)
    channels: dict[str, BagChannel] = {}
    types: dict[str, str] = {}
    unknown: dict[str, str] = {}
    reliable: dict[str, bool] = {}
    pending: list[str] = list(topics)
    bag_lock = threading.Lock()  # the writer thread's writes against add_channel
    writer = QueueWriter(queues, bag, channels, bag_lock, chunk_seconds, stop)
    t0 = time.monotonic()
    error: BaseException | None = None
    try:
        writer.start()
        with ros_context(own_signals=True) as ctx:
            import rclpy
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.qos import ReliabilityPolicy

            from edgedrive.ros.msgs import message_class
            from edgedrive.ros.qos import recording_qos

            node = rclpy.create_node("edgedrive_record", context=ctx)
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(node)
            pending[:] = [node.resolve_topic_name(t) for t in topics]
            next_poll = 0.0

            def subscribe(topic: str, kind: str) -> None:
                try:
                    msgdef, rihs = message_schema(kind)
                    cls = message_class(kind)
                except Exception:  # not a type the typestore or this install knows
                    unknown[topic] = kind
                    return
                with bag_lock:
                    channels[topic] = bag.add_channel(topic, kind, msgdef, rihs)
                types[topic] = kind
                offered = [p.qos_profile for p in node.get_publishers_info_by_topic(topic)]
                qos = recording_qos(offered)
                reliable[topic] = qos.reliability == ReliabilityPolicy.RELIABLE

                def on_msg(data: bytes) -> None:
                    queues.put(topic, time.time_ns(), data)

                node.create_subscription(cls, topic, on_msg, qos, raw=True)

            try:
                while not stop.is_set() and (
                    duration_s is None or time.monotonic() - t0 < duration_s
                ):
                    if pending and time.monotonic() >= next_poll:
                        graph = dict(node.get_topic_names_and_types())
                        for topic in list(pending):
                            if topic in graph:
                                pending.remove(topic)
                                subscribe(topic, graph[topic][0])
                        next_poll = time.monotonic() + DISCOVERY_POLL_S
                    ex.spin_once(timeout_sec=0.05)
            finally:
                ex.shutdown()
                node.destroy_node()
    except BaseException as err:  # rclpy init, create_node, a bug: the bag is closed all the same
        error = err
        raise
    finally:
        queues.close()
        writer.join()
        queues.discard()  # what a failed writer left queued: counted, never silently gone
        failure = writer.failure
        if how:
            bag.custom_data[INTERRUPTED_KEY] = how[0]
        elif failure is not None or error is not None:
            bag.custom_data[INTERRUPTED_KEY] = f"error: {failure or error!r}"[:200]
        _close_bag(bag, failure or error)
        for sig, handler in before.items():
            signal.signal(sig, handler)
    summary = LiveRecordSummary(
        out=str(out),
        counts={t: bag.counts[t] for t in channels},
        types=types,
        unknown=unknown,
        missing=pending,
        dropped={t: n for t, n in queues.overflow.items() if n},
        unwritten={t: n for t, n in queues.unwritten.items() if n},
        reliable=reliable,
        peak_queue_mb=max(queues.peak_bytes.values(), default=0) / 1e6,
        files=[f.name for f in bag.files],
        duration_s=time.monotonic() - t0,
        interrupted=how[0] if how else None,
    )
    if failure is not None:
        raise _writer_failed(failure, summary)
    return summary


def _prefixes(package: str) -> list[Path]:
    """Install prefixes where ``package``'s interface files may be: AMENT_PREFIX_PATH's (a
    sourced ROS or colcon workspace), this Python's (the venv tools/build-msgs installs into),
    and the folders above the package's Python module (a colcon install without sourcing)."""
    out = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    out.append(Path(sys.prefix))
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        out += list(Path(spec.origin).resolve().parents)
    return out


def find_msg_file(msgtype: str) -> Path | None:
    """The installed ``.msg`` file of ``pkg/msg/Name`` (see :func:`_prefixes`), or None."""
    parts = msgtype.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        return None
    pkg, sub, name = parts
    for prefix in _prefixes(pkg):
        f = prefix / "share" / pkg / sub / f"{name}.msg"
        if f.is_file():
            return f
    return None


def _nested(field_type: object) -> list[str]:
    """The message type names inside a rosbags field type (nested through arrays)."""
    if isinstance(field_type, str):
        return [field_type] if field_type.count("/") == 2 else []
    if isinstance(field_type, tuple):
        return [n for part in field_type for n in _nested(part)]
    return []


@functools.cache
def message_schema(msgtype: str) -> tuple[str, str]:
    """(ros2msg schema text, RIHS01 type hash) of ``msgtype`` for the bag: the typestore's,
    else built from the installed ``.msg`` files of it and of every type it uses that the
    typestore lacks (its own text, comments kept, heads the schema). KeyError when a type
    has no definition anywhere."""
    from rosbags.typesys import get_types_from_msg

    from edgedrive.data import bag_messages as bm
    from edgedrive.data.bag.writer import msgdef_text

    store = bm.typestore()
    if msgtype in store.fielddefs:
        return msgdef_text(msgtype), store.hash_rihs01(msgtype)
    store = bm.build_typestore()  # a copy of its own: the shared one stays as it was
    texts: dict[str, str] = {}
    todo = [msgtype]
    while todo:
        kind = todo.pop()
        if kind in store.fielddefs or kind in texts:
            continue
        f = find_msg_file(kind)
        if f is None:
            raise KeyError(f"no message definition for {kind} (no share/.../{kind}.msg found)")
        texts[kind] = f.read_text(encoding="utf-8")
        types = get_types_from_msg(texts[kind], kind)
        store.register(types)
        for _consts, fields in types.values():
            todo += [n for _name, ftype in fields for n in _nested(ftype)]
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    sep = "=" * 80 + "\n"
    parts = text.split(sep)
    return sep.join([texts[msgtype].rstrip("\n") + "\n", *parts[1:]]), store.hash_rihs01(msgtype)


class RecordingFailed(UserError):
    """The bag writer failed (a full disk): the recording stopped; :attr:`summary` says what
    was written and what was not."""

    def __init__(self, message: str, summary: LiveRecordSummary) -> None:
        super().__init__(message)
        self.summary = summary


def _writer_failed(failure: BaseException, summary: LiveRecordSummary) -> BaseException:
    """The error to raise for a writer failure: a :class:`RecordingFailed` naming the bag and
    the messages lost for an OSError or UserError; any other (a bug) as it is, with that note."""
    lost = sum(summary.unwritten.values())
    per_topic = ", ".join(f"{t} {n}" for t, n in sorted(summary.unwritten.items()))
    text = (
        f"{summary.out}: writing the bag failed ({failure}); the recording stopped, "
        f"{sum(summary.counts.values())} messages written and closed; {lost} messages taken "
        f"off DDS were not written" + (f" ({per_topic})" if per_topic else "")
    )
    if isinstance(failure, (OSError, UserError)):
        err = RecordingFailed(text, summary)
        err.__cause__ = failure
        return err
    failure.add_note(text)
    return failure


def _close_bag(bag: Any, first: BaseException | None) -> None:
    """Close ``bag``; an error from that, when an earlier one (``first``) is already on its
    way, is logged and noted on it rather than hiding it."""
    try:
        bag.close()
    except BaseException as err:
        if first is None:
            raise
        log.error("closing the bag after %r also failed: %r", first, err)
        first.add_note(f"closing the bag also failed: {err!r}")
