"""Recorded data: rosbag2/MCAP bags, time synchronization, datasets and their importers.

Packages: ``bag`` (``BagRecorder``, ``read_bag``, ``bag_info``, ``recover``), ``dataset`` (the
edgedrive dataset format: ``DatasetWriter``, ``Dataset``), ``importers`` (xy, YOLO, Donkey and
pickle-index sources). Modules: ``bag_messages`` (ROS 2 message types, the custom
``edgedrive_msgs`` definitions and conversions to ``edgedrive.types``), ``sync``
(message_filters' ApproximateTime policy), ``record`` (the simulator into a bag), ``build``
(bags into a dataset), ``exporters``, ``inspect``.
"""
