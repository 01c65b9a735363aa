"""ROS message_filters' ApproximateTime policy, without ROS.

The policy matches one message per topic into sets whose stamps lie within ``slop_s`` of each
other. It follows message_filters' algorithm (the ``ApproximateTime`` policy of ROS 1 and
ROS 2, age penalty 0): per topic a queue of waiting messages and a list of messages already
passed over for the current candidate; the latest message of a candidate is its *pivot*; a
candidate is published once no later message can form a smaller set with that pivot: when the
pivot's own topic is passed over, or when any later set would have to end later than the
candidate ends plus its span (empty queues are bounded below by the pivot's time and, if
given, by each topic's minimum message period). At the end of a stream (:meth:`finish`) the
open candidate is published, since no message can improve it any more.

Consequences the tests check:

* every set spans at most ``slop_s`` (latest stamp minus earliest);
* each message is used at most once, and sets come out in increasing time on every topic;
* each topic holds at most ``queue_size`` messages; when a topic overflows, its oldest
  message is dropped, so a stream that stops never stalls the others forever;
* every message pushed is accounted for: used in a set, dropped (counted, per topic and
  reason), or still waiting.

Stamps are in s. Messages must arrive in stamp order per topic (as on a ROS topic); a message
older than its topic's last one is dropped and counted as ``out_of_order``, as message_filters
would otherwise leave its queue unsorted.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Final

from edgedrive.errors import UserError

__all__ = ["ApproximateTimeSync", "DropReason", "SyncedSet", "sync_messages"]


class DropReason:
    """Why a message left the synchronizer without being part of a set."""

    OVERFLOW: Final = "overflow"  # its topic's queue was full
    UNMATCHED: Final = "unmatched"  # no set within slop could contain it
    SUPERSEDED: Final = "superseded"  # a better set for the same pivot used a later message
    OUT_OF_ORDER: Final = "out_of_order"  # older than its topic's previous message
    END: Final = "end_of_stream"  # still waiting when the stream ended (finish())


@dataclass(frozen=True, slots=True)
class SyncedSet:
    """One matched set: the stamps (s) and messages in the synchronizer's topic order."""

    topics: tuple[str, ...]
    stamps: tuple[float, ...]
    messages: tuple[Any, ...]

    @property
    def stamp(self) -> float:
        """The set's time: its latest stamp (the pivot), s."""
        return max(self.stamps)

    @property
    def span(self) -> float:
        """Latest minus earliest stamp, s (<= slop)."""
        return max(self.stamps) - min(self.stamps)

    def __getitem__(self, topic: str) -> Any:
        return self.messages[self.topics.index(topic)]


@dataclass(slots=True)
class _Msg:
    stamp: float
    msg: Any


