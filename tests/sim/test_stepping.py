"""The simulator bridge's step policy: lock-step waits for an answer or a timeout; real time paces."""

from __future__ import annotations

from edgedrive.sim.stepping import Stepper
from edgedrive.types import STOP, Twist

GO = Twist(0.2, 0.1)


def test_lockstep_waits_for_the_answer_to_the_last_frame():
    s = Stepper(dt=1 / 30, lockstep=True, reply_timeout_s=0.5)
    assert s.ready(0.0)  # nothing sent yet
    s.frame_sent(wall=10.0, stamp=1.0)
    assert not s.ready(10.2)
    s.command(GO)
    assert s.ready(10.2) and s.take() == GO and s.timeouts == 0


def test_lockstep_timeout_steps_with_stop_and_counts_it():
    s = Stepper(dt=1 / 30, lockstep=True, reply_timeout_s=0.5)
    s.frame_sent(wall=10.0, stamp=1.0)
    assert not s.ready(10.49)
    assert s.ready(10.5) and s.take() == STOP and s.timeouts == 1
    s.command(GO)  # an answer to an earlier frame does not count for the next one
    s.frame_sent(wall=11.0, stamp=1.033)
    assert not s.ready(11.1)


def test_real_time_paces_by_rate_and_stops_on_a_stale_command():
    s = Stepper(dt=0.1, lockstep=False, rate_factor=2.0, command_timeout_s=0.5)
    s.command(GO, stamp=0.0)
    s.frame_sent(wall=0.0, stamp=0.0)
    assert not s.ready(0.04) and s.ready(0.05)  # dt / rate_factor
    assert s.take() == GO
    s.frame_sent(wall=1.0, stamp=0.6)  # the command is 0.6 simulated s old
    assert s.take() == STOP and s.stale == 1


def test_a_command_sent_before_the_frame_is_not_its_answer():
    s = Stepper(dt=1 / 30, lockstep=True, reply_timeout_s=0.5)
    s.frame_sent(wall=10.0, stamp=1.0)
    s.command(STOP, sent=9.9)  # queued while the frame was rendered
    assert not s.ready(10.1)
    s.command(GO, sent=10.05)
    assert s.ready(10.1) and s.take() == GO
