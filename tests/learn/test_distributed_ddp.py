"""DDP on the CPU with gloo on 127.0.0.1: the data-parallel rules of learn.distributed, and
`train line` under torchrun (1 vs 2 processes; a worker killed and the run resumed)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")

from edgedrive.errors import UserError  # noqa: E402
from edgedrive.learn import distributed as ddp  # noqa: E402
from storage_servers import free_port  # noqa: E402


def _one_process_env(monkeypatch) -> None:
    """torchrun's environment for a group of one, in this process."""
    for k, v in dict(RANK="0", LOCAL_RANK="0", WORLD_SIZE="1", MASTER_ADDR="127.0.0.1").items():
        monkeypatch.setenv(k, v)
    monkeypatch.setenv("MASTER_PORT", str(free_port()))


def test_two_processes_take_the_same_steps_as_one(tmp_path, monkeypatch) -> None:
    """Global batch 8 as 2 x 4 under torchrun = one process with 8: the same parameters after
    3 epochs (float32 sums in another order: to 1e-5), the same per-epoch mean loss."""
    from distributed_toy import train

    with monkeypatch.context() as env:
        _one_process_env(env)
        train(str(tmp_path / "one.json"))
    one = json.loads((tmp_path / "one.json").read_text())
    script = Path(__file__).parents[1] / "distributed_toy.py"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc-per-node=2",
        "--master-addr=127.0.0.1", f"--master-port={free_port()}",
        str(script), str(tmp_path / "two.json"),
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    two = json.loads((tmp_path / "two.json").read_text())
    for a, b in zip(one["params"], two["params"], strict=True):
        assert max(abs(u - v) for u, v in zip(a, b, strict=True)) < 1e-5
    for (ta, na), (tb, nb) in zip(one["losses"], two["losses"], strict=True):
        assert na == nb == 32 and abs(ta / na - tb / nb) < 1e-6


def test_a_global_batch_that_does_not_divide_is_refused() -> None:
    ctx = ddp.DistContext(0, 3, 0, torch.device("cpu"), "gloo")
    with pytest.raises(UserError, match="--batch-size 8: the global batch must divide by the 3"):
        ddp.per_process_batch(8, ctx)


def test_augmentation_is_seeded_per_sample_not_per_process() -> None:
    from distributed_toy import Noisy

    data = ddp.SeededPerSample(Noisy(8), seed=1)
    data.set_epoch(2)
    a = data[5][0]
    torch.rand(100)  # whatever else the process drew before
    assert torch.equal(data[5][0], a)
    data.set_epoch(3)
    assert not torch.equal(data[5][0], a)


# -- train line under torchrun ---------------------------------------------------------------


