"""``edgedrive record --ros TOPIC...``: live topics into a rosbag2/MCAP bag, as ``ros2 bag record``.

Each topic is subscribed raw (the CDR bytes as they arrived, never deserialized) once its type
is known from the graph, and written with its ros2msg schema into the project's bag writer, so
the bag has the same chunking and crash behaviour as a simulator recording: a chunk is
finished every ``chunk_seconds``, a SIGKILL loses at most the open chunk, and ``edgedrive bag
recover`` salvages the rest. Ctrl-C or SIGTERM closes the bag cleanly. Log times are the
arrival times (system clock, ns), as rosbag2's. A topic whose type has no schema here (not a
standard type nor edgedrive_msgs) is reported and not recorded; nothing is dropped silently.
"""

from __future__ import annotations

import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from edgedrive.data.bag.layout import INTERRUPTED_KEY
from edgedrive.ros.context import ros_context

DISCOVERY_POLL_S = 0.2


@dataclass
class LiveRecordSummary:
    out: str
    counts: dict[str, int]
    types: dict[str, str]
    unknown: dict[str, str] = field(default_factory=dict)  # topic -> type without a schema
    missing: list[str] = field(default_factory=list)  # topics never seen
    duration_s: float = 0.0
    interrupted: str | None = None

    def describe(self) -> str:
        lines = [
            f"recorded {sum(self.counts.values())} messages in {self.duration_s:.1f} s into {self.out}"
        ]
        for topic, n in sorted(self.counts.items()):
            lines.append(f"  {topic:28s} {n:7d}  {self.types[topic]}")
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
) -> LiveRecordSummary:
    """Record ``topics`` until ``duration_s`` (wall s; None: until SIGINT/SIGTERM or ``stop``)."""
    from edgedrive.data import bag_messages as bm
    from edgedrive.data.bag.writer import _BagWriter, _msgdef

    stop = stop or threading.Event()
    how: list[str] = []
    if threading.current_thread() is threading.main_thread():

        def on_signal(sig: int, _frame: Any) -> None:
            how.append(signal.Signals(sig).name)
            stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
    bag = _BagWriter(out, compression, chunk_size=8 << 20, chunk_seconds=chunk_seconds)  # type: ignore[arg-type]
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    unknown: dict[str, str] = {}
    lock = threading.Lock()
    t0 = time.monotonic()
    with ros_context(own_signals=True) as ctx:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from edgedrive.ros.msgs import message_class
        from edgedrive.ros.qos import sensor_qos

        node = rclpy.create_node("edgedrive_record", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        pending = [node.resolve_topic_name(t) for t in topics]
        next_poll = 0.0

        def subscribe(topic: str, kind: str) -> None:
            try:
                msgdef = _msgdef(kind)
                rihs = bm.typestore().hash_rihs01(kind)
                cls = message_class(kind)
            except Exception:  # not a type the typestore or this install knows
                unknown[topic] = kind
                return
            ch = bag.add_channel(topic, kind, msgdef, rihs)
            types[topic] = kind

            def on_msg(data: bytes) -> None:
                with lock:
                    bag.write(ch, time.time_ns(), data)
                    counts[topic] += 1

            # Best effort takes from reliable and best-effort publishers alike.
            node.create_subscription(cls, topic, on_msg, sensor_qos(), raw=True)

        try:
            while not stop.is_set() and (duration_s is None or time.monotonic() - t0 < duration_s):
                if pending and time.monotonic() >= next_poll:
                    graph = dict(node.get_topic_names_and_types())
                    for topic in list(pending):
                        if topic in graph:
                            pending.remove(topic)
                            subscribe(topic, graph[topic][0])
                    next_poll = time.monotonic() + DISCOVERY_POLL_S
                ex.spin_once(timeout_sec=0.05)
                bag.maybe_flush(chunk_seconds)
        finally:
            ex.shutdown()
            node.destroy_node()
            if how:
                bag.custom_data[INTERRUPTED_KEY] = how[0]
            bag.close()
    return LiveRecordSummary(
        out=str(out),
        counts=dict(counts),
        types=types,
        unknown=unknown,
        missing=pending,
        duration_s=time.monotonic() - t0,
        interrupted=how[0] if how else None,
    )
