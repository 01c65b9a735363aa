"""Line-point regression models and their checkpoint format.

Every model maps a normalized RGB image (N, 3, H, W) to the OriginBot normalized line point
(N, 2) = (xn, yn) (``edgedrive.contract.crop_to_norm``). A model is registered by name with the
:class:`~edgedrive.perception.preprocess.InputSpec` it is trained and deployed at, and the
checkpoint stores that spec, so export and runtime never guess the input size.

* ``resnet18`` (older name ``seed``): the OriginBot write-up's network: torchvision
  ResNet18, ``fc -> 2``, 224x224 input.
* ``linecnn`` (alias ``fast``): a 5-layer CNN at 160x64 chosen by measurement (docs/models.md)
  with a per-column heatmap head: the backbone keeps 40 columns (stride 4 across, 16 down), a
  score per column, a soft-argmax over the columns for x and a small refinement (x offset, y)
  read from the attended column. ``head="flat"`` is the first version (flatten + 2-layer MLP
  on a 10-column map), kept so its checkpoints still load.

Checkpoints are plain dicts of tensors and primitives, loadable with
``torch.load(path, weights_only=True)``.
"""

from __future__ import annotations

import math
import pickle
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from edgedrive.errors import UserError
from edgedrive.perception.preprocess import FAST_SPEC, RESNET18_224_SPEC, InputSpec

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


class FlatLineCNN(nn.Module):
    """The first fast model: four stride-2 3x3 conv blocks, one stride-1 block, flatten, MLP.

    Input (N, 3, H, W) normalized RGB; output (N, 2) = (xn, yn). It regresses x from a 10-column
    map through a fully connected layer and stays at about 40 px P95 on the demo's data
    (docs/models.md); kept for its checkpoints (``head="flat"``).
    """

    def __init__(self, spec: InputSpec, channels: tuple[int, ...] = (24, 32, 48, 64, 64)) -> None:
        super().__init__()
        c = (3, *channels)
        strides = (2, 2, 2, 2, 1)
        self.arch: dict[str, Any] = {"head": "flat", "channels": list(channels)}
        self.features = nn.Sequential(*[_conv_bn(c[i], c[i + 1], strides[i]) for i in range(5)])
        with torch.no_grad():
            n_flat = self.features(torch.zeros(1, 3, spec.height, spec.width)).numel()
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(n_flat, 64), nn.ReLU(inplace=True), nn.Linear(64, 2)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))


