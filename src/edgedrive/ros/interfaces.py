"""edgedrive's own ROS 2 interfaces, the ``edgedrive_msgs`` package, imported on demand.

``edgedrive_msgs`` is built from ``ros_interfaces/edgedrive_msgs`` by ``tools/build-msgs`` (which
``make`` runs) into the venv; it is not a Python distribution that pip installs. See
docs/ros.md, "The edgedrive_msgs interfaces", for the types and their fields.
"""

from __future__ import annotations

from types import ModuleType

from edgedrive.ros.context import RosUnavailableError, import_rclpy

PACKAGE = "edgedrive_msgs"
BUILD_HINT = (
    "run tools/build-msgs (or make, which runs it) to build ros_interfaces/edgedrive_msgs "
    "into this venv"
)


class InterfacesUnavailableError(RosUnavailableError):
    """``edgedrive_msgs`` is not built here, or does not load; the message says how to build it."""


def import_msgs() -> ModuleType:
    """The ``edgedrive_msgs`` package with its ``msg``, ``srv`` and ``action`` modules loaded.

    Raises RosUnavailableError when rclpy is missing, and InterfacesUnavailableError when
    ``edgedrive_msgs`` is not built or its type support libraries do not load.
    """
    import_rclpy()
    try:
        import edgedrive_msgs
        import edgedrive_msgs.action
        import edgedrive_msgs.msg
        import edgedrive_msgs.srv
    except ImportError as err:
        raise InterfacesUnavailableError(
            f"the ROS 2 interfaces {PACKAGE} are not available ({err}); {BUILD_HINT}"
        ) from None
    # rclpy loads a package's type support libraries on first use; serializing one message
    # loads them now, so a stale or partial build fails here with the remedy rather than later
    # inside a publisher.
    from rclpy.serialization import serialize_message

    try:
        serialize_message(edgedrive_msgs.msg.CarCommand())
    except Exception as err:  # rclpy raises ImportError, RuntimeError or its own errors
        raise InterfacesUnavailableError(
            f"{PACKAGE} is installed but its type support does not load ({err}); "
            "rebuild it with tools/build-msgs --force"
        ) from None
    return edgedrive_msgs
