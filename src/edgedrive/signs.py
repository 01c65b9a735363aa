"""The road-sign classes, defined once, and the sign numbers the robot and the tools share.

Every part that names a sign (the detector's training labels, the YOLO dataset yaml, the simulator's
sign faces, the sign controller) reads :data:`SIGN_CLASSES`; a class's index is its position here.
The order is the TurtleBot 4 sign follower's YOLO ``names`` list and must not change, or trained models and labels on
disk would mean different signs.

A horizontal image flip turns a left turn into a right turn. The original trains with no flip
augmentation; an augmentation that flips must swap labels with :func:`mirror_index`
(or :func:`flip_permutation`), never keep them.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from numbers import Integral
from typing import Final

from edgedrive.errors import UserError

SIGN_CLASSES: Final[tuple[str, ...]] = (
    "bump",
    "left_turn",
    "left_Uturn",
    "right_turn",
    "right_Uturn",
    "speed_10",
    "speed_20",
    "speed_30",
    "stop",
    "straight",
)
NUM_SIGN_CLASSES: Final = len(SIGN_CLASSES)

# The smallest sign (px tall, in the turtlebot4_yolo camera's 300x150 image) whose class its pixels show: below it
# the speed digits blur together even in an ideal rendering (docs/img/sign_sizes.png). The
# datasets label signs from this height up; smaller ones are ignore regions.
MIN_SIGN_HEIGHT_PX: Final = 16.0

# The operating confidence: detections below it are not acted on. The detector's default
# threshold, the metrics' precision/recall/confusion operating point and the sign profiles'
# min_confidence all use this number.
CONTROLLER_CONFIDENCE: Final = 0.6

# Reasons (edgedrive.sim.sign_data's box rule) for an ignore region that is a sign in view
# whose class is not a label: too small, number unreadable, or cut, covered or oblique past
# the label rule. Only "hidden" (under 20 % visible) is missing. A detector's box stage may
# learn these as signs.
SIGN_IGNORE_REASONS: Final = (
    "tiny",
    "illegible",
    "ignore_truncated",
    "ignore_occluded",
    "ignore_oblique",
)

# Left/right partners under a horizontal flip; every other class is its own mirror image.
_MIRROR_PAIRS: Final = (("left_turn", "right_turn"), ("left_Uturn", "right_Uturn"))
MIRROR: Final[dict[str, str]] = {
    **{a: b for a, b in _MIRROR_PAIRS},
    **{b: a for a, b in _MIRROR_PAIRS},
}
DIRECTION_BEARING: Final[frozenset[str]] = frozenset(MIRROR)
# Faces whose mirror image is the same face: a flip needs no class swap. The others that are
# their own class under a flip (speed, stop) carry text, and a flipped image of one is no sign.
MIRROR_SYMMETRIC: Final[frozenset[str]] = frozenset({"bump", "straight"})
LEFT_SIGNS: Final[frozenset[str]] = frozenset(a for a, _ in _MIRROR_PAIRS)
RIGHT_SIGNS: Final[frozenset[str]] = frozenset(b for _, b in _MIRROR_PAIRS)


def sign_index(name: str) -> int:
    """Class index of a sign name; raises ValueError naming the allowed names."""
    try:
        return SIGN_CLASSES.index(name)
    except ValueError:
        raise UserError(
            f"unknown sign class {name!r}; expected one of {list(SIGN_CLASSES)}"
        ) from None


def sign_name(index: int) -> str:
    """Sign name of a class index; raises ValueError for an index outside 0..9."""
    if isinstance(index, bool) or not isinstance(index, Integral):
        raise ValueError(f"sign class index must be an integer, got {index!r}")
    if not 0 <= index < NUM_SIGN_CLASSES:
        raise ValueError(
            f"sign class index must be an int in 0..{NUM_SIGN_CLASSES - 1}, got {index!r}"
        )
    return SIGN_CLASSES[int(index)]


def _name(sign: str | int) -> str:
    if isinstance(sign, str):
        sign_index(sign)  # validates the name
        return sign
    return sign_name(sign)


def is_direction_bearing(sign: str | int) -> bool:
    """True for the signs whose meaning changes under a left/right flip (turns and U-turns)."""
    return _name(sign) in DIRECTION_BEARING


def mirror(sign: str) -> str:
    """The class a sign becomes in a horizontally flipped image (itself if not direction-bearing)."""
    sign_index(sign)  # validates the name
    return MIRROR.get(sign, sign)


def mirror_index(index: int) -> int:
    """:func:`mirror` on class indices."""
    return sign_index(mirror(sign_name(index)))


def flip_permutation() -> tuple[int, ...]:
    """``perm[i]`` is the class index that class ``i`` becomes under a horizontal flip."""
    return tuple(mirror_index(i) for i in range(NUM_SIGN_CLASSES))


def _name_key(name: str) -> str:
    # Case, surrounding space, inner spaces and dashes aside: "Left Turn", "left-turn" and
    # "left_turn" are one name.
    return re.sub(r"[\s\-]+", "_", str(name).strip()).lower()


def match_class_names(
    names: Sequence[str], classes: Sequence[str] = SIGN_CLASSES
) -> dict[int, int | None]:
    """Foreign class id (a position in ``names``) -> index of the class of the same name in
    ``classes`` (the sign classes by default), or None for a name that matches none.

    Names match ignoring case, surrounding space, and spaces or dashes against underscores
    (``"Left Turn"``, ``"left-turn"`` and ``"left_turn"`` are one name).
    """
    index = {_name_key(c): i for i, c in enumerate(classes)}
    return {i: index.get(_name_key(n)) for i, n in enumerate(names)}