class ApproximateTimeSync:
    """Match messages of several topics by approximate stamp (message_filters semantics).

    ``queue_size`` bounds each topic's waiting messages; ``slop_s`` (s) is the largest span of
    a set ("max interval"). ``inter_message_lower_bound_s`` optionally gives, per topic, the
    least time between two of its messages (s); it lets a set be proved optimal earlier, as in
    message_filters. Use :meth:`push` on a live stream; it returns the sets completed by that
    message and calls ``callback`` with each.
    """

    def __init__(
        self,
        topics: Sequence[str],
        queue_size: int = 10,
        slop_s: float = 0.2,
        *,
        inter_message_lower_bound_s: Sequence[float] | None = None,
        callback: Callable[[SyncedSet], None] | None = None,
    ) -> None:
        if len(topics) < 2:
            raise ValueError(f"ApproximateTimeSync needs at least 2 topics, got {list(topics)}")
        if len(set(topics)) != len(topics):
            raise ValueError(f"ApproximateTimeSync topics must be distinct, got {list(topics)}")
        if queue_size < 1:
            raise ValueError(f"queue_size must be >= 1, got {queue_size}")
        if not (math.isfinite(slop_s) and slop_s >= 0):
            raise ValueError(f"slop_s must be a finite number >= 0 s, got {slop_s}")
        n = len(topics)
        bounds = (
            [0.0] * n if inter_message_lower_bound_s is None else list(inter_message_lower_bound_s)
        )
        if len(bounds) != n or any(not (math.isfinite(b) and b >= 0) for b in bounds):
            raise ValueError(
                f"inter_message_lower_bound_s must be {n} finite values >= 0 s, got {bounds}"
            )
        self.topics: tuple[str, ...] = tuple(topics)
        self.queue_size = queue_size
        self.slop_s = float(slop_s)
        self.callback = callback
        self._index = {t: i for i, t in enumerate(self.topics)}
        self._bounds = bounds
        self._deque: list[deque[_Msg]] = [deque() for _ in range(n)]
        self._past: list[list[_Msg]] = [[] for _ in range(n)]
        self._last: list[float] = [-math.inf] * n
        self._non_empty = 0
        self._candidate: list[_Msg] | None = None
        self._cand_start = 0.0
        self._cand_end = 0.0
        self._pivot: int | None = None
        self._pivot_time = 0.0
        self._out: list[SyncedSet] = []
        self.received: Counter[str] = Counter()
        self.matched = 0
        self.dropped: dict[str, Counter[str]] = {t: Counter() for t in self.topics}

    # --- public ----------------------------------------------------------------------------

    def push(self, topic: str, stamp_s: float, msg: Any = None) -> list[SyncedSet]:
        """Add one message; return the sets it completed (oldest first)."""
        i = self._index.get(topic)
        if i is None:
            raise KeyError(f"topic {topic!r} is not synchronized (topics: {list(self.topics)})")
        if not math.isfinite(stamp_s):
            raise UserError(f"{topic}: stamp must be finite, got {stamp_s!r}")
        self.received[topic] += 1
        if stamp_s < self._last[i]:
            self.dropped[topic][DropReason.OUT_OF_ORDER] += 1
            return []
        self._last[i] = stamp_s
        dq = self._deque[i]
        dq.append(_Msg(float(stamp_s), msg))
        if len(dq) == 1:
            self._non_empty += 1
            if self._non_empty == len(self.topics):
                self._process()
        if len(dq) + len(self._past[i]) > self.queue_size:
            # Cancel the candidate search, put every passed-over message back, drop the
            # oldest of the overflowing topic, and search again.
            self._restore_past()
            dq.popleft()
            self.dropped[topic][DropReason.OVERFLOW] += 1
            self._recount()
            if self._pivot is not None:
                self._candidate = None
                self._pivot = None
                self._process()
        out, self._out = self._out, []
        return out

    def finish(self) -> list[SyncedSet]:
        """End of stream: publish what is still provably best, drop (and count) the rest."""
        while self._pivot is not None:
            # No more messages can come, so the current candidate cannot be improved.
            self._publish()
            self._process()
        for t, dq in zip(self.topics, self._deque, strict=True):
            self.dropped[t][DropReason.END] += len(dq)
            dq.clear()
        for t, past in zip(self.topics, self._past, strict=True):
            self.dropped[t][DropReason.END] += len(past)
            past.clear()
        self._non_empty = 0
        out, self._out = self._out, []
        return out

    def waiting(self) -> dict[str, int]:
        """Messages held per topic (queue plus passed-over)."""
        return {t: len(self._deque[i]) + len(self._past[i]) for i, t in enumerate(self.topics)}

    def dropped_total(self) -> int:
        return sum(sum(c.values()) for c in self.dropped.values())

    def stats(self) -> dict[str, Any]:
        """Received, matched sets, dropped per topic and reason, waiting."""
        return {
            "received": dict(self.received),
            "sets": self.matched,
            "dropped": {t: dict(c) for t, c in self.dropped.items()},
            "dropped_total": self.dropped_total(),
            "waiting": self.waiting(),
        }

    # --- the policy ------------------------------------------------------------------------

    def _recount(self) -> None:
        self._non_empty = sum(1 for dq in self._deque if dq)

    def _restore_past(self) -> None:
        for dq, past in zip(self._deque, self._past, strict=True):
            dq.extendleft(reversed(past))
            past.clear()

    def _move_front_to_past(self, i: int) -> None:
        self._past[i].append(self._deque[i].popleft())
        if not self._deque[i]:
            self._non_empty -= 1

    def _delete_front(self, i: int, reason: str) -> None:
        self._deque[i].popleft()
        self.dropped[self.topics[i]][reason] += 1
        if not self._deque[i]:
            self._non_empty -= 1

    def _bounds_of_fronts(self) -> tuple[int, float, int, float]:
        """(start index, start time, end index, end time) over the queue fronts.

        Ties: the earliest front is the first topic with it, the latest the last one, as in
        message_filters.
        """
        s_i, e_i = 0, 0
        s_t = e_t = self._deque[0][0].stamp
        for i in range(1, len(self.topics)):
            t = self._deque[i][0].stamp
            if t < s_t:
                s_i, s_t = i, t
            if t >= e_t:
                e_i, e_t = i, t
        return s_i, s_t, e_i, e_t

    def _virtual_time(self, i: int) -> float:
        dq = self._deque[i]
        if dq:
            return dq[0].stamp
        # An empty queue's next message cannot come before its last one plus the bound, nor
        # (being new) before the pivot.
        return max(self._past[i][-1].stamp + self._bounds[i], self._pivot_time)

    def _virtual_bounds(self) -> tuple[int, float, int, float]:
        times = [self._virtual_time(i) for i in range(len(self.topics))]
        s_i, e_i = 0, 0
        for i in range(1, len(times)):
            if times[i] < times[s_i]:
                s_i = i
            if times[i] >= times[e_i]:
                e_i = i
        return s_i, times[s_i], e_i, times[e_i]

    def _make_candidate(self, start: float, end: float) -> None:
        self._candidate = [dq[0] for dq in self._deque]
        self._cand_start, self._cand_end = start, end
        # Messages passed over before this better candidate can never be used any more.
        for t, past in zip(self.topics, self._past, strict=True):
            self.dropped[t][DropReason.SUPERSEDED] += len(past)
            past.clear()

    def _publish(self) -> None:
        assert self._candidate is not None
        cand = self._candidate
        out = SyncedSet(self.topics, tuple(m.stamp for m in cand), tuple(m.msg for m in cand))
        self._candidate = None
        self._pivot = None
        # Passed-over messages go back; the candidate's own messages are now at the fronts.
        self._restore_past()
        for dq, m in zip(self._deque, cand, strict=True):
            assert dq[0] is m
            dq.popleft()
        self._recount()
        self.matched += 1
        self._out.append(out)
        if self.callback is not None:
            self.callback(out)

    def _process(self) -> None:
        n = len(self.topics)
        while self._non_empty == n:
            s_i, s_t, e_i, e_t = self._bounds_of_fronts()
            if self._pivot is None:
                if e_t - s_t > self.slop_s:
                    # The earliest front cannot be in any set within slop: discard it.
                    self._delete_front(s_i, DropReason.UNMATCHED)
                    continue
                self._make_candidate(s_t, e_t)
                self._pivot, self._pivot_time = e_i, e_t
                self._move_front_to_past(s_i)
            else:
                if (e_t - self._cand_end) < (s_t - self._cand_start):
                    self._make_candidate(s_t, e_t)
                self._move_front_to_past(s_i)
            if s_i == self._pivot:
                # Every candidate for this pivot has been tried.
                self._publish()
            elif (e_t - self._cand_end) >= (self._pivot_time - self._cand_start):
                # Any later set would end after this one ends plus its span: this one is best.
                self._publish()
            elif self._non_empty < n:
                self._virtual_search()

    def _virtual_search(self) -> None:
        """Try to prove the candidate optimal using time lower bounds for empty queues."""
        moves = [0] * len(self.topics)
        while True:
            s_i, s_t, e_i, e_t = self._virtual_bounds()
            if (e_t - self._cand_end) >= (self._pivot_time - self._cand_start):
                self._publish()
                return
            if (e_t - self._cand_end) < (s_t - self._cand_start):
                # A better candidate may still come: undo the virtual moves and wait.
                for i, k in enumerate(moves):
                    for _ in range(k):
                        self._deque[i].appendleft(self._past[i].pop())
                self._recount()
                return
            moves[s_i] += 1
            self._move_front_to_past(s_i)