class LineCNN(nn.Module):
    """The fast model: a 5-block CNN that keeps columns, a per-column score and a soft-argmax.

    Backbone: 3x3 conv+BN+ReLU blocks with strides 2, 2, (2, 1), (2, 1), 1, so a 160x64 input
    becomes a C x 4 x 40 map: one column per 4 input columns (24 frame px). Head:

    * a (4 x 1) conv scores each column; p = softmax over the columns;
    * x_coarse = sum_j p_j * g_j, g_j the normalized x of column j's centre (the write-up's xn);
    * the map's column features pooled with p feed a linear layer giving (dx, yn): a sub-column
      offset (and the image edges beyond the outer column centres) and the label's row.

    Output (N, 2) = (x_coarse + dx, yn), the write-up's normalized point.

    The decode is written with ReduceMax, Sub, Exp, ReduceSum, Div, Max and Min only, no
    Softmax, Mul, Add, Concat or Clip, because ONNX Runtime's static INT8 quantizer puts an 8-bit Q/DQ pair after
    each of those: an 8-bit step over [-1, 1] is 3.8 frame px on the output alone (the plain
    formulation's measured drift failed the gate: docs/models.md). Here only the
    convolutions, the pooling MatMul and the refinement Gemm are quantized; the refinement is
    trained K times larger (``REFINE_SCALE``) so that its 8-bit step is K times finer in x.
    """

    #: The x offset is learned as -K*dx: its int8 step shares one scale with yn's range.
    REFINE_SCALE = 16.0

    def __init__(self, spec: InputSpec, channels: tuple[int, ...] = (16, 24, 32, 48, 48)) -> None:
        super().__init__()
        c = (3, *channels)
        strides: tuple[int | tuple[int, int], ...] = (2, 2, (2, 1), (2, 1), 1)
        self.arch: dict[str, Any] = {"head": "heatmap", "channels": list(channels)}
        self.features = nn.Sequential(*[_conv_bn(c[i], c[i + 1], strides[i]) for i in range(5)])
        with torch.no_grad():
            _, ch, h, w = self.features(torch.zeros(1, 3, spec.height, spec.width)).shape
        self.score = nn.Conv2d(ch, 1, (h, 1))  # one score per column, from all its rows
        self.refine = nn.Linear(ch * h, 2)  # (-K dx, -yn) from the attended column
        nn.init.zeros_(self.refine.weight)  # start from the plain soft-argmax, yn = 0
        nn.init.zeros_(self.refine.bias)
        # Column j's centre in xn: the input spans xn -1..1, so (j + 0.5) / w * 2 - 1.
        g = (torch.arange(w, dtype=torch.float32) + 0.5) / w * 2 - 1
        # Row 0 divides by 1/(g + 1) (a multiply by the positive g + 1, as a Div); row 1 by 1,
        # giving sum(e)/sum(e) = 1, so subtracting (1, 1) yields (x_coarse, 0) with no Concat.
        self.register_buffer("inv_weights", torch.stack([1 / (g + 1), torch.ones_like(g)])[:, None])
        self.register_buffer("offset", torch.tensor([1.0, 1.0]))
        self.register_buffer("refine_div", torch.tensor([self.REFINE_SCALE, 1.0]))
        self.register_buffer("bound", torch.tensor([1.0, 1.0]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.features(x)
        n, ch, h, w = f.shape
        s = self.score(f)  # (N, 1, 1, W)
        e = torch.exp(s - s.amax(dim=3, keepdim=True))
        total = e.sum(dim=(2, 3))  # (N, 1)
        coarse = (e / self.inv_weights).sum(dim=(2, 3)) / total - self.offset  # (N, 2)
        p = e / total.view(n, 1, 1, 1)
        pooled = torch.matmul(f.reshape(n, ch * h, w), p.reshape(n, w, 1)).reshape(n, ch * h)
        out = coarse - self.refine(pooled) / self.refine_div
        if not self.training:
            # A label always lies inside the crop (xn, yn in [-1, 1]); near the image edge the
            # offset can overshoot it. Max/Min, not Clip: the quantizer leaves them in float.
            # Not while training, where a clamped output would have no gradient.
            out = torch.minimum(torch.maximum(out, -self.bound), self.bound)
        return out


def _build_resnet18(spec: InputSpec, weights: str | Path | None = None) -> nn.Module:
    """The OriginBot ResNet18 with ``fc -> 2``; ``weights`` is an optional local state-dict file.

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
            raise UserError(f"{weights}: expected a state dict, got {type(state).__name__}")
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [k for k in missing if not k.startswith("fc.")]
        if missing or unexpected:
            raise UserError(
                f"{weights}: not a ResNet18 state dict (missing {missing[:5]}, "
                f"unexpected {list(unexpected)[:5]})"
            )
    return model


#: linecnn heads by name: "heatmap" (the default) and "flat" (the first version).
LINECNN_HEADS: dict[str, type[nn.Module]] = {"heatmap": LineCNN, "flat": FlatLineCNN}


def _build_linecnn(
    spec: InputSpec,
    weights: str | Path | None = None,
    head: str = "heatmap",
    channels: list[int] | tuple[int, ...] | None = None,
) -> nn.Module:
    if weights is not None:
        raise ValueError("linecnn has no pretrained weights; pass weights=None")
    if head not in LINECNN_HEADS:
        raise ValueError(f"head: expected one of {', '.join(LINECNN_HEADS)}, got {head!r}")
    cls = LINECNN_HEADS[head]
    return cls(spec) if channels is None else cls(spec, tuple(int(c) for c in channels))


@dataclass(frozen=True)
class ModelInfo:
    """A registered model: its canonical name, default input spec and builder."""

    name: str
    spec: InputSpec
    build: Callable[..., nn.Module]
    doc: str


MODELS: dict[str, ModelInfo] = {
    "resnet18": ModelInfo(
        "resnet18", RESNET18_224_SPEC, _build_resnet18, "ResNet18 (OriginBot X3's), fc->2, 224x224"
    ),
    "linecnn": ModelInfo("linecnn", FAST_SPEC, _build_linecnn, "5-layer CNN, 160x64 (fast)"),
}
ALIASES: dict[str, str] = {"fast": "linecnn", "seed": "resnet18"}


def model_info(name: str) -> ModelInfo:
    """Look up a model by name or alias; an unknown name lists the known ones."""
    key = ALIASES.get(name, name)
    if key not in MODELS:
        known = ", ".join(sorted([*MODELS, *ALIASES]))
        raise UserError(f"unknown model {name!r}; known: {known}")
    return MODELS[key]


def build_model(
    name: str, spec: InputSpec | None = None, weights: str | Path | None = None, **arch: Any
) -> tuple[nn.Module, InputSpec]:
    """Build a model by name (default spec unless ``spec`` is given); returns (model, spec).

    ``arch``: model options stored in checkpoints, e.g. ``head="flat"`` for ``linecnn``.
    """
    info = model_info(name)
    spec = spec or info.spec
    return info.build(spec, weights, **arch), spec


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
        "arch": dict(getattr(model, "arch", {})),
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(ckpt, tmp)
    tmp.replace(path)  # a crash mid-write never leaves a truncated best checkpoint
    return path


def _unreadable(path: Path, err: BaseException) -> str:
    """Why torch could not read ``path``, in edgedrive's words.

    torch's own messages are not passed on when they advise ``weights_only=False``: that would
    run whatever code the file holds, and a checkpoint of ``edgedrive train line`` never needs
    it.
    """
    text = str(err).strip()
    if isinstance(err, EOFError) or path.stat().st_size == 0:
        return "the file is empty or cut short"
    if isinstance(err, pickle.UnpicklingError) or "weights_only" in text.lower():
        # Only the safe loader's own finding is quoted (e.g. "Unsupported global: GLOBAL
        # os.system"), never its advice.
        lines = [x.strip() for x in text.split("WeightsUnpickler error:", 1)[-1].splitlines()]
        found = next((x for x in lines if x), "")
        found = "" if "weights_only" in found else f" ({found.split('. ')[0][:120]})"
        return (
            "torch's safe loader refuses it: it is not a file of tensors and plain values"
            f"{found}, and edgedrive never runs code from a file; a checkpoint of `edgedrive "
            "train line` is such a file"
        )
    if "zip archive" in text or "central directory" in text:
        return "torch cannot read it as an archive (the file may be cut short)"
    first = (text.splitlines() or [""])[0][:160]
    return f"torch cannot read it ({type(err).__name__}" + (f": {first})" if first else ")")


def _require(path: Path, ckpt: dict[str, Any], key: str, kind: type | tuple[type, ...]) -> Any:
    """``ckpt[key]`` checked to be of ``kind``; otherwise a ValueError naming file and key."""
    if key not in ckpt:
        raise UserError(f"{path}: checkpoint has no {key!r} entry (written by another program?)")
    value = ckpt[key]
    if not isinstance(value, kind):
        want = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise UserError(
            f"{path}: checkpoint entry {key!r} is of type {type(value).__name__}; expected {want}"
        )
    return value


def _spec_of(path: Path, d: dict[str, Any]) -> InputSpec:
    """The checkpoint's input spec, every field checked."""
    try:
        width, height = d["width"], d["height"]
        mean, std = tuple(d["mean"]), tuple(d["std"])
        ok = (
            all(isinstance(v, int) and 8 <= v <= 4096 for v in (width, height))
            and len(mean) == len(std) == 3
            and all(isinstance(v, int | float) and math.isfinite(v) for v in mean + std)
            and all(v > 0 for v in std)
        )
    except (KeyError, TypeError):
        ok = False
    if not ok:
        raise UserError(
            f"{path}: checkpoint entry 'input' is not an input spec (expected width and height "
            "8-4096 px, and 3 finite mean and 3 positive std values)"
        )
    return spec_from_dict(d)


def load_checkpoint(path: str | Path) -> tuple[nn.Module, InputSpec, dict[str, Any]]:
    """Load a checkpoint (``weights_only=True``); returns (model in eval mode, spec, the dict).

    Anything that is not a checkpoint of ``edgedrive train line`` (an empty, cut or foreign
    file, one holding Python objects, a dict with missing or mistyped entries, weights that do
    not fit the model) raises ValueError naming the file and what is wrong.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    hint = (
        " (it is an ONNX model: one already exported, for `edgedrive eval --model`)"
        if path.suffix == ".onnx"
        else ""
    )
    try:
        with warnings.catch_warnings():
            # torch warns about pickle protocols of foreign files; the error below says more.
            warnings.simplefilter("ignore")
            ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises pickle, zip, key and runtime errors for a bad file
        raise UserError(
            f"{path}: not a checkpoint of `edgedrive train line`{hint}: {_unreadable(path, err)}"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{path}: not an edgedrive line checkpoint (format {CHECKPOINT_FORMAT!r})")
    if ckpt.get("label") != LABEL_CONVENTION:
        raise UserError(
            f"{path}: label convention {ckpt.get('label')!r} is not {LABEL_CONVENTION!r}"
        )
    name = _require(path, ckpt, "model", str)
    try:
        model_info(name)
    except ValueError as err:
        raise UserError(f"{path}: checkpoint entry 'model': {err}") from None
    spec = _spec_of(path, _require(path, ckpt, "input", dict))
    state = _require(path, ckpt, "state_dict", dict)
    if not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise UserError(f"{path}: checkpoint entry 'state_dict' is not a dict of named tensors")
    arch = ckpt.get("arch")
    if arch is None:
        # Checkpoints written before "arch" existed: their linecnn was the flat head.
        arch = {"head": "flat"} if model_info(name).name == "linecnn" else {}
    if not isinstance(arch, dict) or not all(isinstance(k, str) for k in arch):
        raise UserError(
            f"{path}: checkpoint entry 'arch' is of type {type(arch).__name__}; expected a dict"
        )
    try:
        model, _ = build_model(name, spec, **arch)
    except (TypeError, ValueError) as err:
        raise UserError(
            f"{path}: checkpoint's model {name!r} with arch {arch!r} cannot be built: "
            f"{str(err)[:200]}"
        ) from None
    try:
        model.load_state_dict(state)
    except RuntimeError as err:
        want = model.state_dict()
        missing = sorted(set(want) - set(state))
        extra = sorted(set(state) - set(want))
        shape = sorted(k for k in set(want) & set(state) if want[k].shape != state[k].shape)
        parts = [
            f"{len(v)} {what} (first: {v[0]})"
            for what, v in (
                ("missing", missing),
                ("unexpected", extra),
                ("of another shape", shape),
            )
            if v
        ]
        detail = "; ".join(parts) or str(err).splitlines()[0][:200]
        raise UserError(
            f"{path}: checkpoint's weights do not fit a {name} model at "
            f"{spec.width}x{spec.height}: {detail}"
        ) from None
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
