"""Test-session settings.

pytest-xdist runs two workers on the two cores; a library that also starts one compute thread
per core (torch's OpenMP pool, OpenCV) would then oversubscribe them, and OpenMP's spin-waiting
makes that many times slower, not merely twice. One thread per worker keeps the suite's time
predictable. Set before torch or cv2 is imported by any test module.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("MKL_NUM_THREADS", "1")

try:
    import cv2

    cv2.setNumThreads(1)
except ImportError:  # pragma: no cover
    pass


def pytest_collection_modifyitems(config, items):
    """Skip the ROS tests, with the reason, where they may not or cannot run."""
    import pytest

    ros_items = [item for item in items if item.get_closest_marker("ros")]
    if not ros_items:
        return
    from ros_support import skip_reason

    reason = skip_reason()
    if reason:
        for item in ros_items:
            item.add_marker(pytest.mark.skip(reason=reason))
