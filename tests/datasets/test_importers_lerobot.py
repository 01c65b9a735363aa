"""LeRobot v3 import and export (issue 30, section 5): Parquet through pyarrow, MP4 through
OpenCV; the export read back by edgedrive's importer and, where its venv exists, by LeRobot's
own loader (locally, nothing from a hub)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from edgedrive.data.dataset import Dataset, DatasetWriter
from edgedrive.data.exporters import export_lerobot
from edgedrive.data.importers import import_dataset

pa = pytest.importorskip(
    "pyarrow", reason="pyarrow is not installed (LeRobot's Parquet tables need it)"
)
import pyarrow.parquet as pq  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
LEROBOT_PY = Path(os.environ.get("EDGEDRIVE_LEROBOT_PYTHON", ROOT / ".venv-lerobot/bin/python"))


def frame(i: int) -> np.ndarray:
    """A 64x48 frame that tells its number apart from its neighbours' (a bar at x = 4 * i)."""
    img = np.full((48, 64, 3), 40, np.uint8)
    x = (4 * i) % 60
    img[:, x : x + 4] = 220
    return img


def drive_dataset(root: Path, sessions: dict[str, int], fps: float = 20.0) -> dict:
    rng = np.random.default_rng(1)
    truth = {}
    with DatasetWriter(root, "drive", val_fraction=0.0) as w:
        k = 0
        for sess, n in sessions.items():
            for i in range(n):
                label = {
                    "steering": float(rng.uniform(-1, 1)),
                    "throttle": float(rng.uniform(0, 1)),
                }
                w.add(frame(k), label, sess, {"stamp": 100.0 + i / fps})
                truth[k] = (sess, i, label)
                k += 1
        w.add(np.zeros((48, 64, 3), np.uint8), {"linear_x": 0.1, "angular_z": 0.0}, "twist")
    return truth


