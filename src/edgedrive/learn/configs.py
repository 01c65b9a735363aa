"""The training jobs' config objects (no torch needed to build, read or save them).

:class:`TrainLineConfig` (``edgedrive train line``) and :class:`TrainDetectorConfig`
(``edgedrive train signs``) hold every choice of a training run. Their field defaults are the
only defaults: the CLI, the demos and the tests build the same objects (the demos with their
own values), a YAML file can supply one (``--config FILE``, via
:func:`edgedrive.runconfig.build_config`), and each run saves its config as ``config.yaml``
next to its checkpoint.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from edgedrive.config import StrictModel
from edgedrive.signs import CONTROLLER_CONFIDENCE, SIGN_IGNORE_REASONS

#: Training losses of the line model (``learn.line.train.LOSSES``), on the normalized point.
LINE_LOSSES = ("mse", "l1", "smooth_l1")
#: Photometric augmentations of the line model (``learn.line.train.JITTERS``).
LINE_AUGMENTS = ("originbot", "wide")
#: Older augmentation names, still read (``seed``: the OriginBot write-up's ColorJitter).
LINE_AUGMENT_ALIASES: dict[str, str] = {"seed": "originbot"}

DetectorArch = Literal["fcos_cls", "fcos_tiny", "ssd_tiny", "ssdlite", "fcos", "retinanet"]


def _one_of(value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"expected one of {', '.join(allowed)}")
    return value


class TrainLineConfig(StrictModel):
    """A line-point model's training run (``learn.line.train.train_line``)."""

    #: "fast" (linecnn at 160x64) or "resnet18" (the OriginBot write-up's, 224x224);
    #: ``learn.models``.
    model: str = "fast"
    epochs: int = Field(15, ge=1)
    batch_size: int = Field(24, ge=1)
    lr: float = Field(1e-3, gt=0)
    #: "constant" (the OriginBot write-up's) or "cosine" (per-batch decay from ``lr`` to 0 over
    #: the run).
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    #: Random horizontal flip, the label's x mirrored.
    hflip: bool = False
    #: "originbot" (its ColorJitter(0.3, 0.3, 0.3, 0.3); older name "seed") or "wide"
    #: (``learn.line.train.JITTERS``).
    augment: str = "wide"
    #: The training loss on the normalized point; validation always reports the MSE.
    loss: str = "smooth_l1"
    #: A local ResNet18 state-dict file to start from (fc excluded); None: random weights.
    weights: str | None = None
    #: DataLoader worker processes (0: load in the training process).
    workers: int = Field(0, ge=0)
    #: The RNG seed of initialization, order and augmentation.
    seed: int = Field(0, ge=0)
    #: torch device ("cpu", "cuda", ...); None: CUDA when present, else the CPU.
    device: str | None = None
    #: Train at another (width, height) px than the model's registered input; stored in the
    #: checkpoint, so export and runtime follow it. None: the model's own.
    input_size: tuple[int, int] | None = None
    #: Model options passed to ``learn.models.build_model`` and stored in the checkpoint
    #: (e.g. ``{"head": "flat"}`` for linecnn).
    model_options: dict[str, Any] = Field(default_factory=dict)

    @field_validator("loss")
    @classmethod
    def _loss(cls, v: str) -> str:
        return _one_of(v, LINE_LOSSES)

    @field_validator("augment")
    @classmethod
    def _augment(cls, v: str) -> str:
        return _one_of(LINE_AUGMENT_ALIASES.get(v, v), LINE_AUGMENTS)


class TrainDetectorConfig(StrictModel):
    """A sign detector's training run (``learn.signs.train.train_detector``).

    Each stage stops at the first of its limits: ``box_steps`` (the box stage, or the whole
    one-stage model) or ``classifier_steps`` (``fcos_cls``'s crop classifier), ``epochs`` per
    stage, and ``time_budget_s`` seconds of wall time (split by ``classifier_fraction``); the
    learning-rate schedule follows the nearest. Steps and epochs give the same model for the
    same seed however busy the machine is; a time budget does not. ``max_train_s`` is only a
    safety cap: the schedule ignores it, and a stage it cuts short is recorded and warned of.
    """

    #: Box-stage optimizer steps (batch ``batch_size``); the default is about 10 minutes on
    #: 2 idle cores of an AMD EPYC on the signs demo's data (docs/detector.md).
    box_steps: int | None = Field(3200, ge=1)
    #: ``fcos_cls``: crop-classifier steps (batch 128); the default is about 4-5 minutes there.
    classifier_steps: int | None = Field(5000, ge=1)
    epochs: int | None = Field(None, ge=1)
    time_budget_s: float | None = Field(None, gt=0)
    #: Wall-clock safety cap (s) on the whole training; None: none.
    max_train_s: float | None = Field(None, gt=0)
    seed: int = Field(0, ge=0)
    arch: DetectorArch = "fcos_cls"
    batch_size: int = Field(16, ge=1)
    lr: float = Field(3e-3, gt=0)
    weight_decay: float = Field(1e-4, ge=0)
    #: Probability of a horizontal flip (direction classes swapped; text signs never flipped).
    flip_prob: float = Field(0.5, ge=0, le=1)
    photometric: bool = True
    #: The confidence the reported precision and recall are taken at.
    conf: float = Field(CONTROLLER_CONFIDENCE, ge=0, le=1)
    #: torch intra-op threads; None: torch's default.
    threads: int | None = Field(None, ge=1)
    #: torch device; None: CUDA when present, else the CPU.
    device: str | None = None
    #: Box-stage steps between two loss lines in the log and metrics' history.
    log_every: int = Field(20, ge=1)
    #: Decode the training images once instead of every epoch (~135 kB each in memory).
    cache_images: bool = True
    #: ``fcos_cls``: the share of ``time_budget_s`` the crop classifier gets (the box stage the
    #: rest); steps are per stage and need no share.
    classifier_fraction: float = Field(0.3, gt=0, lt=1)
    #: Ignored boxes with these reasons are signs to the one-class box stage (a sign too small
    #: or too cut to read is still a sign); the classifier never trains on them, and the
    #: metrics ignore detections on them. The default is every reason but ``hidden``.
    box_sign_reasons: tuple[str, ...] = SIGN_IGNORE_REASONS
    #: Train the crop classifier under bfloat16 autocast; None: where it is faster
    #: (``learn.signs.train_classifier.classifier_bf16_default``).
    classifier_bf16: bool | None = None

    @model_validator(mode="after")
    def _some_limit(self) -> TrainDetectorConfig:
        other = self.epochs is not None or self.time_budget_s is not None
        if self.box_steps is None and not other:
            raise ValueError("give box_steps, epochs or time_budget_s")
        if self.arch == "fcos_cls" and self.classifier_steps is None and not other:
            raise ValueError("arch fcos_cls: give classifier_steps, epochs or time_budget_s")
        return self
