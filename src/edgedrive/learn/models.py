"""Line-point regression models and their checkpoint format.

Every model maps a normalized RGB image (N, 3, H, W) to the seed's normalized line point
(N, 2) = (xn, yn) (``edgedrive.contract.crop_to_norm``). A model is registered by name with the
:class:`~edgedrive.perception.preprocess.InputSpec` it is trained and deployed at, and the
checkpoint stores that spec, so export and runtime never guess the input size.

* ``resnet18``: the seed's network: torchvision ResNet18, ``fc -> 2``, 224x224 input.
* ``linecnn`` (alias ``fast``): a 5-layer CNN at 160x64 chosen by measurement (docs/models.md).
  It flattens its last feature map instead of global pooling, because the answer *is* a
  horizontal position and global pooling throws position away.

Checkpoints are plain dicts of tensors and primitives, loadable with
``torch.load(path, weights_only=True)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from edgedrive.perception.preprocess import FAST_SPEC, SEED_SPEC, InputSpec

CHECKPOINT_FORMAT = "edgedrive-line-checkpoint"
CHECKPOINT_VERSION = 1
#: The label convention every line model regresses (stored in checkpoints and ONNX metadata).
LABEL_CONVENTION = "seed000-xy-norm: xn=(x*224/960-112)/112, yn=((224-y)-112)/112, crop px"


def _conv_bn(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class LineCNN(nn.Module):
    """A small CNN: four stride-2 3x3 conv blocks, one stride-1 block, flatten, 2-layer head.

    Input (N, 3, H, W) normalized RGB with H, W as in its InputSpec; output (N, 2) = (xn, yn).
    """

    def __init__(self, spec: InputSpec, channels: tuple[int, ...] = (24, 32, 48, 64, 64)) -> None:
        super().__init__()
        c = (3, *channels)
        strides = (2, 2, 2, 2, 1)
        self.features = nn.Sequential(*[_conv_bn(c[i], c[i + 1], strides[i]) for i in range(5)])
        with torch.no_grad():
            n_flat = self.features(torch.zeros(1, 3, spec.height, spec.width)).numel()
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(n_flat, 64), nn.ReLU(inplace=True), nn.Linear(64, 2)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


def _build_resnet18(spec: InputSpec, weights: str | Path | None = None) -> nn.Module:
    """The seed's ResNet18 with ``fc -> 2``; ``weights`` is an optional local state-dict file.

    The local file (e.g. torchvision's ImageNet ``resnet18-*.pth`` if the user has it) is loaded
    with ``weights_only=True``; its ``fc.*`` entries are dropped because the head here has 2
    outputs. Nothing is downloaded.
    """
    from torchvision.models import resnet18

    model = resnet18(weights=None)
    model.fc = nn.Linear(model.fc.in_features, 2)
    if weights is not None:
        state = torch.load(Path(weights), map_location="cpu", weights_only=True)
        if isinstance(state, dict) and "state_dict" in state:
            state = state["state_dict"]
        if not isinstance(state, dict):
            raise ValueError(f"{weights}: expected a state dict, got {type(state).__name__}")
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [k for k in missing if not k.startswith("fc.")]
        if missing or unexpected:
            raise ValueError(
                f"{weights}: not a ResNet18 state dict (missing {missing[:5]}, "
                f"unexpected {list(unexpected)[:5]})"
            )
    return model


def _build_linecnn(spec: InputSpec, weights: str | Path | None = None) -> nn.Module:
    if weights is not None:
        raise ValueError("linecnn has no pretrained weights; pass weights=None")
    return LineCNN(spec)


@dataclass(frozen=True)
class ModelInfo:
    """A registered model: its canonical name, default input spec and builder."""

    name: str
    spec: InputSpec
    build: Callable[..., nn.Module]
    doc: str


MODELS: dict[str, ModelInfo] = {
    "resnet18": ModelInfo("resnet18", SEED_SPEC, _build_resnet18, "seed ResNet18, fc->2, 224x224"),
    "linecnn": ModelInfo("linecnn", FAST_SPEC, _build_linecnn, "5-layer CNN, 160x64 (fast)"),
}
ALIASES: dict[str, str] = {"fast": "linecnn", "seed": "resnet18"}


def model_info(name: str) -> ModelInfo:
    """Look up a model by name or alias; an unknown name lists the known ones."""
    key = ALIASES.get(name, name)
    if key not in MODELS:
        known = ", ".join(sorted([*MODELS, *ALIASES]))
        raise ValueError(f"unknown model {name!r}; known: {known}")
    return MODELS[key]


def build_model(
    name: str, spec: InputSpec | None = None, weights: str | Path | None = None
) -> tuple[nn.Module, InputSpec]:
    """Build a model by name (default spec unless ``spec`` is given); returns (model, spec)."""
    info = model_info(name)
    spec = spec or info.spec
    return info.build(spec, weights), spec


def spec_to_dict(spec: InputSpec) -> dict[str, Any]:
    return {
        "width": int(spec.width),
        "height": int(spec.height),
        "mean": [float(m) for m in spec.mean],
        "std": [float(s) for s in spec.std],
    }


def spec_from_dict(d: dict[str, Any]) -> InputSpec:
    return InputSpec(int(d["width"]), int(d["height"]), tuple(d["mean"]), tuple(d["std"]))


def save_checkpoint(
    path: str | Path,
    model: nn.Module,
    name: str,
    spec: InputSpec,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Save a weights-only-loadable checkpoint dict (tensors and primitives only)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "model": model_info(name).name,
        "input": spec_to_dict(spec),
        "label": LABEL_CONVENTION,
        "metrics": metrics or {},
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(path)  # a crash mid-write never leaves a truncated best checkpoint
    return path


def load_checkpoint(path: str | Path) -> tuple[nn.Module, InputSpec, dict[str, Any]]:
    """Load a checkpoint (``weights_only=True``); returns (model in eval mode, spec, the dict)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not an edgedrive line checkpoint (format {CHECKPOINT_FORMAT!r})")
    if ckpt.get("label") != LABEL_CONVENTION:
        raise ValueError(
            f"{path}: label convention {ckpt.get('label')!r} is not {LABEL_CONVENTION!r}"
        )
    spec = spec_from_dict(ckpt["input"])
    model, _ = build_model(ckpt["model"], spec)
    model.load_state_dict(ckpt["state_dict"])
    model.eval()
    return model, spec, ckpt


def training_throughput(
    name: str,
    spec: InputSpec | None = None,
    batch_size: int = 24,
    steps: int = 10,
    threads: int = 2,
) -> float:
    """Training images/s of one model: Adam steps (forward, MSE, backward, update) on random
    batches with ``threads`` CPU threads; the network alone, without loading or augmentation."""
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        net, spec = build_model(name, spec)
        net.train()
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        x = torch.randn(batch_size, 3, spec.height, spec.width)
        y = torch.randn(batch_size, 2)

        def step() -> None:
            opt.zero_grad(set_to_none=True)
            nn.functional.mse_loss(net(x), y).backward()
            opt.step()

        step()  # warm-up: first-call allocations
        t0 = time.perf_counter()
        for _ in range(steps):
            step()
        return steps * batch_size / (time.perf_counter() - t0)
    finally:
        torch.set_num_threads(old)
