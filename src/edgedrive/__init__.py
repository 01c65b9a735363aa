"""edgedrive: camera frames to autonomous driving for small wheeled robots."""

__version__ = "0.1.0"
