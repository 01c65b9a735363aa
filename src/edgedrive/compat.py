"""Stand-ins for the Python 3.11 features edgedrive uses, so the robot side runs on 3.10.

The robot's system ROS 2 fixes its Python: Humble (Ubuntu 22.04, TROS on the RDK X3, JetPack 6)
has 3.10. ``tests/test_py310.py`` checks the robot-side modules against 3.10 statically; import
the names below from here instead of their 3.11 homes.
"""

from __future__ import annotations

from datetime import timezone
from enum import Enum
from typing import Any

#: ``datetime.UTC`` (3.11+) is this same object.
UTC = timezone.utc


class StrEnum(str, Enum):
    """``enum.StrEnum`` (3.11+): members are str, and ``str()``/``format()`` give the value.

    Defined the same way on every Python, so what the suite tests on 3.11 is what a 3.10
    robot runs.
    """

    # The str methods, not Enum's (which print "Class.MEMBER"), as 3.11's StrEnum does.
    __str__ = str.__str__
    __format__ = str.__format__

    @staticmethod
    def _generate_next_value_(name: str, start: int, count: int, last_values: list[Any]) -> str:
        """``auto()`` gives the member's name in lower case, as ``enum.StrEnum`` does."""
        return name.lower()
