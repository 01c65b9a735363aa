"""The live recorder's per-topic queues: bounded in bytes, overflow counted per topic, FIFO."""

from __future__ import annotations

import threading

from edgedrive.ros.live_record import TopicQueues


def test_queues_are_bounded_per_topic_and_count_what_they_refuse() -> None:
    q = TopicQueues(max_bytes=1000)
    assert all(q.put("/image_raw", i, b"x" * 300) for i in range(3))
    assert not q.put("/image_raw", 3, b"x" * 300)  # 1200 > 1000: refused, counted
    assert q.put("/odom", 4, b"y" * 300)  # another topic has its own budget
    assert q.put("/big", 5, b"z" * 5000)  # one message alone always fits
    assert not q.put("/big", 6, b"z")
    assert dict(q.overflow) == {"/image_raw": 1, "/big": 1}
    got = q.take(0.0)
    assert [t for t, _, _ in got] == [0, 1, 2, 4, 5]  # oldest first, across topics
    assert q.peak_bytes["/image_raw"] == 900
    assert q.put("/image_raw", 7, b"x" * 900)  # taken: the budget is free again


def test_take_waits_for_a_message_and_close_wakes_the_writer() -> None:
    q = TopicQueues()
    threading.Timer(0.05, lambda: q.put("/a", 1, b"m")).start()
    assert q.take(5.0) == [(1, "/a", b"m")]
    threading.Timer(0.05, q.close).start()
    assert q.take(5.0) == [] and q.closed


def test_the_summary_reports_every_refused_message() -> None:
    from edgedrive.ros.live_record import LiveRecordSummary

    s = LiveRecordSummary(
        out="bag",
        counts={"/image_raw": 10},
        types={"/image_raw": "sensor_msgs/msg/Image"},
        dropped={"/image_raw": 3},
        reliable={"/image_raw": True},
        files=["bag_0.mcap"],
    )
    text = s.describe()
    assert "dropped 3 (writer queue full)" in text
    assert "/image_raw" in text and "DROPPED 3 messages" in text and "(reliable)" in text


class _FailingBag:
    """Stands in for the bag writer: the ``fail_at``-th write (0-based) raises ENOSPC."""

    def __init__(self, fail_at: int) -> None:
        self.fail_at, self.written = fail_at, []

    def write(self, ch: str, log_ns: int, data: bytes) -> None:
        if len(self.written) == self.fail_at:
            raise OSError(28, "No space left on device")
        self.written.append(log_ns)

    def maybe_flush(self, chunk_seconds: float) -> None:
        pass


def test_a_failed_writer_counts_every_message_it_leaves_unwritten() -> None:
    from edgedrive.ros.live_record import QueueWriter

    q = TopicQueues()
    for i in range(5):
        q.put("/image_raw" if i % 2 == 0 else "/odom", i, b"m")
    stop = threading.Event()
    bag = _FailingBag(fail_at=2)
    w = QueueWriter(q, bag, {"/image_raw": "i", "/odom": "o"}, threading.Lock(), 1.0, stop)
    w.start().join()
    assert isinstance(w.failure, OSError) and stop.is_set()  # the recording is told to stop
    assert bag.written == [0, 1]
    assert dict(q.unwritten) == {"/image_raw": 2, "/odom": 1}  # messages 2, 3, 4 of the batch
    # Messages that arrive before the recorder notices, and what is still queued, are counted.
    q.put("/odom", 5, b"m")
    assert q.discard() == 1
    assert not q.put("/odom", 6, b"m")
    assert dict(q.unwritten) == {"/image_raw": 2, "/odom": 3}


def test_a_failure_to_start_ros_still_closes_the_bag_and_ends_the_writer(
    tmp_path, monkeypatch
) -> None:
    """rclpy init failing (here: the context itself) must leave a closed bag, not a spinning
    writer thread and a header-only MCAP without metadata.yaml."""
    import contextlib

    import pytest

    from edgedrive.data.bag import bag_info
    from edgedrive.ros import live_record

    @contextlib.contextmanager
    def broken_context(**_kw):
        raise RuntimeError("rcl_init failed")
        yield

    monkeypatch.setattr(live_record, "ros_context", broken_context)
    before = {t.name for t in threading.enumerate()}
    stop = threading.Event()
    with pytest.raises(RuntimeError, match="rcl_init failed"):
        live_record.record_topics(["/image_raw"], tmp_path / "bag", stop=stop)
    assert "edgedrive-record-writer" not in {t.name for t in threading.enumerate()} - before
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
    info = bag_info(tmp_path / "bag")
    assert "rcl_init failed" in info["interrupted"] and not info["damaged"]


def test_an_error_closing_the_bag_does_not_hide_the_first_failure() -> None:
    import pytest

    from edgedrive.ros.live_record import _close_bag

    class BadClose:
        def close(self) -> None:
            raise OSError(28, "No space left on device")

    first = OSError(5, "Input/output error")
    _close_bag(BadClose(), first)  # logged and noted on the first, not raised
    assert any("closing the bag also failed" in n for n in first.__notes__)
    with pytest.raises(OSError, match="No space"):
        _close_bag(BadClose(), None)  # alone, it is the error


def test_a_writer_failure_is_a_clear_error_with_the_lost_messages() -> None:
    from edgedrive.ros.live_record import LiveRecordSummary, RecordingFailed, _writer_failed

    s = LiveRecordSummary(
        out="bags/run1",
        counts={"/image_raw": 40},
        types={"/image_raw": "sensor_msgs/msg/Image"},
        unwritten={"/image_raw": 7},
    )
    err = _writer_failed(OSError(28, "No space left on device"), s)
    assert isinstance(err, RecordingFailed) and err.summary is s
    assert "bags/run1" in str(err) and "No space left" in str(err)
    assert "40 messages written" in str(err) and "7 messages taken off DDS" in str(err)
    assert "NOT WRITTEN 7 messages" in s.describe()
    bug = KeyError("/odom")  # not a user's problem: raised as it is, the count noted on it
    assert _writer_failed(bug, s) is bug and "7 messages" in bug.__notes__[0]
