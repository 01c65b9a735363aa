"""The sign detector's training budget: steps give the same model whatever the machine's speed.

A slow machine is played by a clock that jumps ahead at every reading (each training step
seems to take a long time) plus a real sleep in every box-stage batch; no timing is asserted.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from edgedrive.config import ConfigError

torch = pytest.importorskip("torch")

pytestmark = pytest.mark.train

# Every reading of the slow clock is this much later than the one before (s).
SLOW_TICK_S = 30.0


@pytest.fixture(scope="module")
def budget_data(tmp_path_factory) -> Path:
    from edgedrive.learn.signs.synth import SynthConfig, generate_sign_dataset

    out = tmp_path_factory.mktemp("signs_budget")
    generate_sign_dataset(
        out, n_train=6, n_val=2, n_test=2, seed=5, cfg=SynthConfig(images_per_session=2)
    )
    return out


def _cfg(**kw):
    from edgedrive.learn.configs import TrainDetectorConfig

    # 1 box step an epoch (6 images, batch 6): 3 box steps are 3 epochs' worth.
    base = {"box_steps": 3, "classifier_steps": 4, "batch_size": 6, "threads": 1, "seed": 0}
    return TrainDetectorConfig(**{**base, **kw})


def _slow_machine(monkeypatch: pytest.MonkeyPatch) -> None:
    """Make training look (and be) slow: the training clock gains SLOW_TICK_S at every reading,
    and every box-stage batch sleeps a little."""
    from edgedrive.learn.signs import augment, schedule, train, train_classifier

    t = [0.0]

    def clock() -> float:
        t[0] += SLOW_TICK_S
        return t[0]

    for mod in (schedule, train, train_classifier):
        monkeypatch.setattr(mod, "now", clock)
    batch = augment.Augment.batch

    def slow_batch(self, *a, **kw):
        time.sleep(0.02)
        return batch(self, *a, **kw)

    monkeypatch.setattr(augment.Augment, "batch", slow_batch)


def _weights(run: Path) -> dict:
    return torch.load(run / "detector.pt", map_location="cpu", weights_only=True)


def _differing(a: dict, b: dict) -> list[str]:
    """The tensors of two checkpoints that are not bit for bit equal (or not in both)."""
    sa, sb = a["state_dict"], b["state_dict"]
    return sorted(set(sa) ^ set(sb)) + [k for k in sa if k in sb and not torch.equal(sa[k], sb[k])]


def test_a_step_budget_gives_the_same_weights_on_a_slow_machine(budget_data, tmp_path, monkeypatch):
    from edgedrive.learn.signs.train import train_detector

    quick = train_detector(budget_data, tmp_path / "quick", _cfg())
    with monkeypatch.context() as m:
        _slow_machine(m)
        slow = train_detector(budget_data, tmp_path / "slow", _cfg())
    # The slow run trained on the slow clock; its steps, and so its model, are the same.
    assert slow["train_s"] >= SLOW_TICK_S
    assert not _differing(_weights(tmp_path / "quick"), _weights(tmp_path / "slow"))
    for run in (quick, slow):
        assert run["steps"] == 3 and run["classifier"]["steps"] == 4
        assert run["budget"] == {
            "box_steps": 3,
            "classifier_steps": 4,
            "epochs": None,
            "time_budget_s": None,
            "load_independent": True,
            "max_train_s": None,
            "capped_stages": [],
        }
    # The budget is in the run's saved config as well as in its metrics.
    saved = (tmp_path / "slow" / "config.yaml").read_text()
    assert "box_steps: 3" in saved and "classifier_steps: 4" in saved


def test_a_time_budget_on_the_same_slow_machine_trains_less(budget_data, tmp_path, monkeypatch):
    """What the step budget guards against: with a time budget the slow clock cuts training
    short, and the record says the model depends on the load."""
    from edgedrive.learn.signs.train import train_detector

    _slow_machine(monkeypatch)
    # 3 ticks of the slow clock: the box stage's 70% is over before its 3 steps.
    m = train_detector(budget_data, tmp_path, _cfg(time_budget_s=3 * SLOW_TICK_S))
    assert m["steps"] < 3
    assert m["budget"]["load_independent"] is False and m["budget"]["capped_stages"] == []


def test_the_wall_clock_cap_stops_warns_and_is_recorded(budget_data, tmp_path, monkeypatch, capsys):
    from edgedrive.learn.signs.train import train_detector

    _slow_machine(monkeypatch)
    m = train_detector(budget_data, tmp_path, _cfg(max_train_s=1.5 * SLOW_TICK_S))
    b = m["budget"]
    assert m["steps"] < 3 and m["classifier"]["steps"] < 4
    assert b["capped_stages"] == ["boxes", "classifier"] and b["load_independent"] is False
    assert b["max_train_s"] == 1.5 * SLOW_TICK_S
    err = capsys.readouterr().err
    assert "WARNING: the wall-clock cap max_train_s=45.0 s stopped the boxes" in err
    assert b["warning"] in err
    assert "warning" in (tmp_path / "metrics.json").read_text()


def test_every_stage_needs_a_limit():
    from edgedrive.config import validate
    from edgedrive.learn.configs import TrainDetectorConfig

    with pytest.raises(ConfigError, match="give box_steps, epochs or time_budget_s"):
        validate(TrainDetectorConfig, {"box_steps": None})
    with pytest.raises(ConfigError, match="fcos_cls: give classifier_steps"):
        validate(TrainDetectorConfig, {"classifier_steps": None})
    # A one-stage model has no classifier; epochs alone limit both stages.
    assert validate(TrainDetectorConfig, {"classifier_steps": None, "arch": "fcos_tiny"})
    assert validate(TrainDetectorConfig, {"box_steps": None, "classifier_steps": None, "epochs": 2})
    with pytest.raises(ConfigError, match="max_train_s"):
        validate(TrainDetectorConfig, {"max_train_s": 0})
