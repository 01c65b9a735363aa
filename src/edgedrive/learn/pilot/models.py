"""Pilot networks: a normalised (N, 3, H, W) image -> (N, K) normalised steering[, throttle].

Every model's ``forward`` returns the decoded outputs the ONNX graph exports; a categorical
model also has ``logits`` for its training loss. The architectures (:data:`ARCHS`):

* ``resnet18`` (older name ``seed``): the Donkey behaviour-cloning write-up's torchvision
  ResNet18 at 224x224, the backbone frozen, only ``fc`` trained. ImageNet weights only from a
  local file (``weights``; nothing is downloaded); without one the frozen backbone is random,
  and the run's metrics say so.
* ``pilotnet``: NVIDIA's PilotNet (Bojarski et al. 2016): 66x200 input, 5 convs
  (24, 36, 48 5x5 stride 2; 64, 64 3x3), dense 100-50-10.
* ``donkey``: DonkeyCar's linear pilot: 5 convs (24, 32, 64 5x5 stride 2; 64, 64 3x3), dense
  100-50 with dropout, at the camera's 160x120.
* ``donkey_categorical``: the same trunk, steering as 15 bins over [-1, 1] (cross-entropy;
  exported as the softmax's expected value), throttle linear.
* ``fast``: the measured default (docs/pilot.md): 4 stride-2 convs (16, 24, 32, 48) with
  batch norm, a 1x1 squeeze, dense 64, on a 96x48 input of the frame below the horizon.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from edgedrive.errors import UserError
from edgedrive.learn.pilot.config import PILOT_ARCH_ALIASES


@dataclass(frozen=True)
class ArchInfo:
    """An architecture: its default input (width, height px), crop (fraction of the frame's
    rows from the top that is cut, e.g. 0.2), builder and a one-line description."""

    name: str
    input_size: tuple[int, int]
    crop_top_fraction: float
    build: Callable[..., nn.Module]
    description: str
    #: Inputs in [0, 1]-scaled ImageNet normalisation (True) or centred on 0.5 (False).
    imagenet_norm: bool = False


def _dense_head(n_in: int, n_out: int, widths: tuple[int, ...], dropout: float) -> nn.Sequential:
    layers: list[nn.Module] = []
    for w in widths:
        layers += [nn.Linear(n_in, w), nn.ReLU(inplace=True)]
        if dropout:
            layers.append(nn.Dropout(dropout))
        n_in = w
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


def _flat_size(trunk: nn.Module, input_size: tuple[int, int]) -> int:
    with torch.no_grad():
        return int(trunk(torch.zeros(1, 3, input_size[1], input_size[0])).numel())


class ConvPilot(nn.Module):
    """A conv trunk, flatten, a dense head with ``n_out`` linear outputs."""

    categorical = False

    def __init__(
        self,
        trunk: nn.Module,
        input_size: tuple[int, int],
        n_out: int,
        widths: tuple[int, ...],
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        self.trunk = trunk
        self.head = _dense_head(_flat_size(trunk, input_size), n_out, widths, dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(torch.flatten(self.trunk(x), 1))


class CategoricalPilot(nn.Module):
    """Steering as ``bins`` classes over [-1, 1] (bin centres), throttle (if any) linear.

    ``logits(x)`` -> (steering logits (N, bins), throttle (N, 1) or None); ``forward`` exports
    steering as the softmax's expected bin centre, a continuous value in [-1, 1]. Throttle has
    its own output layer: sharing one with the logits would give it their INT8 scale, which
    is far too coarse for a value in [-1, 1].
    """

    categorical = True

    def __init__(
        self, trunk: nn.Module, input_size: tuple[int, int], n_out: int, bins: int = 15
    ) -> None:
        super().__init__()
        self.trunk = trunk
        self.bins = bins
        self.has_throttle = n_out == 2
        n_flat = _flat_size(trunk, input_size)
        self.hidden = nn.Sequential(
            nn.Linear(n_flat, 100), nn.ReLU(inplace=True), nn.Dropout(0.1),
            nn.Linear(100, 50), nn.ReLU(inplace=True), nn.Dropout(0.1),
        )  # fmt: skip
        self.steering = nn.Linear(50, bins)
        self.throttle = nn.Linear(50, 1) if self.has_throttle else None
        self.register_buffer("centres", torch.linspace(-1.0, 1.0, bins))

    def logits(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        h = self.hidden(torch.flatten(self.trunk(x), 1))
        return self.steering(h), (self.throttle(h) if self.throttle is not None else None)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        steer_logits, thr = self.logits(x)
        steering = (torch.softmax(steer_logits, dim=1) * self.centres).sum(1, keepdim=True)
        return steering if thr is None else torch.cat([steering, thr], dim=1)


def steering_bin(steering: torch.Tensor, bins: int) -> torch.Tensor:
    """The class index of normalised steering in [-1, 1]: the nearest of ``bins`` centres."""
    return torch.round((steering.clamp(-1.0, 1.0) + 1.0) * (bins - 1) / 2.0).long()


def _conv(cin: int, cout: int, k: int, s: int, bn: bool = False) -> list[nn.Module]:
    layers: list[nn.Module] = [nn.Conv2d(cin, cout, k, s, padding=0 if not bn else k // 2,
                                         bias=not bn)]  # fmt: skip
    if bn:
        layers.append(nn.BatchNorm2d(cout))
    layers.append(nn.ReLU(inplace=True))
    return layers


def _donkey_trunk() -> nn.Sequential:
    # DonkeyCar's core_cnn_layers: 24/32/64 5x5 stride 2, 64/64 3x3 stride 1, ReLU.
    return nn.Sequential(
        *_conv(3, 24, 5, 2), *_conv(24, 32, 5, 2), *_conv(32, 64, 5, 2),
        *_conv(64, 64, 3, 1), *_conv(64, 64, 3, 1),
    )  # fmt: skip


def _he_init(model: nn.Module, outputs: tuple[nn.Module, ...]) -> nn.Module:
    """He (Kaiming) normal weights and zero biases for every conv and dense layer that feeds a
    ReLU (all but ``outputs``). PyTorch's default init shrinks each layer's output variance by
    about 3x; through five unnormalised convs and the dense layers every frame reached the
    output as nearly the same value (std across frames 5e-4 for ``donkey``, 7e-5 for
    ``pilotnet``), and ``donkey_categorical`` learned only the bins' prior (docs/pilot.md,
    "Why donkey_categorical learned only the prior")."""
    for m in model.modules():
        if isinstance(m, nn.Conv2d | nn.Linear) and not any(m is o for o in outputs):
            nn.init.kaiming_normal_(m.weight, mode="fan_in", nonlinearity="relu")
            if m.bias is not None:
                nn.init.zeros_(m.bias)
    return model


def build_donkey(input_size: tuple[int, int], n_out: int, **_: Any) -> nn.Module:
    pilot = ConvPilot(_donkey_trunk(), input_size, n_out, (100, 50), dropout=0.1)
    return _he_init(pilot, (pilot.head[-1],))


def build_donkey_categorical(
    input_size: tuple[int, int], n_out: int, bins: int = 15, **_: Any
) -> nn.Module:
    pilot = CategoricalPilot(_donkey_trunk(), input_size, n_out, bins)
    return _he_init(pilot, (pilot.steering, *([pilot.throttle] if pilot.throttle else [])))


def build_pilotnet(input_size: tuple[int, int], n_out: int, **_: Any) -> nn.Module:
    trunk = nn.Sequential(
        *_conv(3, 24, 5, 2), *_conv(24, 36, 5, 2), *_conv(36, 48, 5, 2),
        *_conv(48, 64, 3, 1), *_conv(64, 64, 3, 1),
    )  # fmt: skip
    pilot = ConvPilot(trunk, input_size, n_out, (100, 50, 10))
    return _he_init(pilot, (pilot.head[-1],))


def build_fast(input_size: tuple[int, int], n_out: int, **_: Any) -> nn.Module:
    trunk = nn.Sequential(
        *_conv(3, 16, 3, 2, bn=True), *_conv(16, 24, 3, 2, bn=True),
        *_conv(24, 32, 3, 2, bn=True), *_conv(32, 48, 3, 2, bn=True),
        *_conv(48, 16, 1, 1, bn=True),
    )  # fmt: skip
    return ConvPilot(trunk, input_size, n_out, (64,), dropout=0.1)


class ResNet18Pilot(nn.Module):
    """ResNet18 with a frozen backbone and a trainable ``fc`` (the Donkey write-up's)."""

    categorical = False

    def __init__(self, n_out: int, weights: str | Path | None = None) -> None:
        super().__init__()
        from torchvision.models import resnet18

        net = resnet18(weights=None)
        self.pretrained = False
        if weights is not None:
            state = torch.load(str(weights), map_location="cpu", weights_only=True)
            state = {k: v for k, v in state.items() if not k.startswith("fc.")}
            missing = net.load_state_dict(state, strict=False).missing_keys
            if set(missing) - {"fc.weight", "fc.bias"}:
                raise UserError(f"{weights}: not a ResNet18 state dict (missing {missing[:3]})")
            self.pretrained = True
        for p in net.parameters():
            p.requires_grad_(False)
        net.fc = nn.Linear(net.fc.in_features, n_out)
        self.net = net

    def train(self, mode: bool = True) -> ResNet18Pilot:
        super().train(mode)
        # A frozen backbone keeps its batch-norm statistics too (only fc learns).
        for m in self.net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.eval()
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def build_resnet18(
    input_size: tuple[int, int], n_out: int, weights: str | Path | None = None, **_: Any
) -> nn.Module:
    return ResNet18Pilot(n_out, weights)


ARCHS: dict[str, ArchInfo] = {
    "fast": ArchInfo("fast", (96, 48), 0.2, build_fast,
                     "4 stride-2 convs with batch norm, dense 64; 96x48 below the horizon"),
    "donkey": ArchInfo("donkey", (160, 120), 0.0, build_donkey,
                       "DonkeyCar's 5-conv linear pilot, 160x120"),
    "donkey_categorical": ArchInfo("donkey_categorical", (160, 120), 0.0,
                                   build_donkey_categorical,
                                   "DonkeyCar's trunk, steering in 15 bins, 160x120"),
    "pilotnet": ArchInfo("pilotnet", (200, 66), 0.0, build_pilotnet, "NVIDIA PilotNet, 200x66"),
    "resnet18": ArchInfo("resnet18", (224, 224), 0.0, build_resnet18,
                         "the Donkey write-up's ResNet18, frozen backbone, fc only, 224x224",
                         imagenet_norm=True),
}  # fmt: skip
DEFAULT_ARCH = "fast"


def arch_info(name: str) -> ArchInfo:
    """An architecture by name (or an older name in ``PILOT_ARCH_ALIASES``, as checkpoints
    written before the rename say ``seed``); an unknown name lists the choices."""
    try:
        return ARCHS[PILOT_ARCH_ALIASES.get(name, name)]
    except KeyError:
        raise UserError(f"unknown pilot arch {name!r}; choose one of {', '.join(ARCHS)}") from None


def build_pilot(name: str, input_size: tuple[int, int], n_out: int, **options: Any) -> nn.Module:
    """Build architecture ``name`` for ``input_size`` (width, height px) and ``n_out`` outputs."""
    return arch_info(name).build(input_size, n_out, **options)
