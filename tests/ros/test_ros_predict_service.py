"""The predict_service node's decode settings, in this process: the reduced JPEG decode answers
as the full one does, for every format the node reads, and the start-up options are checked."""

from __future__ import annotations

import gc

import cv2
import pytest
from test_ros_pilot import _service_in_process

from pilot_models import line_pilot
from ros_pilot_support import line_frame

pytestmark = pytest.mark.ros


def _request(srv, img, fmt: str = "jpeg", ext: str = ".jpg"):
    req = srv.PredictCommand.Request()
    req.image.format = fmt
    req.image.data = cv2.imencode(ext, img)[1].tobytes()
    return req


def _answers(model, decode: str) -> tuple[list[tuple[float, float]], list, dict]:
    ctx_manager, cls, srv = _service_in_process(model, f"decode:={decode}", "gc_freeze:=false")
    grey = cv2.cvtColor(line_frame(640, 480), cv2.COLOR_BGR2GRAY)
    requests = [
        _request(srv, line_frame(640, 480, left=True)),
        _request(srv, line_frame(640, 480, left=False)),
        _request(srv, line_frame(1280, 960)),  # 1/8
        _request(srv, line_frame(320, 240)),  # 1/2
        _request(srv, line_frame(160, 120)),  # the camera's own size: as is
        _request(srv, line_frame(640, 480)[..., ::-1].copy(), "rgb8; jpeg compressed bgr8"),
        _request(srv, grey, "mono8; jpeg compressed mono8"),
        _request(srv, line_frame(640, 480), "png", ".png"),  # no DCT scaling: decoded in full
    ]
    with ctx_manager as ctx:
        node = cls(ctx)
        try:
            out = [node._on_request(r, srv.PredictCommand.Response()).commands for r in requests]
            sizes = [node._decode(r.image).data.shape for r in requests]
            dropped = dict(node.telemetry.dropped)
        finally:
            node.close()
    return [(c.x, c.y) for c in out], sizes, dropped


def test_the_reduced_decode_answers_as_the_full_one(tmp_path):
    model = line_pilot(tmp_path / "pilot.onnx", throttle=0.3)
    full, full_sizes, full_dropped = _answers(model, "full")
    reduced, sizes, dropped = _answers(model, "reduced")
    assert full_dropped == dropped == {}
    assert full_sizes[0] == (480, 640, 3) and full_sizes[2] == (960, 1280, 3)
    assert sizes[:5] == [(120, 160, 3)] * 5
    assert sizes[5] == (120, 160, 3) and sizes[6] == (120, 160)  # rgb8 and mono8 kept
    assert sizes[7] == (480, 640, 3)  # PNG
    assert full[0][1] > 0.1 and full[1][1] < -0.1  # it steers towards the line
    for (x_full, y_full), (x, y) in zip(full, reduced, strict=True):
        assert x == pytest.approx(x_full) and y == pytest.approx(y_full, abs=0.01)


def test_the_decode_setting_is_checked_and_gc_freeze_freezes(tmp_path):
    from edgedrive.errors import UserError

    model = line_pilot(tmp_path / "pilot.onnx")
    ctx_manager, cls, _ = _service_in_process(model, "decode:=fast")
    with ctx_manager as ctx, pytest.raises(UserError, match="decode must be one of reduced, full"):
        cls(ctx)
    ctx_manager, cls, _ = _service_in_process(model)
    try:
        with ctx_manager as ctx:
            gc.unfreeze()
            node = cls(ctx)
            node.close()
            assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()  # this test process's objects back under the collector
