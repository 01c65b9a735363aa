"""The live-topic source over DDS (loopback only): grab the current frame, label it, save it;
a topic gone quiet is not grabbed."""

from __future__ import annotations

import time

import pytest

from ros_support import domain_id, start_python, stop_node

pytest.importorskip("starlette", reason="the web extra (starlette, uvicorn) is not installed")
pytestmark = [pytest.mark.ros, pytest.mark.filterwarnings("ignore::DeprecationWarning")]

PUBLISHER = """
import time, numpy as np
from edgedrive.ros.context import ros_context
with ros_context() as ctx:
    import rclpy
    from sensor_msgs.msg import Image
    node = rclpy.create_node("camera", context=ctx)
    pub = node.create_publisher(Image, "/image_raw", 10)
    img = np.zeros((544, 960, 3), np.uint8)
    img[:, 400:420] = 255
    msg = Image(height=544, width=960, encoding="bgr8", step=960 * 3, data=img.tobytes())
    print("up", flush=True)
    while True:
        pub.publish(msg)
        time.sleep(0.1)
"""


def test_grab_label_and_save_a_live_frame(tmp_path):
    from starlette.testclient import TestClient

    from edgedrive.data.dataset import Dataset
    from edgedrive.label import ros_source
    from edgedrive.label.server import LabelApp, build_app
    from edgedrive.label.store import LabelStore

    cam = start_python(PUBLISHER)
    src = None
    try:
        src = ros_source.RosTopicSource("/image_raw", domain_id=domain_id(), session="live1")
        t0 = time.monotonic()
        while src.received == 0 and time.monotonic() - t0 < 20:
            time.sleep(0.05)
        assert src.received > 0, "no frame arrived over DDS"
        store = LabelStore(tmp_path / "ds", "line", split_overrides={"live1": "train"})
        c = TestClient(build_app(LabelApp(src, store, "point", grab=src.grab), ["testserver"]))
        assert c.get("/api/session").json()["live"] is True
        r = c.post("/api/grab", json={})
        assert r.status_code == 200 and r.json()["i"] == 0
        info = c.get("/api/item/0").json()
        assert (info["width"], info["height"], info["crop_top"]) == (960, 544, 160)
        body = {"i": 0, "rev": 0, "status": "labelled", "label": {"x": 410.0, "y": 112.0}}
        assert c.post("/api/save", json=body).status_code == 200
        ds = Dataset.open(tmp_path / "ds")
        img = ds.load_image(ds[0])
        assert img.shape == (224, 960, 3) and img[112, 410].mean() > 200  # the white line
        assert ds[0].provenance["topic"] == "/image_raw"

        stop_node(cam)
        time.sleep(ros_source.STALE_S + 0.3)
        stale = c.post("/api/grab", json={})
        assert stale.status_code == 400 and "no frame from the topic" in stale.json()["error"]
    finally:
        if cam.poll() is None:
            stop_node(cam)
        if src is not None:
            src.close()
