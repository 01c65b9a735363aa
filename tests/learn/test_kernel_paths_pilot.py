"""A pilot's self-check on ONNX Runtime's other CPU kernel paths (tests/kernel_paths.py).

The FP32 and INT8 pilots are exported here, on this machine's kernels, with their reference
frames, and loaded again on emulated AVX2 (no VNNI) and ARM64 dot-product kernels (a
Cortex-A76, the Raspberry Pi 5's core): with 7-bit weights both compute the same integer
sums, so the self-check passes there with its outputs a rounding step from this machine's,
far inside the tolerance (the INT8 gate's P95, 0.05). Each emulated run costs about 15-25 s
of interpreter start-up, so two paths run here; test_kernel_paths.py has all four for the
line model, and docs/pilot_robot.md the pilot's figures on each.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("onnxruntime.quantization")
torch = pytest.importorskip("torch")

import kernel_paths  # noqa: E402
from edgedrive.learn.export import ort_session  # noqa: E402
from edgedrive.learn.pilot import quantize as pq  # noqa: E402
from edgedrive.learn.pilot.export import export_pilot_onnx, random_frames  # noqa: E402
from edgedrive.learn.pilot.models import build_pilot  # noqa: E402
from edgedrive.perception.pilot import PilotSpec  # noqa: E402
from edgedrive.perception.selfcheck import run_frames  # noqa: E402

pytestmark = [pytest.mark.kernels, pytest.mark.xdist_group("kernel_paths")]

#: Largest output difference (normalised units) between two paths computing the same integer
#: sums: the float ops around them rounding in the last place; 500 times under the tolerance.
SAME_SUMS = pq.SELFCHECK_TOLERANCE / 500


@pytest.fixture(scope="module")
def pilots(tmp_path_factory: pytest.TempPathFactory) -> dict[Path, np.ndarray]:
    spec = PilotSpec(
        camera_width=160, camera_height=120, crop_top=24, crop_bottom=120, input_width=96,
        input_height=48, mean=(0.5, 0.5, 0.5), std=(0.25, 0.25, 0.25), arch="fast",
    )  # fmt: skip
    torch.manual_seed(1)
    model = build_pilot("fast", (96, 48), 2).eval()
    with torch.no_grad():  # outputs of a trained pilot's size, not a fresh init's near-zeros
        model.head[-1].weight.mul_(20)
    d = tmp_path_factory.mktemp("kernel_pilots")
    x = random_frames(spec, 34, seed=2)
    fp32 = export_pilot_onnx(model, spec, d / "pilot.onnx", check_inputs=x[:16])
    rep = pq.quantize_pilot(fp32, d / "pilot.int8.onnx", x[16:32], x[:16], spec.outputs)
    return {fp32: x[32:], Path(rep.path): x[32:]}


PATHS = ("x86-avx2", "arm64-dotprod")


@pytest.fixture(scope="module", params=PATHS)
def emulated(request: pytest.FixtureRequest, pilots: dict[Path, np.ndarray]) -> dict:
    reason = kernel_paths.unavailable(request.param)
    if reason is not None:
        pytest.skip(f"kernel path {request.param}: {reason}")
    return {"path": request.param, "out": kernel_paths.run_models(request.param, pilots)}


def test_the_pilot_self_check_passes_on_every_path(emulated: dict) -> None:
    for name in ("pilot.onnx", "pilot.int8.onnx"):
        r = json.loads(str(emulated["out"][f"{name}.selfcheck"]))
        assert r["kind"] == "pilot" and r["passed"] and r["frames"] == 4, r
        assert r["max_px"] <= SAME_SUMS, f"{emulated['path']}: {name}: {r['max_px']}"
        arch = "x86_64" if emulated["path"].startswith("x86") else "aarch64"
        assert r["cpu"].startswith(arch), r["cpu"]
    int8 = json.loads(str(emulated["out"]["pilot.int8.onnx.selfcheck"]))
    assert int8["max_px_from_fp32"] <= pq.SELFCHECK_TOLERANCE_FP32


def test_pilot_outputs_match_this_machine(emulated: dict, pilots: dict[Path, np.ndarray]) -> None:
    for path, x in pilots.items():
        here = run_frames(ort_session(path), x)
        there = emulated["out"][path.name]
        assert np.abs(there - here).max() <= SAME_SUMS, f"{emulated['path']}: {path.name}"
