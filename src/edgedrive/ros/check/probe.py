"""The DDS side of the check: :class:`TopicProbe` listens to what the profile needs."""

from __future__ import annotations

import time
from typing import Any

from edgedrive import messages as m
from edgedrive.ros.check.needs import CAMERA_INFO, Needs
from edgedrive.ros.check.verdicts import TopicStats, short_type

#: The probe's graph has settled when no node came or went for GRAPH_SETTLE_S (s), and at
#: least GRAPH_MIN_S (s) after it started listening.
GRAPH_SETTLE_S = 1.0
GRAPH_MIN_S = 2.0


def endpoint_name(info: Any) -> str:
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"


def graph_node_names(node: Any) -> list[str]:
    """The full names of the nodes on the DDS graph as ``node`` sees it, one per node (a name
    twice when two nodes share it)."""
    return [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]


class TopicProbe:
    """Listens to the robot's topics: who publishes and takes each, and its messages.

    ``ctx``: a context from :func:`edgedrive.ros.context.ros_context`. ``use_sim_time``: the
    stamps are compared with ``/clock`` (the simulator's), else with this machine's clock.
    """

    def __init__(self, ctx: Any, needs: Needs, use_sim_time: bool = False) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        self.needs = needs
        self.node = rclpy.create_node(
            "edgedrive_check_robot",
            context=ctx,
            parameter_overrides=[Parameter("use_sim_time", value=bool(use_sim_time))],
        )
        self.sim_time = use_sim_time
        self.me = _endpoint_node_of(self.node)
        self.stats: dict[str, TopicStats] = {}
        self.subscribed: dict[str, str] = {}  # topic -> the type subscribed with
        self.watch = {e.topic: e for e in needs.expected}
        for e in needs.expected:
            self.stats[e.topic] = TopicStats(e.topic)
            if e.publishes and e.port.group == "image":
                self.stats[e.camera_info] = TopicStats(e.camera_info)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.node)

    def now(self) -> float:
        """The check's clock, s (``/clock`` under sim time: 0 until it first arrives)."""
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _graph(self) -> None:
        for topic, st in self.stats.items():
            from rclpy.qos import ReliabilityPolicy

            pubs = [
                i
                for i in self.node.get_publishers_info_by_topic(topic)
                if endpoint_name(i) != self.me
            ]
            st.publishers = [(endpoint_name(i), i.topic_type) for i in pubs]
            st.best_effort = [
                endpoint_name(i)
                for i in pubs
                if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
            ]
            st.subscribers = [
                (endpoint_name(i), i.topic_type)
                for i in self.node.get_subscriptions_info_by_topic(topic)
                if endpoint_name(i) != self.me
            ]
            if topic in self.subscribed:
                continue
            e = self.watch.get(topic)
            wanted = e.types if e is not None and e.publishes else (CAMERA_INFO,)
            if e is not None and not e.publishes:
                continue  # a command topic: only its listeners count
            types = [t for _, t in st.publishers if t in wanted]
            if types:
                self._subscribe(topic, types[0])

    def _subscribe(self, topic: str, type_name: str) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from edgedrive.ros.msgs import message_class

        # Best effort matches reliable and best-effort writers alike; a depth of 10 keeps a
        # burst while this process is busy, so the rate is not underestimated.
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT
        )
        self.subscribed[topic] = type_name
        try:
            cls = message_class(type_name)
        except ImportError as err:  # a robot's own type not built here (irobot_create_msgs)
            self.stats[topic].note = (
                f"; its messages are not read here: {short_type(type_name)} does not import "
                f"({err}); tools/build-msgs builds edgedrive's copy"
            )
            return
        self.node.create_subscription(cls, topic, lambda msg, t=topic: self._on(t, msg), qos)

    def _on(self, topic: str, msg: Any) -> None:
        now = self.now()
        st = self.stats[topic]
        if self.sim_time and now == 0.0:
            return  # no /clock yet: nothing to compare a stamp with
        st.arrivals.append(time.monotonic() if not self.sim_time else now)
        header = getattr(msg, "header", None)
        if header is not None and hasattr(header, "stamp"):
            stamp = m.stamp_of(header)
            if stamp > 0.0:
                st.offsets.append(stamp - now)
        if st.size is None and hasattr(msg, "width") and hasattr(msg, "encoding"):
            st.size, st.encoding = (int(msg.width), int(msg.height)), str(msg.encoding)
        if st.size is None and hasattr(msg, "format") and hasattr(msg, "data"):
            st.size = _jpeg_size(bytes(msg.data))
            st.encoding = str(msg.format)
        if st.info is None and hasattr(msg, "k") and hasattr(msg, "width"):
            k = list(msg.k)
            st.info = (float(msg.width), float(msg.height), k[0], k[4], k[2], k[5])

    def done(self, samples: int) -> bool:
        """Every topic seen enough: each expected one with a publisher (or listener) and,
        where a rate is wanted, ``samples`` messages; each camera_info with one."""
        for e in self.needs.expected:
            st = self.stats[e.topic]
            if not e.publishes:
                if not st.subscribers:
                    return False
                continue
            group = [g for g in self.needs.expected if e.group and g.group == e.group]
            if group and any(self.stats[g.topic].count >= samples for g in group):
                cams = [self.stats[g.camera_info] for g in group]
                if not any(c.info is not None for c in cams):
                    return False
                continue
            if st.publishers and not any(t in e.types for _, t in st.publishers):
                continue  # only publishers of another type: a mismatch, nothing to wait for
            if e.port.min_rate_hz is None:
                if not st.publishers:
                    return False
            elif st.count < samples:
                return False
        return True

    def listen(self, timeout_s: float, samples: int = 30) -> dict[str, TopicStats]:
        """Spin until :meth:`done` and the graph has settled, or ``timeout_s`` wall s; the
        stats by topic. Settled: no node came or went for :data:`GRAPH_SETTLE_S`, and at least
        :data:`GRAPH_MIN_S` since the start; the dry run's "already running" guard reads the
        nodes, and a loaded machine discovers a participant after its topics are measured."""
        t0 = time.monotonic()
        end = t0 + timeout_s
        next_graph = 0.0
        names, changed = self._graph_node_names(), t0
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= next_graph:
                self._graph()
                next_graph = now + 0.1
                if (seen := self._graph_node_names()) != names:
                    names, changed = seen, now
                settled = now - changed >= GRAPH_SETTLE_S and now - t0 >= GRAPH_MIN_S
                if settled and self.done(samples):
                    break
            self.ex.spin_once(timeout_sec=0.01)
        self._graph()
        self.nodes = self._graph_node_names()
        return self.stats

    def _graph_node_names(self) -> set[str]:
        return set(graph_node_names(self.node))

    def close(self) -> None:
        self.ex.shutdown()
        self.node.destroy_node()


def _endpoint_node_of(node: Any) -> str:
    return f"{node.get_namespace().rstrip('/')}/{node.get_name()}"


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    return (int(img.shape[1]), int(img.shape[0])) if img is not None else None
