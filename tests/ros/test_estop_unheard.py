"""UnheardEstops: a consumer waits for a held E-stop that may still be on its way (no ROS)."""

from __future__ import annotations

from edgedrive.ros.estop import UnheardEstops


class Fake:
    def __init__(self) -> None:
        self.t = 100.0
        self.pubs: dict[str, int] = {}
        self.warnings: list[str] = []

    def gate(self, topics: list[str], wait_s: float = 1.0) -> UnheardEstops:
        return UnheardEstops(
            topics, lambda t: self.pubs.get(t, 0), self.warnings.append, wait_s, lambda: self.t
        )


def test_every_unheard_topic_waits_from_the_first_input_then_an_absent_one_is_released():
    f = Fake()
    g = f.gate(["/estop", "/estop/web"])
    f.t = 500.0  # the window starts at the first input, not at construction
    assert g.waiting() == ["/estop", "/estop/web"]
    f.t += 0.99
    assert g.waiting() == ["/estop", "/estop/web"]
    g.heard("/estop/web")
    assert g.waiting() == ["/estop"]
    f.t += 0.02
    assert g.waiting() == []
    assert f.warnings == []  # nobody publishes /estop: nothing to say


def test_a_discovered_publisher_is_waited_for_from_when_it_was_seen():
    f = Fake()
    g = f.gate(["/estop"])
    assert g.waiting() == ["/estop"]
    f.t += 5.0
    assert g.waiting() == []  # released: no publisher
    f.pubs["/estop"] = 1  # a late publisher: its latched state may be a stop
    assert g.waiting() == ["/estop"]
    f.t += 0.5
    assert g.waiting() == ["/estop"]
    g.heard("/estop")
    assert g.waiting() == []


def test_a_publisher_that_never_delivers_is_given_up_with_one_warning():
    f = Fake()
    f.pubs["/estop"] = 1
    g = f.gate(["/estop"], wait_s=0.5)
    assert g.waiting() == ["/estop"]
    f.t += 0.6
    assert g.waiting() == [] and g.waiting() == []
    assert len(f.warnings) == 1 and "/estop" in f.warnings[0], f.warnings
    assert "transient local" in f.warnings[0]


def test_no_topics_and_a_zero_wait_never_hold():
    f = Fake()
    assert f.gate([]).waiting() == []
    f.pubs["/estop"] = 1
    assert f.gate(["/estop"], wait_s=0.0).waiting() == []