def test_lerobot_export_round_trips_through_the_importer(tmp_path: Path) -> None:
    truth = drive_dataset(tmp_path / "ds", {"lap1": 30, "lap2": 12})
    rep = export_lerobot(tmp_path / "ds", tmp_path / "lr")
    assert rep.exported == 42 and [p.reason for p in rep.problems] == ["no_steering"]
    lr = tmp_path / "lr"
    info = json.loads((lr / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 20.0
    assert info["total_episodes"] == 2 and info["total_frames"] == 42
    assert info["features"]["action"]["names"] == ["steering", "throttle"]
    eps = pq.read_table(lr / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert eps["length"] == [30, 12]
    assert eps["dataset_from_index"] == [0, 30] and eps["dataset_to_index"] == [30, 42]
    key = "observation.images.front"
    assert eps[f"videos/{key}/from_timestamp"] == pytest.approx([0.0, 1.5])
    tasks = pq.read_table(lr / "meta/tasks.parquet")
    assert tasks.to_pydict() == {"task_index": [0], "task": ["drive"]}
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]

    back = import_dataset("lerobot", [lr], tmp_path / "back", val_fraction=0.0)
    assert back.imported == 42 and back.num_skipped == 0
    ds = Dataset.open(tmp_path / "back")
    for s in ds:
        sess, i, label = truth[s.provenance["index"]]
        assert s.provenance["frame_index"] == i
        assert s.session == f"episode_{0 if sess == 'lap1' else 1:06d}"
        assert s.label["steering"] == pytest.approx(label["steering"], abs=1e-6)  # float32
        assert s.label["throttle"] == pytest.approx(label["throttle"], abs=1e-6)
        # The right frame of the video (lossy MPEG-4): its bar where this frame had it.
        img = ds.load_image(s).astype(int)
        want = frame(s.provenance["index"]).astype(int)
        assert np.abs(img - want).mean() < 6, s.id
        bar = int(np.argmax(img[24, :, 1]))
        assert -1 <= bar - (4 * s.provenance["index"]) % 60 <= 3  # a neighbour's is 4 px off


def test_lerobot_import_of_a_mobile_base_takes_x_and_theta_velocity(tmp_path: Path) -> None:
    drive_dataset(tmp_path / "ds", {"run": 10})
    lr = tmp_path / "lr"
    export_lerobot(tmp_path / "ds", lr)
    # Make it a LeKiwi-like recording: an arm joint, x.vel (m/s), y.vel, theta.vel (deg/s).
    info = json.loads((lr / "meta/info.json").read_text())
    names = ["arm_shoulder_pan.pos", "x.vel", "y.vel", "theta.vel"]
    info["features"]["action"] = {"dtype": "float32", "shape": [4], "names": names}
    (lr / "meta/info.json").write_text(json.dumps(info))
    path = lr / "data/chunk-000/file-000.parquet"
    t = pq.read_table(path).to_pydict()
    t["action"] = [[5.0, 0.2, 0.0, 90.0]] * len(t["action"])
    pq.write_table(pa.table(t), path)
    rep = import_dataset("lerobot", [lr], tmp_path / "back", val_fraction=0.0)
    assert rep.imported == 10 and rep.quirks["action_ignored"] == 2
    s = Dataset.open(tmp_path / "back").samples[0]
    assert s.label == pytest.approx({"linear_x": 0.2, "angular_z": np.pi / 2})


def test_lerobot_sources_that_cannot_be_read_are_one_clear_error(tmp_path: Path) -> None:
    drive_dataset(tmp_path / "ds", {"run": 3})
    lr = tmp_path / "lr"
    export_lerobot(tmp_path / "ds", lr)
    info = json.loads((lr / "meta/info.json").read_text())
    (lr / "meta/info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(ValueError, match=r"codebase_version: expected v3.x, got 'v2.1'"):
        import_dataset("lerobot", [lr], tmp_path / "o1")
    info["features"]["action"]["names"] = ["a", "b"]
    (lr / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(ValueError, match=r"action.names \['a', 'b'\]: expected 'steering'"):
        import_dataset("lerobot", [lr], tmp_path / "o2")
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_cli_exports_and_imports_lerobot(tmp_path: Path, capsys) -> None:
    from edgedrive.cli import main

    drive_dataset(tmp_path / "ds", {"run": 5})
    args = ["dataset", "export", "lerobot", str(tmp_path / "ds"), "--out", str(tmp_path / "lr")]
    assert main(args) == 0
    assert "1 episodes (one per session): run 5" in capsys.readouterr().out
    args = ["dataset", "import", "lerobot", str(tmp_path / "lr"), "--out", str(tmp_path / "b")]
    assert main(args) == 0
    assert len(Dataset.open(tmp_path / "b")) <= 5


LOADER = """
import sys
try:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
except ImportError:  # the standalone lerobot-dataset package
    from ledataset.datasets.lerobot_dataset import LeRobotDataset
ds = LeRobotDataset("local/edgedrive", root=sys.argv[1])
item = ds[31]
img = item["observation.images.front"]  # float 0..1, channels first
print(len(ds), ds.meta.total_episodes, float(item["action"][0]), int(item["episode_index"]),
      int(img[1, 24].argmax()), tuple(img.shape))
"""


@pytest.mark.skipif(
    not LEROBOT_PY.is_file(),
    reason=f"LeRobot's loader is in a venv of its own, absent here ({LEROBOT_PY}: "
    "python -m venv .venv-lerobot && .venv-lerobot/bin/pip install lerobot, or "
    "lerobot-dataset with torch)",
)
def test_lerobot_export_loads_in_lerobots_own_loader(tmp_path: Path) -> None:
    truth = drive_dataset(tmp_path / "ds", {"lap1": 30, "lap2": 12})
    export_lerobot(tmp_path / "ds", tmp_path / "lr")
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}
    out = subprocess.run(
        [str(LEROBOT_PY), "-c", LOADER, str(tmp_path / "lr")],
        capture_output=True, text=True, timeout=300, env=env, check=False,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    n, episodes, steering, episode, bar, shape = out.stdout.split(maxsplit=5)
    assert (int(n), int(episodes), int(episode)) == (42, 2, 1)
    assert float(steering) == pytest.approx(truth[31][2]["steering"], abs=1e-6)
    assert shape.strip() == "(3, 48, 64)"
    assert -1 <= int(bar) - (4 * 31) % 60 <= 3  # LeRobot decoded frame 31, not a neighbour
