"""``TrainPilotConfig``: every choice of a pilot training run (no torch needed to build it).

Built by ``edgedrive train pilot`` with :func:`edgedrive.runconfig.build_config` (a YAML file,
then the flags on top), by pipelines with their own values, and saved as ``config.yaml`` in
the run folder, so ``--config RUN/config.yaml`` repeats a run.
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import Field, field_validator, model_validator

from edgedrive.config import StrictModel
from edgedrive.perception.pilot import ARCH_ALIASES

#: Architecture names (``learn.pilot.models.ARCHS``; a test keeps the two in step).
PILOT_ARCHS = ("fast", "donkey", "donkey_categorical", "pilotnet", "resnet18")
#: Older architecture names, still read from configs, flags and checkpoints: the runtime's
#: table, one for both (``seed``: the Donkey write-up's frozen ResNet18, before the rename).
PILOT_ARCH_ALIASES = ARCH_ALIASES
#: Training losses on the normalised outputs; validation always reports MSE and errors.
PILOT_LOSSES = ("smooth_l1", "mse")
OUTPUT_CHOICES = (("steering",), ("steering", "throttle"))


class TrainPilotConfig(StrictModel):
    """A pilot's training run (``learn.pilot.train.train_pilot``). Units: normalised [-1, 1]
    for steering (> 0 left) and throttle; px for sizes and rows of the camera frame."""

    #: Drive datasets (task ``drive``, steering/throttle labels); several are aggregated.
    data: list[str] = Field(default_factory=list)
    #: Sampling weight of each ``data`` entry, in its order: a training frame of a dataset of
    #: weight 3 is drawn three times as often as one of weight 1 (with replacement, epochs of
    #: the train split's size). None: every frame once an epoch, as without weights.
    data_weights: list[float] | None = None
    arch: str = "fast"
    #: ``steering`` or ``steering,throttle`` (a comma string or a list).
    outputs: tuple[str, ...] = ("steering", "throttle")
    epochs: int = Field(30, ge=1)
    batch_size: int = Field(64, ge=1)
    lr: float = Field(1e-3, gt=0)
    #: "cosine": per-step decay from ``lr`` to 0 over ``epochs``; "constant": the Donkey
    #: write-up's.
    lr_schedule: Literal["cosine", "constant"] = "cosine"
    weight_decay: float = Field(0.0, ge=0)
    #: Early stopping: stop after ``patience`` epochs without a val loss ``min_delta`` below
    #: the best (DonkeyCar's 5 and 0.0005); 0 disables it.
    patience: int = Field(5, ge=0)
    min_delta: float = Field(0.0005, ge=0)
    #: mse (the default, DonkeyCar's and the Donkey write-up's) or smooth_l1 (beta 0.05).
    #: Measured on a real tub (docs/pilot.md): smooth L1 left a pilot at the constant for
    #: epochs, since the labels of a real drive are mostly 0 or full lock and an L1-like loss
    #: sits at their median.
    loss: str = "mse"
    #: Random horizontal flip with steering negated. Off by default: a real track is driven
    #: one way round, and mirrored frames are scenes the car never sees with turns it never
    #: makes; on a real tub it kept DonkeyCar's architecture from learning (docs/pilot.md).
    flip: bool = False
    #: Random brightness, contrast, colour cast and noise, so held-out lighting is survivable.
    photometric: bool = True
    #: Random soft-edged dark patches and bands drawn on the image (``learn.pilot.augment``),
    #: so that a shadow across the road is survivable.
    shadows: bool = True
    #: Network input (width, height) px; None: the arch's own.
    input_size: tuple[int, int] | None = None
    #: Rows of the camera frame kept (bottom exclusive), px; None: the arch's default
    #: (``fast``: from 20 % of the height, below a Donkey camera's horizon) and the bottom.
    crop_top: int | None = Field(None, ge=0)
    crop_bottom: int | None = Field(None, ge=1)
    #: The camera profile name stored in the model; None: the profile of the frames' size
    #: when one matches, else "custom".
    camera: str | None = None
    #: Throttle range the runtime clips to; None: the training labels' min and max.
    throttle_range: tuple[float, float] | None = None
    #: ``donkey_categorical``: steering bins over [-1, 1].
    bins: int = Field(15, ge=3)
    #: ``resnet18``: a local ResNet18 state-dict file (ImageNet weights); nothing is downloaded.
    weights: str | None = None
    seed: int = Field(0, ge=0)
    #: torch device; None: CUDA when present, else the CPU.
    device: str | None = None
    #: Steps between progress-bar updates of the loss.
    log_every: int = Field(10, ge=1)

    @field_validator("arch")
    @classmethod
    def _arch(cls, v: str) -> str:
        v = PILOT_ARCH_ALIASES.get(v, v)
        if v not in PILOT_ARCHS:
            raise ValueError(f"unknown arch {v!r}; choose one of {', '.join(PILOT_ARCHS)}")
        return v

    @field_validator("loss")
    @classmethod
    def _loss(cls, v: str) -> str:
        if v not in PILOT_LOSSES:
            raise ValueError(f"expected one of {', '.join(PILOT_LOSSES)}")
        return v

    @field_validator("outputs", mode="before")
    @classmethod
    def _outputs(cls, v: object) -> object:
        if isinstance(v, str):
            v = tuple(p.strip() for p in v.split(",") if p.strip())
        if v is not None and tuple(v) not in OUTPUT_CHOICES:
            raise ValueError(
                f"expected one of {', '.join(','.join(o) for o in OUTPUT_CHOICES)}, got {v!r}"
            )
        return v

    @field_validator("throttle_range")
    @classmethod
    def _throttle_range(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and not -1.0 <= v[0] <= v[1] <= 1.0:
            raise ValueError(f"expected -1 <= min <= max <= 1, got {v}")
        return v

    @field_validator("data_weights")
    @classmethod
    def _weights(cls, v: list[float] | None) -> list[float] | None:
        if v is not None and not all(math.isfinite(w) and w > 0 for w in v):
            raise ValueError(f"expected finite weights > 0, got {v}")
        return v

    @model_validator(mode="after")
    def _weights_match(self) -> TrainPilotConfig:
        if self.data_weights is not None and len(self.data_weights) != len(self.data):
            raise ValueError(
                f"data_weights has {len(self.data_weights)} entries for {len(self.data)} "
                "data entries: give one weight per dataset"
            )
        return self

    @model_validator(mode="after")
    def _crop(self) -> TrainPilotConfig:
        if (
            self.crop_top is not None
            and self.crop_bottom is not None
            and self.crop_top >= self.crop_bottom
        ):
            raise ValueError(
                f"crop_top ({self.crop_top}) must be < crop_bottom ({self.crop_bottom})"
            )
        return self