def _torchrun(nproc: int, log, *extra: str, verb: list[str] | None = None) -> subprocess.Popen:
    """torchrun (c10d rendezvous on 127.0.0.1) running ``edgedrive VERB...``."""
    cmd = [
        sys.executable, "-m", "torch.distributed.run", f"--nproc-per-node={nproc}",
        "--rdzv-backend=c10d", f"--rdzv-endpoint=127.0.0.1:{free_port()}",
        "--local-addr=127.0.0.1", *extra, "-m", "edgedrive", *(verb or []),
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def _line_verb(data: Path, out: Path) -> list[str]:
    return [
        "train", "line", "--data", str(data), "--out", str(out),
        "--epochs", "3", "--batch-size", "8", "--augment", "seed",
    ]  # fmt: skip


def _kill_a_worker_once(run: subprocess.Popen, written: Path, timeout_s: float = 240) -> None:
    """SIGKILL one of torchrun ``run``'s two workers as soon as ``written`` exists (the first
    epoch's resumable state)."""
    deadline = time.monotonic() + timeout_s
    while not written.exists():
        assert run.poll() is None and time.monotonic() < deadline, "no epoch finished"
        time.sleep(0.02)
    workers = _children(run.pid)
    assert len(workers) == 2, workers
    os.kill(max(workers), signal.SIGKILL)  # one worker dies mid-run


def _killed_and_restarted(
    tmp_path: Path, name: str, verb: list[str], last: Path, timeout_s: float
) -> str:
    """Run ``verb`` on 2 processes under torchrun (--max-restarts=3), SIGKILL a worker once
    ``last`` exists, and wait for the run; its log, once it exited 0 after torchrun saw the
    killed worker and restarted the group."""
    log_path = tmp_path / f"{name}.log"
    with log_path.open("wb") as log:
        run = _torchrun(2, log, "--max-restarts=3", verb=verb)
        _kill_a_worker_once(run, last)
        code = run.wait(timeout_s)
    text = log_path.read_text(errors="replace")
    assert code == 0, text[-3000:]
    assert "exitcode: -9" in text
    return text


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


@pytest.mark.slow
def test_torchrun_two_processes_follow_one_and_survive_a_killed_worker(
    tmp_path, monkeypatch
) -> None:
    """A group of 1 at global batch 8 vs 2 processes at 4 each, with one of the 2 SIGKILLed
    after epoch 1 and both restarted by torchrun (--max-restarts 3) from last.pt. Tolerance:
    per-process BatchNorm (CPU torch has no SyncBatchNorm) normalizes over 4 images instead of
    8, so the curves agree to 25% per epoch (validation MSE; 0.4-4% measured), not to
    rounding (the exact-equality test above has no BatchNorm)."""
    from edgedrive.cli import main
    from edgedrive.learn.line.train import write_synthetic_line_dataset

    data = write_synthetic_line_dataset(tmp_path / "ds", n=48, seed=0)
    # The group of one runs in this process (what `torchrun --nproc-per-node 1` runs).
    with monkeypatch.context() as env:
        _one_process_env(env)
        argv = ["train", "line", "--data", str(data), "--out", str(tmp_path / "one")]
        assert main([*argv, "--epochs", "3", "--batch-size", "8", "--augment", "seed"]) == 0
    verb = _line_verb(data, tmp_path / "two")
    _killed_and_restarted(tmp_path, "two", verb, tmp_path / "two" / ddp.LAST_NAME, 150)
    m1 = json.loads((tmp_path / "one" / "metrics.json").read_text())
    m2 = json.loads((tmp_path / "two" / "metrics.json").read_text())
    assert (m1["processes"], m2["processes"]) == (1, 2) and m2["backend"] == "gloo"
    # Usually 1; gloo's connect on a restart sometimes races (seen under load in the
    # loopback-only namespace) and a further restart recovers (docs/scaling.md).
    assert 1 <= m2["restarts"] <= 3 and m2["complete"]
    assert [e["epoch"] for e in m2["epochs"]] == [1, 2, 3]
    for e1, e2 in zip(m1["epochs"], m2["epochs"], strict=True):
        assert abs(e1["val_loss"] - e2["val_loss"]) <= 0.25 * e1["val_loss"], (e1, e2)
    assert (tmp_path / "two" / "model.pt").is_file()


# -- train pilot and train signs under torchrun ----------------------------------------------


def _pilot_data(tmp_path: Path, n: int = 48) -> Path:
    from edgedrive.learn.pilot.train import write_synthetic_drive_dataset

    return write_synthetic_drive_dataset(tmp_path / "drive", n=n, seed=0)


@pytest.mark.slow
def test_pilot_with_two_processes_takes_one_process_steps(tmp_path) -> None:
    """The pilot's loop without its BatchNorm, Dropout and augmentation (the only per-process
    parts of a step): 2 processes at global batch 7 (shares 4 and 3; the epoch's last batch of 1 leaves
    one process an empty share) give one process's losses to 1e-6 and its weights to 1e-5
    (float32 sums in another order)."""
    from pilot_ddp_toy import train

    data = _pilot_data(tmp_path)  # 36 train frames: 5 batches of 7, then 1
    train(str(data), str(tmp_path / "one"), 7)
    script = Path(__file__).parents[1] / "pilot_ddp_toy.py"
    cmd = [
        sys.executable, "-m", "torch.distributed.run", "--nproc-per-node=2",
        "--master-addr=127.0.0.1", f"--master-port={free_port()}",
        str(script), str(data), str(tmp_path / "two"), "7",
    ]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    one = json.loads((tmp_path / "one" / "toy.json").read_text())
    two = json.loads((tmp_path / "two" / "toy.json").read_text())
    for (la, va), (lb, vb) in zip(one["epochs"], two["epochs"], strict=True):
        assert abs(la - lb) <= 1e-6 * la and abs(va - vb) <= 1e-6 * va
    for a, b in zip(one["params"], two["params"], strict=True):
        assert max(abs(u - v) for u, v in zip(a, b, strict=True)) < 1e-5


@pytest.mark.slow
def test_torchrun_pilot_follows_one_process_and_survives_a_killed_worker(tmp_path) -> None:
    """`train pilot` (fast) at global batch 8: 1 process, stopped after epoch 1 and resumed
    with --resume, against 2 processes at 4 each with one SIGKILLed after epoch 1 and the
    group restarted by torchrun from last.pt. Both resume after epoch 1 (the order is reseeded
    alike there), so what differs is BatchNorm over 4 frames instead of 8, each process's own
    Dropout masks and augmentation draws: the val MSE agrees to 25% per epoch (docs/scaling.md
    has the measured gaps). The exact equality is the test above."""
    from edgedrive.cli import main

    data = _pilot_data(tmp_path, n=64)
    argv = ["train", "pilot", "--data", str(data), "--batch-size", "8", "--patience", "0"]
    assert main([*argv, "--out", str(tmp_path / "one"), "--epochs", "1"]) == 0
    assert main([*argv, "--out", str(tmp_path / "one"), "--epochs", "3", "--resume"]) == 0
    verb = [*argv, "--out", str(tmp_path / "two"), "--epochs", "3"]
    text = _killed_and_restarted(tmp_path, "two", verb, tmp_path / "two" / "last.pt", 200)
    m1 = json.loads((tmp_path / "one" / "metrics.json").read_text())
    m2 = json.loads((tmp_path / "two" / "metrics.json").read_text())
    assert (m1["processes"], m2["processes"], m2["backend"]) == (1, 2, "gloo")
    assert 1 <= m2["restarts"] <= 3 and m2["complete"]
    assert any("after epoch 1" in note for note in m2["notes"]), m2["notes"]
    assert [e["epoch"] for e in m2["epochs"]] == [1, 2, 3]
    for e1, e2 in zip(m1["epochs"], m2["epochs"], strict=True):
        assert abs(e1["val_mse"] - e2["val_mse"]) <= 0.25 * e1["val_mse"], (e1, e2)
    assert text.count("wrote ") == 1  # rank 0 alone reports (and writes)


@pytest.mark.slow
def test_torchrun_signs_two_processes_finish_and_rank_0_alone_writes(tmp_path) -> None:
    """`train signs` (fcos_cls: the box stage, then the crop classifier) with 2 processes
    of 3 images each: it finishes, metrics.json says 2 processes on gloo, each step took the
    global batch of 6, and rank 0 alone wrote the run (one report, the expected files)."""
    from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset

    data = tmp_path / "signs"
    generate_sign_dataset(
        data, n_train=6, n_val=2, n_test=2, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    (tmp_path / "cfg.yaml").write_text("time_budget_s: null\n")
    out = tmp_path / "run"
    log_path = tmp_path / "signs.log"
    with log_path.open("wb") as log:
        verb = ["train", "signs", "--data", str(data), "--out", str(out), "--epochs", "2",
                "--batch-size", "6", "--config", str(tmp_path / "cfg.yaml")]  # fmt: skip
        code = _torchrun(2, log, verb=verb).wait(300)
    text = log_path.read_text(errors="replace")
    assert code == 0, text[-3000:]
    m = json.loads((out / "metrics.json").read_text())
    assert (m["processes"], m["backend"]) == (2, "gloo")
    # 2 epochs of one global batch of 6 (3 per process), every image seen once an epoch.
    assert (m["steps"], m["epochs_completed"], m["images_seen"]) == (2, 2, 12)
    assert m["classifier"]["steps"] >= 1 and "val" in m
    assert sorted(p.name for p in out.iterdir()) == [
        "config.yaml", "confusion_test.png", "confusion_val.png", "detector.pt", "metrics.json",
    ]  # fmt: skip
    assert text.count("wrote ") == 1 and text.count('"classifier"') == 1


def _detector_weights(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


@pytest.mark.slow
def test_torchrun_signs_resumes_after_a_killed_worker_as_if_uninterrupted(tmp_path) -> None:
    """`train signs` (fcos_cls) with 2 processes, 3 box epochs of one global batch: once
    rank 0 has written last.pt after box epoch 1, one worker is SIGKILLed; torchrun
    (--max-restarts 3) restarts the group, which goes on from last.pt: no box epoch is
    trained twice (rank 0 prints each once), rank 0 alone reports, and every rank's random
    state came back with it, so the weights equal an uninterrupted run's (docs/scaling.md)."""
    from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset

    data = tmp_path / "signs"
    generate_sign_dataset(
        data, n_train=6, n_val=2, n_test=2, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    (tmp_path / "cfg.yaml").write_text("time_budget_s: null\n")

    def verb(out: Path) -> list[str]:
        return ["train", "signs", "--data", str(data), "--out", str(out), "--epochs", "3",
                "--batch-size", "6", "--config", str(tmp_path / "cfg.yaml")]  # fmt: skip

    with (tmp_path / "plain.log").open("wb") as log:
        assert _torchrun(2, log, verb=verb(tmp_path / "plain")).wait(300) == 0
    killed = tmp_path / "killed"
    text = _killed_and_restarted(tmp_path, "killed", verb(killed), killed / ddp.LAST_NAME, 300)
    m = json.loads((tmp_path / "killed" / "metrics.json").read_text())
    plain = json.loads((tmp_path / "plain" / "metrics.json").read_text())
    assert 1 <= m["restarts"] <= 3 and "elastic_resume" in m and "elastic_resume" not in plain
    assert f'{{"elastic_resume": "{m["elastic_resume"]}"' in text
    for k in (1, 2, 3):
        assert text.count(f'{{"box_epoch": {k},') == 1, text[-3000:]
    for key in ("steps", "epochs_completed", "images_seen"):
        assert m[key] == plain[key], key
    assert m["classifier"]["steps"] == plain["classifier"]["steps"]
    assert text.count("wrote ") == 1 and not (tmp_path / "killed" / ddp.LAST_NAME).exists()
    a = _detector_weights(tmp_path / "plain" / "detector.pt")
    b = _detector_weights(tmp_path / "killed" / "detector.pt")
    a, b = a["state_dict"], b["state_dict"]
    gap = max(float((a[k].double() - b[k].double()).abs().max()) for k in a)
    print(f"resumed after {m['elastic_resume']}; largest weight gap {gap:.3g}")
    assert gap == 0.0


def test_crop_classifier_resumes_mid_stage_as_if_uninterrupted(tmp_path) -> None:
    """fit_classifier's resume point (what `train signs` writes after a classifier epoch):
    the optimizer, the step and the random state after epoch 1 of 2, with the generator put
    back to the stage's start (the crop set is cut again), give the uninterrupted run's
    weights exactly."""
    import copy

    import numpy as np

    from edgedrive.learn.signs.classifier import SignClassifier
    from edgedrive.learn.signs.samples import read_training_samples
    from edgedrive.learn.signs.schedule import Limit
    from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset
    from edgedrive.learn.signs.train_classifier import ClassifierRecipe, fit_classifier, rng_state

    data = tmp_path / "signs"
    generate_sign_dataset(data, n_train=4, n_val=0, n_test=0, seed=3,
                          cfg=SynthConfig(images_per_session=2))  # fmt: skip
    classes, by_split = read_training_samples(data)
    torch.manual_seed(0)
    clf0 = SignClassifier(len(classes) + 1)
    dev = torch.device("cpu")
    saved: dict = {}

    def run(clf, rng, resume=None, on_epoch=None) -> dict:
        return fit_classifier(clf, by_split["train"], [], None, classes, rng, dev,
                              Limit(2, None), ClassifierRecipe(batch_size=16), resume=resume,
                              on_epoch=on_epoch)  # fmt: skip

    def keep_first(p: dict, opt) -> None:
        if not saved:
            saved.update(step=p["step"], optimizer=copy.deepcopy(opt.state_dict()),
                         rng_state=rng_state(rng), model=copy.deepcopy(clf.state_dict()))  # fmt: skip

    clf, rng = copy.deepcopy(clf0), np.random.default_rng(7)
    whole = run(clf, rng, on_epoch=keep_first)
    assert 0 < saved["step"] < whole["steps"]
    again = copy.deepcopy(clf0)
    again.load_state_dict(saved["model"])
    rest = run(again, np.random.default_rng(7), resume=saved)
    assert rest["steps"] == whole["steps"]
    for k, v in clf.state_dict().items():
        assert torch.equal(v, again.state_dict()[k]), k
