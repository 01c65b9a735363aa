"""Recorded data: rosbag2/MCAP bags (record, read, recover), time synchronization, datasets.

Modules: ``bag`` (``BagRecorder``, ``read_bag``, ``recover_bag``), ``bag_messages`` (ROS 2
message types, the custom ``edgedrive_msgs`` definitions and conversions to
``edgedrive.types``), ``sync`` (message_filters' ApproximateTime policy).
"""
