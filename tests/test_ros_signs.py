"""The sign detector node over DDS: frames in, edgedrive_msgs/SignDetections out, bad frames counted."""

from __future__ import annotations

import numpy as np
import pytest

from edgedrive.signs import SIGN_CLASSES
from ros_support import start_node, stop_node, with_harness
from ultralytics_models import yolo_model, yolo_rows

pytestmark = pytest.mark.ros


def test_detections_of_each_frame_come_out_with_its_header(tmp_path):
    stop = SIGN_CLASSES.index("stop")
    raw = yolo_rows([[100, 120, 160, 180]], [stop], [0.9], len(SIGN_CLASSES), "v8")
    model = yolo_model(tmp_path / "best.onnx", raw, dict(enumerate(SIGN_CLASSES)))
    proc = start_node("sign_detector", f"model:={model}")
    got: list = []

    def run(h) -> None:
        from edgedrive.ros.interfaces import import_msgs
        from edgedrive.ros.qos import command_qos

        msgs = import_msgs().msg
        h.node.create_subscription(msgs.SignDetections, "detections", got.append, command_qos())
        frame = np.full((150, 300, 3), 128, np.uint8)
        h.spin(5.0, lambda: h.send_frame(frame))
        n_good = len(got)
        h.spin(0.5, lambda: h.send_raw_frame("bgr8", 150, 300, 900, bytes(100)))
        assert len(got) == n_good  # a frame that cannot be read gets no message

    try:
        with_harness(run)
    finally:
        code, out = stop_node(proc)
    assert code == 0, out
    assert got, f"no detections message: {out}"
    d = got[-1].detections
    assert [x.class_name for x in d] == ["stop"] and d[0].class_id == stop
    assert d[0].score == pytest.approx(0.9, abs=1e-6)
    # Boxes in px of the 300x150 frame: the model's 320x320 letterbox undone.
    assert 0 <= d[0].x_min < d[0].x_max <= 300 and 0 <= d[0].y_min < d[0].y_max <= 150
    assert got[-1].header.stamp.sec > 0  # the frame's own header
    assert "frame dropped (bad_image)" in out
