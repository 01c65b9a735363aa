"""`record --engine ray` against the local process pool: the same bags for the same seeds.

Ray starts here with address "local", node IP 127.0.0.1, the dashboard off and 2 CPUs, and is
shut down after. Ray 2.61's raylet and GCS listen on every interface even so (measured:
docs/scaling.md), so these tests run only in a loopback-only network namespace
(tools/loopback-only, as `make test` runs the suite)."""

from __future__ import annotations

import os

import pytest

pytest.importorskip("ray")

from edgedrive.cli import main  # noqa: E402
from edgedrive.episodes import loopback_only  # noqa: E402
from edgedrive.scale import Episode, Placement, bag_digest, episode_grid, ray_session, run_episodes  # noqa: E402

pytestmark = pytest.mark.skipif(
    not loopback_only(),
    reason="Ray listens on every interface: run under tools/loopback-only (as `make test` does)",
)


@pytest.fixture(scope="module")
def ray_local():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    with ray_session(None, num_cpus=2) as ray:
        yield ray


def test_ray_tasks_return_in_order(ray_local) -> None:
    # A library function: Ray workers import tasks by module, and tests/ is not on their path.
    paths = [f"d{i}/f{i}" for i in range(6)]
    assert run_episodes(os.path.basename, paths, Placement("ray")) == [f"f{i}" for i in range(6)]
    assert ray_local.is_initialized()


def test_record_with_ray_gives_the_local_pools_bags(ray_local, tmp_path, capsys) -> None:
    argv = ["record", "--world", "oval", "--duration", "1", "--episodes", "2", "--seed", "3"]
    assert main([*argv, "--out", str(tmp_path / "local")]) == 0
    assert main([*argv, "--engine", "ray", "--out", str(tmp_path / "ray")]) == 0
    names = [e.name for e in episode_grid(["oval"], ["nominal"], [3, 4])]
    assert names == ["oval-nominal-s3", "oval-nominal-s4"]
    digests = {}
    for engine in ("local", "ray"):
        for n in names:
            digests[engine, n] = bag_digest(tmp_path / engine / n)
    assert digests["local", names[0]] == digests["ray", names[0]]
    assert digests["local", names[1]] == digests["ray", names[1]]
    assert digests["local", names[0]] != digests["local", names[1]]  # seeds differ
    assert "with the ray engine" in capsys.readouterr().out


def test_an_unknown_engine_is_refused() -> None:
    from edgedrive.errors import UserError

    with pytest.raises(UserError, match="expected one of local, ray"):
        run_episodes(os.path.basename, ["a"], Placement("dask"))
    assert Episode("oval", "dim", 2).name == "oval-dim-s2"


# -- dataset build and eval with --engine ray: the local results, same seeds ----------------


@pytest.fixture(scope="module")
def two_bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("bags")
    argv = ["record", "--world", "oval", "--duration", "1.5", "--episodes", "2", "--seed", "5"]
    assert main([*argv, "--jobs", "1", "--out", str(root)]) == 0
    return sorted(str(p) for p in root.iterdir())


def _dataset_files(root) -> dict[str, bytes]:
    from pathlib import Path

    root = Path(root)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_dataset_build_with_ray_gives_the_serial_dataset(ray_local, two_bags, tmp_path) -> None:
    # The default (serial, one writer) against one Ray task per bag, merged: every file equal,
    # samples.jsonl (ids, labels, splits, provenance), dataset.json and each JPEG byte for byte.
    argv = ["dataset", "build", *two_bags, "--every", "2"]
    assert main([*argv, "--out", str(tmp_path / "serial")]) == 0
    assert main([*argv, "--engine", "ray", "--out", str(tmp_path / "ray")]) == 0
    serial, ray = _dataset_files(tmp_path / "serial"), _dataset_files(tmp_path / "ray")
    assert sorted(serial) == sorted(ray)
    assert sum(n.endswith(".jpg") for n in serial) > 20
    assert serial == ray
    assert not list(tmp_path.glob(".*parts*"))  # the parts are gone


def test_a_ray_task_error_is_the_users_error(ray_local, two_bags, tmp_path, capsys) -> None:
    # --strict: a frame skipped in a task is raised as the UserError it is, not Ray's wrapper;
    # nothing is left at --out.
    from pathlib import Path

    from edgedrive.data.build import BuildOptions, build_from_bags
    from edgedrive.errors import UserError

    with pytest.raises(UserError, match="strict import") as err:
        options = BuildOptions(every=1, strict=True, val_gap_s=0.0, slop_s=0.2)
        build_from_bags(
            two_bags, tmp_path / "ds", "drive", options, placement=Placement("ray"), progress=False
        )
    assert type(err.value).__module__.startswith("edgedrive")
    assert not Path(tmp_path / "ds").exists()


def _runs(path, key: str = "runs") -> list[dict]:
    import json
    from pathlib import Path

    # Wall-clock figures differ from run to run; every simulated figure must not.
    drop = {"wall_time_s", "perception_fps", "pilot_latency_ms_mean", "pilot_latency_ms_p95"}
    doc = json.loads(Path(path).read_text())
    return [{k: v for k, v in r.items() if k not in drop} for r in doc[key]]


def test_eval_line_with_ray_gives_the_local_figures(ray_local, tmp_path) -> None:
    # One run each way (a lap is about 7 s here): the run function is the pool's too.
    argv = ["eval", "line", "--world", "oval", "--model", "threshold", "--laps", "1",
            "--conditions", "dim", "--seed", "2"]  # fmt: skip
    assert main([*argv, "--out", str(tmp_path / "local")]) == 0
    assert main([*argv, "--engine", "ray", "--out", str(tmp_path / "ray")]) == 0
    local, ray = _runs(tmp_path / "local/results.json"), _runs(tmp_path / "ray/results.json")
    assert [r["condition"] for r in local] == ["dim"]
    assert local == ray
    assert local[0]["frames"] > 100
    # The camera GIF a task made comes back byte for byte.
    (gif,) = [p.name for p in (tmp_path / "local").glob("camera_*.gif")]
    assert (tmp_path / "local" / gif).read_bytes() == (tmp_path / "ray" / gif).read_bytes()


def test_eval_pilot_with_ray_gives_the_local_figures(ray_local, tmp_path) -> None:
    argv = ["eval", "pilot", "--model", "wander", "--world", "oval", "--laps", "1",
            "--seeds", "0,1"]  # fmt: skip
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    assert main([*argv, "--engine", "ray", "--out", str(tmp_path / "ray")]) == 0
    local, ray = _runs(tmp_path / "local/report.json"), _runs(tmp_path / "ray/report.json")
    assert [r["seed"] for r in local] == [0, 1]
    assert local == ray
    assert local[0] != {**local[1], "seed": 0}  # the seeds drive differently
