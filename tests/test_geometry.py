"""wrap_angle: one convention, [-pi, pi), at and around its boundaries."""

from __future__ import annotations

import math

import pytest

from edgedrive.geometry import wrap_angle


@pytest.mark.parametrize(
    ("a", "want"),
    [
        (0.0, 0.0),
        (math.pi, -math.pi),  # the upper end is open
        (-math.pi, -math.pi),  # the lower end is closed
        (3 * math.pi, -math.pi),
        (-3 * math.pi, -math.pi),
        (2 * math.pi, 0.0),
        (math.pi / 2, math.pi / 2),
        (-math.pi / 2, -math.pi / 2),
        (5 * math.pi / 2, math.pi / 2),
    ],
)
def test_wrap_angle_at_the_boundaries(a, want):
    assert wrap_angle(a) == pytest.approx(want, abs=1e-12)


def test_wrap_angle_range_and_period():
    for k in range(-400, 401):
        a = k * 0.0791
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    # Within an ulp of pi the sum a + pi rounds to 2 pi: the result is -pi, the same angle.
    assert wrap_angle(math.nextafter(math.pi, 0.0)) == -math.pi
    assert wrap_angle(math.nextafter(-math.pi, 0.0)) == pytest.approx(-math.pi)
    assert wrap_angle(0.1) == pytest.approx(0.1, abs=1e-15)
