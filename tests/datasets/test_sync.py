"""ApproximateTime synchronization: a worked example and the policy's defining properties."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edgedrive.data.sync import ApproximateTimeSync, DropReason, SyncedSet, sync_messages


def _pairs(sets: list[SyncedSet]) -> list[tuple[float, ...]]:
    return [s.stamps for s in sets]


def test_worked_example_two_topics() -> None:
    """Hand-traced against message_filters' algorithm (queue 10, slop 0.2 s)."""
    sync = ApproximateTimeSync(["a", "b"], queue_size=10, slop_s=0.2)
    out: list[SyncedSet] = []
    # b@0.05 makes the candidate (0.0, 0.05) but an a message between 0.0 and 0.25 could still
    # make a better one, so nothing is published until the next a arrives.
    assert sync.push("a", 0.0, "a0") == []
    assert sync.push("b", 0.05, "b0") == []
    out += sync.push("a", 1.0, "a1")
    assert _pairs(out) == [(0.0, 0.05)]
    assert out[0]["a"] == "a0" and out[0]["b"] == "b0"
    out += sync.push("b", 1.1, "b1")
    out += sync.push("a", 2.0, "a2")
    assert _pairs(out) == [(0.0, 0.05), (1.0, 1.1)]
    # 2.0 and 2.3 are 0.3 s apart: a2 can never be matched and is dropped, then b2.3 too.
    out += sync.push("b", 2.3, "b2")
    out += sync.push("a", 3.0, "a3")
    out += sync.push("b", 3.05, "b3")
    assert sync.dropped["a"][DropReason.UNMATCHED] == 1
    assert sync.dropped["b"][DropReason.UNMATCHED] == 1
    out += sync.finish()
    assert _pairs(out) == [(0.0, 0.05), (1.0, 1.1), (3.0, 3.05)]
    assert sync.stats()["sets"] == 3


def test_better_candidate_supersedes_older_message() -> None:
    sync = ApproximateTimeSync(["a", "b"], queue_size=10, slop_s=0.2)
    sync.push("a", 0.0)
    sync.push("a", 0.1)
    assert sync.push("b", 0.12) == []
    out = sync.push("a", 0.3)
    # (0.1, 0.12) spans less than (0.0, 0.12): a@0.0 is passed over for good.
    assert _pairs(out) == [(0.1, 0.12)]
    assert sync.dropped["a"][DropReason.SUPERSEDED] == 1


def test_rate_bound_publishes_without_waiting() -> None:
    """With a known minimum period for topic a, the set is provably best at once."""
    sync = ApproximateTimeSync(
        ["a", "b"], queue_size=10, slop_s=0.2, inter_message_lower_bound_s=[0.5, 0.0]
    )
    sync.push("a", 0.0)
    assert _pairs(sync.push("b", 0.05)) == [(0.0, 0.05)]


def test_callback_receives_every_set() -> None:
    got: list[SyncedSet] = []
    sync = ApproximateTimeSync(["img", "cmd"], callback=got.append)
    returned = []
    for k in range(20):
        returned += sync.push("img", k / 30)
        returned += sync.push("cmd", k / 30 + 0.001)
    returned += sync.finish()
    assert len(got) == 20 and got == returned


def test_stopped_stream_does_not_stall_others() -> None:
    sync = ApproximateTimeSync(["a", "b"], queue_size=5, slop_s=0.05)
    sets = []
    for k in range(10):
        sets += sync.push("a", k * 0.1)
        sets += sync.push("b", k * 0.1 + 0.01)
    n_before = len(sets)
    for k in range(10, 110):  # b goes silent for 10 s
        sets += sync.push("a", k * 0.1)
        assert sync.waiting()["a"] <= 5
    assert sync.dropped["a"][DropReason.OVERFLOW] + sync.dropped["a"][DropReason.UNMATCHED] >= 90
    for k in range(110, 120):  # b comes back and matching resumes
        sets += sync.push("a", k * 0.1)
        sets += sync.push("b", k * 0.1 + 0.01)
    assert len(sets) - n_before >= 8
    assert all(s.span <= 0.05 for s in sets)


def test_late_stream_within_queue_is_fully_matched() -> None:
    """b's messages arrive 0.2 s (6 messages at 30 Hz) after a's with the same stamps."""
    sync = ApproximateTimeSync(["a", "b"], queue_size=10, slop_s=0.01)
    events = [(k / 30, "a", k / 30) for k in range(60)]
    events += [(k / 30 + 0.2, "b", k / 30) for k in range(60)]
    sets = []
    for _, topic, stamp in sorted(events):
        sets += sync.push(topic, stamp, (topic, stamp))
    sets += sync.finish()
    assert len(sets) == 60
    assert all(s.stamps[0] == s.stamps[1] for s in sets)
    assert sync.dropped_total() == 0


def test_out_of_order_message_is_counted_not_used() -> None:
    sync = ApproximateTimeSync(["a", "b"])
    sync.push("a", 1.0)
    sync.push("a", 0.5)
    assert sync.dropped["a"][DropReason.OUT_OF_ORDER] == 1
    assert sync.waiting()["a"] == 1


