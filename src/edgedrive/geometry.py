"""Planar geometry shared by the simulator and the robot: angle wrapping.

Angles are in rad, counter-clockwise (REP 103). Robot-side: the standard library only.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """``a`` (rad) wrapped to [-pi, pi): pi maps to -pi, -pi stays -pi.

    Computed as ``(a + pi) mod 2 pi - pi`` (Python's float modulo takes the sign of 2 pi), so
    an angle already in range may come back changed in its last bit or two.
    """
    return (a + math.pi) % TWO_PI - math.pi
