"""The pipelines' step timer: seconds by name in finishing order, the step line printed first."""

from __future__ import annotations

import pytest

from edgedrive.pipelines.steps import StepTimer


def test_steps_are_timed_by_name_and_print_their_line(capsys):
    timer = StepTimer()
    with timer.step("a_s", "[1/2] first"):
        print("inside")
    with timer.step("b_s"):
        pass
    total = timer.total()
    assert list(timer.seconds) == ["a_s", "b_s", "total_s"]
    assert all(v >= 0 for v in timer.seconds.values())
    assert total == timer.seconds["total_s"] >= timer.seconds["a_s"] + timer.seconds["b_s"]
    assert capsys.readouterr().out == "[1/2] first\ninside\n"


def test_a_step_that_raises_is_not_recorded():
    timer = StepTimer()
    with pytest.raises(RuntimeError), timer.step("bad_s"):
        raise RuntimeError("boom")
    assert timer.seconds == {}