def sync_messages(
    messages: Iterable[tuple[str, float, Any]],
    topics: Sequence[str],
    queue_size: int = 10,
    slop_s: float = 0.2,
    *,
    stamp: str = "header",
    sync: ApproximateTimeSync | None = None,
) -> Iterator[SyncedSet]:
    """Run the policy over ``(topic, stamp_s, msg)`` tuples, e.g. :func:`edgedrive.data.bag.read_bag`.

    ``stamp="header"`` matches on the message's own ``stamp`` attribute (the header stamp of
    edgedrive types; ROS synchronizes on header stamps) and falls back to the log time for
    messages without one (Twist, CarCommand); ``stamp="log"`` always uses the log time. Other
    topics are skipped. Pass ``sync`` to read its :meth:`~ApproximateTimeSync.stats` after.
    """
    if stamp not in ("header", "log"):
        raise ValueError(f"stamp must be 'header' or 'log', got {stamp!r}")
    s = sync or ApproximateTimeSync(topics, queue_size, slop_s)
    wanted = set(s.topics)
    for topic, log_s, msg in messages:
        if topic not in wanted:
            continue
        t = log_s
        if stamp == "header":
            own = msg.get("stamp") if isinstance(msg, dict) else getattr(msg, "stamp", None)
            if isinstance(own, int | float):
                t = float(own)
        yield from s.push(topic, t, msg)
    yield from s.finish()