def test_bad_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="at least 2"):
        ApproximateTimeSync(["a"])
    with pytest.raises(ValueError, match="queue_size"):
        ApproximateTimeSync(["a", "b"], queue_size=0)
    with pytest.raises(ValueError, match="slop_s"):
        ApproximateTimeSync(["a", "b"], slop_s=-1)
    with pytest.raises(KeyError, match="not synchronized"):
        ApproximateTimeSync(["a", "b"]).push("c", 0.0)


def test_sync_messages_uses_header_stamps() -> None:
    class Stamped:
        def __init__(self, stamp: float) -> None:
            self.stamp = stamp

    # Log times are 0.5 s late for the image; its own stamp matches the command's log time.
    stream = []
    for k in range(10):
        stream.append(("/image", k + 0.5, Stamped(float(k))))
        stream.append(("/cmd", k + 0.5, "cmd"))
        stream.append(("/other", k + 0.5, "ignored"))
    stream.sort(key=lambda m: m[1])
    by_header = list(sync_messages(stream, ["/image", "/cmd"], slop_s=0.1))
    by_log = list(sync_messages(stream, ["/image", "/cmd"], slop_s=0.1, stamp="log"))
    assert len(by_log) == 10
    # With header stamps the image is 0.5 s before its command: nothing is within 0.1 s.
    assert by_header == []


# --- properties over random streams --------------------------------------------------------

_topic_stream = st.lists(
    st.floats(min_value=0.001, max_value=0.5, allow_nan=False), min_size=0, max_size=25
)


@st.composite
def _streams(draw: st.DrawFn) -> tuple[list[list[float]], list[float]]:
    n = draw(st.integers(min_value=2, max_value=4))
    stamps = []
    delays = []
    for _ in range(n):
        gaps = draw(_topic_stream)
        start = draw(st.floats(min_value=0.0, max_value=1.0))
        stamps.append([start + sum(gaps[: k + 1]) for k in range(len(gaps))])
        delays.append(draw(st.floats(min_value=0.0, max_value=0.3)))
    return stamps, delays


@settings(max_examples=150, deadline=None)
@given(
    streams=_streams(),
    queue=st.integers(min_value=1, max_value=8),
    slop=st.floats(min_value=0.0, max_value=0.4),
    bounds=st.booleans(),
)
def test_policy_properties(
    streams: tuple[list[list[float]], list[float]], queue: int, slop: float, bounds: bool
) -> None:
    stamps, delays = streams
    n = len(stamps)
    topics = [f"t{i}" for i in range(n)]
    # A lower bound that really holds for each stream (its smallest gap), or none.
    lower = None
    if bounds:
        lower = [min((b - a for a, b in zip(s, s[1:], strict=False)), default=0.0) for s in stamps]
    sync = ApproximateTimeSync(topics, queue, slop, inter_message_lower_bound_s=lower)
    # Each topic arrives with its own transport delay, so topics interleave out of stamp order.
    events = sorted((t + delays[i], i, k, t) for i, s in enumerate(stamps) for k, t in enumerate(s))
    sets: list[SyncedSet] = []
    for _, i, k, t in events:
        sets += sync.push(topics[i], t, (i, k))
        for waiting in sync.waiting().values():
            assert waiting <= queue
    sets += sync.finish()

    used: set[tuple[int, int]] = set()
    last_index = [-1] * n
    for s in sets:
        assert max(s.stamps) - min(s.stamps) <= slop
        for i, (msg, stamp) in enumerate(zip(s.messages, s.stamps, strict=True)):
            assert msg[0] == i and stamps[i][msg[1]] == stamp
            assert msg not in used
            used.add(msg)
            assert msg[1] > last_index[i]  # time order on every topic
            last_index[i] = msg[1]
    # Every message is either used once or counted as dropped.
    for i, t in enumerate(topics):
        assert sum(sync.dropped[t].values()) + len(sets) == len(stamps[i])
    assert all(v == 0 for v in sync.waiting().values())


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(min_value=2, max_value=3),
    count=st.integers(min_value=1, max_value=30),
    jitter=st.lists(st.floats(min_value=-0.02, max_value=0.02), min_size=90, max_size=90),
)
def test_jittered_aligned_streams_are_matched_by_index(
    n: int, count: int, jitter: list[float]
) -> None:
    """Messages 0.1 s apart with +-0.02 s jitter and slop 0.05: the obvious sets come out."""
    topics = [f"t{i}" for i in range(n)]
    sync = ApproximateTimeSync(topics, queue_size=10, slop_s=0.05)
    events = sorted(
        (k * 0.1 + jitter[(i * count + k) % 90], i, k) for i in range(n) for k in range(count)
    )
    sets = []
    for t, i, k in events:
        sets += sync.push(topics[i], t, k)
    sets += sync.finish()
    assert [s.messages for s in sets] == [tuple([k] * n) for k in range(count)]
