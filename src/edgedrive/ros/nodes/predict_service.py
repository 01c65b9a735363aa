"""``predict_service``: the Donkey car's inference service, ``PredictCommand``, around PilotDriver.

Serves ``predict_command`` (edgedrive_msgs/srv/PredictCommand): the request's
``sensor_msgs/CompressedImage`` is decoded with OpenCV, the pilot (``model``, an ONNX file
with its preprocessing in the metadata) predicts once, and the response's
``edgedrive_msgs/Command2D`` carries ``x`` = throttle and ``y`` = steering (normalised [-1, 1],
y > 0 turns left) under the request image's header. A steering-only model's throttle comes
from ``throttle_policy`` (``constant`` or ``curvature``, as the ``pilot`` node's; a service
has no human, so no ``joystick``), never left unset as in the write-up.

An image that cannot be decoded (empty data included), or whose size the model refuses, and a
non-finite model output are answered with the zero command, logged, and counted by reason in
/diagnostics. An image whose header says it is more than
:data:`~edgedrive.ros.nodes.pilot.MAX_FRAME_SCALE` times the model's camera size on a side
(``too_large``) is answered so before decoding. Number parameters have bounded ranges; a value
outside, or NaN, refuses to start the node.
With ``timing_file``, the in-node time of every call (decode, inference, whole handler, ms)
and the garbage collector's pauses are written there as JSON on the way out (the latency
benchmark reads it).

Latency (docs/pilot_robot.md has the measurements): ``decode: reduced`` decodes a JPEG at 1/2,
1/4 or 1/8 of its size when that still gives at least the model's camera size (a 640x480
request for a 160x120 model: 1/4, no resize left to do), ``full`` decodes every pixel first.
``gc_freeze`` moves the objects that exist after start-up out of the collector's reach, so that
a full collection during a request scans only what requests allocate. ``cv_threads`` sets
OpenCV's worker threads (0: OpenCV's default).
"""

from __future__ import annotations

import gc
import json
import time
from pathlib import Path
from typing import Any

import cv2

from edgedrive import messages as m
from edgedrive.errors import UserError
from edgedrive.perception.jpeg import FrameTooLarge, jpeg_size, reduction_for
from edgedrive.ros.interfaces import import_msgs
from edgedrive.ros.nodes.pilot import PILOT_RANGES, load_pilot, max_frame_of, throttle_policy
from edgedrive.ros.runner import NodeAdapter, Range

SERVICE = "predict_command"
POLICIES = ("constant", "curvature")
DECODES = ("reduced", "full")


class PredictServiceNode(NodeAdapter):
    """See the module docstring. Parameters: ``defaults``."""

    name = "predict_service"
    defaults = {
        "model": "",  # a pilot ONNX file (`edgedrive export pilot`)
        "threads": 1,  # ONNX Runtime intra-op threads
        "throttle_policy": "constant",  # steering-only models: constant or curvature
        "throttle": 0.2,  # constant's value; curvature's throttle at steering 0
        "throttle_min": 0.1,  # curvature's throttle at full lock
        "timing_file": "",  # JSON of every call's in-node times, written on the way out
        "decode": "reduced",  # reduced: JPEG decoded at 1/2, 1/4, 1/8 size when still >= camera
        "gc_freeze": True,  # start-up objects out of the garbage collector's scans
        "cv_threads": 0,  # OpenCV worker threads (0: OpenCV's default)
    }
    ranges = {**PILOT_RANGES, "cv_threads": Range(0, 64)}

    def __init__(self, ctx: Any) -> None:
        super().__init__(ctx)
        p = self.params
        if not p["model"]:
            raise UserError("predict_service: parameter model is empty; give a pilot ONNX file")
        if p["throttle_policy"] not in POLICIES:
            raise UserError(
                f"predict_service: throttle_policy must be one of {', '.join(POLICIES)} (a "
                f"service has no human throttle), got {p['throttle_policy']!r}"
            )
        if p["decode"] not in DECODES:
            raise UserError(
                f"predict_service: decode must be one of {', '.join(DECODES)}, got {p['decode']!r}"
            )
        if int(p["cv_threads"]) > 0:
            import cv2

            cv2.setNumThreads(int(p["cv_threads"]))
        self.driver = load_pilot(self, str(p["model"]), int(p["threads"]))
        self.policy = None if self.driver.spec.has_throttle else throttle_policy(p)
        spec = self.driver.spec
        self.camera_size = (spec.camera_width, spec.camera_height)
        self.max_frame = max_frame_of(spec)
        self.reduce = p["decode"] == "reduced"
        srv = import_msgs().srv
        self.service = self.node.create_service(srv.PredictCommand, SERVICE, self._on_request)
        self.times: dict[str, list[float]] = {"decode_ms": [], "inference_ms": [], "handler_ms": []}
        self.gc_pauses: list[tuple[int, float]] = []  # (generation, ms), with timing_file only
        if p["gc_freeze"]:
            gc.collect()
            gc.freeze()
        if p["timing_file"]:  # after the freeze's own collection: only the requests' count
            gc.callbacks.append(self._on_gc)

    def _on_request(self, request: Any, response: Any) -> Any:
        t0 = time.perf_counter()
        self.telemetry.on_input()
        cmd = response.commands
        cmd.header = request.image.header
        cmd.x, cmd.y = 0.0, 0.0  # the zero command unless the pilot gives a valid one
        try:
            img = self._decode(request.image)
        except (ValueError, cv2.error) as err:
            reason = "too_large" if isinstance(err, FrameTooLarge) else "bad_image"
            return self._zero(response, reason, str(err))
        t1 = time.perf_counter()
        try:
            out = self.driver.predict(img)
        except (ValueError, cv2.error) as err:  # a frame size the model refuses (named in it)
            return self._zero(response, "bad_size", str(err))
        if not out.valid:
            return self._zero(response, "nonfinite_output", "the model's output is not finite")
        throttle = out.throttle
        if throttle is None:
            throttle = self.policy.throttle(out.steering, self.now(), None)
        cmd.x, cmd.y = float(throttle), float(out.steering)
        done = time.perf_counter()
        self.times["decode_ms"].append(1000.0 * (t1 - t0))
        self.times["inference_ms"].append(1000.0 * out.latency_s)
        self.times["handler_ms"].append(1000.0 * (done - t0))
        self.telemetry.on_processed(done - t0)
        return response

    def _decode(self, msg: Any) -> Any:
        """The request's image as an edgedrive Image: reduced (see the module docstring) when
        ``decode`` allows and the frame's size is a 2, 4 or 8 multiple of the camera's."""
        size = jpeg_size(msg.data) if self.reduce else None
        k = reduction_for(size, self.camera_size) if size else 1
        return m.image_from_jpeg_msg(msg, reduce=k, max_size=self.max_frame)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        elif hasattr(self, "_gc_t0"):
            self.gc_pauses.append(
                (info["generation"], 1000.0 * (time.perf_counter() - self._gc_t0))
            )

    def _zero(self, response: Any, reason: str, why: str) -> Any:
        """The zero command (already in ``response``), counted and logged."""
        self.telemetry.on_drop(reason)
        self.node.get_logger().warn(f"answered zero ({reason}): {why}", throttle_duration_sec=2)
        return response

    def on_stop(self) -> None:
        path = str(self.params["timing_file"])
        if path:
            snap = self.telemetry.snapshot()
            data = {**self.times, "received": snap["received"], "dropped": snap["dropped"],
                    "gc_pauses": self.gc_pauses}  # fmt: skip
            Path(path).write_text(json.dumps(data))
