"""Camera frames handed from node to node inside one process, with no DDS in between.

Nodes composed into one process (``edgedrive node camera+line_follower``,
:func:`~edgedrive.ros.runner.run_nodes`) share one ROS context. A camera node there
*offers* its ``image_raw`` topic (the resolved name, remaps and namespace applied) in the
context's :class:`FrameHandoff`; a consumer built after it that subscribes to the same
resolved topic takes the frames from it as :class:`~edgedrive.types.Image` objects instead
of over DDS: no serialization, no copy, no middleware thread, no executor wake-up. The camera
keeps publishing ``image_raw`` over DDS to anyone else who subscribes (a recorder, a viewer);
the consumer then listens to this camera alone, no other publisher of the topic.

Threading: the consumer's callback runs **on the camera's thread**, the frame still in the
caches its decode just filled; a consumer guards the state it shares with its executor's
callbacks (timers, teleop, E-stops, parameters) with a lock of its own. That suits the line
follower (1-2 ms a frame at 30 Hz) and the pilot (its network, 0.2-1 ms here); a consumer
slower than the camera's period would make the camera read late, so the sign detector only
checks the frame and puts it in its newest-wins slot for its own worker. An exception in the
callback is not the camera's: it closes that consumer and is raised again on the executor's
thread, so the runner's crash path stops every node (a crashed follower must not leave its
last command standing while frames keep coming). After :meth:`FrameHandoff.close` (returning
once a frame being handled is done) no frame reaches a consumer: nothing is answered after a
node's stop. Frames are handed over read-only (``data.flags.writeable`` False): one array is
shared by every consumer.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable
from typing import Any

from edgedrive.types import Image

_BY_CONTEXT: weakref.WeakKeyDictionary[Any, FrameHandoff] = weakref.WeakKeyDictionary()
_REGISTRY_LOCK = threading.Lock()


class FrameHandoff:
    """One process's in-process frame topics: resolved topic name -> its consumers."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._delivering = threading.Lock()  # held while a frame is being handled
        self._producers: dict[str, str] = {}  # topic -> the node offering it
        self._consumers: dict[str, list[LocalFrames]] = {}

    def offer(self, topic: str, node: str) -> None:
        """Node ``node`` publishes frames on ``topic`` through :meth:`publish`."""
        with self._lock:
            other = self._producers.get(topic)
            if other is not None and other != node:
                raise ValueError(
                    f"{topic}: already offered in this process by {other}; one camera per topic"
                )
            self._producers[topic] = node

    def producer(self, topic: str) -> str | None:
        """The node offering ``topic`` in this process, or None."""
        with self._lock:
            return self._producers.get(topic)

    def subscribe(self, topic: str, consumer: LocalFrames) -> None:
        """``consumer.deliver(image)`` is called on the producer's thread for every frame on
        ``topic``."""
        with self._lock:
            self._consumers.setdefault(topic, []).append(consumer)

    def close(self) -> None:
        """No frame reaches a consumer after this; returns once a frame being handled is
        done, so that a stop published next is the consumer's last word."""
        with self._delivering, self._lock:
            self._consumers.clear()

    def consumers(self, topic: str) -> int:
        with self._lock:
            return len(self._consumers.get(topic, ()))

    def publish(self, topic: str, img: Image) -> int:
        """Hand ``img`` to ``topic``'s consumers (read-only), on the caller's thread; how
        many took it."""
        with self._delivering:
            with self._lock:
                targets = list(self._consumers.get(topic, ()))
            if targets:
                img.data.flags.writeable = False
            for consumer in targets:
                consumer.deliver(img)
            return len(targets)


def handoff(ctx: Any) -> FrameHandoff:
    """The :class:`FrameHandoff` of ROS context ``ctx`` (made on first use)."""
    with _REGISTRY_LOCK:
        found = _BY_CONTEXT.get(ctx)
        if found is None:
            found = _BY_CONTEXT[ctx] = FrameHandoff()
        return found


class LocalFrames:
    """A consumer's end: ``on_frame(image)`` on the camera's thread; an exception from it
    raised again on the node's executor (module docstring)."""

    def __init__(self, node: Any, on_frame: Callable[[Image], None]) -> None:
        self.on_frame = on_frame
        self.error: BaseException | None = None
        self.guard = node.create_guard_condition(self._raise)

    def deliver(self, img: Image) -> None:
        """On the camera's thread."""
        if self.error is not None:
            return
        try:
            self.on_frame(img)
        except Exception as err:
            self.error = err
            self.guard.trigger()

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error
