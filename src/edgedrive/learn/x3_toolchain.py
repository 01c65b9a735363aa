"""The files the X3 board's toolchain (hb_mapper, the vendor's docker; not runnable here) needs
to compile a line model: its config and a folder of calibration images."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from edgedrive.contract import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    ONNX_INPUT_NAME,
    VENDOR_MEAN_255,
    VENDOR_SCALE_255,
)
from edgedrive.errors import UserError
from edgedrive.perception.preprocess import InputSpec


def _vendor_norm(spec: InputSpec) -> tuple[str, str]:
    """mean and scale strings on 0..255 values, as hb_mapper's data_mean_and_scale wants."""
    if tuple(spec.mean) == IMAGENET_MEAN and tuple(spec.std) == IMAGENET_STD:
        mean, scale = VENDOR_MEAN_255, VENDOR_SCALE_255
    else:
        mean = tuple(round(255.0 * m, 4) for m in spec.mean)
        scale = tuple(round(1.0 / (255.0 * s), 7) for s in spec.std)
    return " ".join(str(v) for v in mean), " ".join(str(v) for v in scale)


def write_hb_mapper_files(
    onnx_path: str | Path,
    out_dir: str | Path,
    calibration_rgb: np.ndarray,
    spec: InputSpec,
    model_name: str = "line_follower",
) -> Path:
    """Write ``hb_mapper_config.yaml`` and ``calibration_data_rgb/*.rgb`` for the X3 toolchain.

    ``calibration_rgb``: uint8 RGB (N, H, W, 3) at the model input size, *before*
    normalization (the toolchain inserts mean/scale itself, from the config). Each file is
    one image as raw uint8 NCHW bytes (1x3xHxW). Returns the config path. The board feeds
    NV12 at runtime (``input_type_rt: nv12``); its width and height must be even.
    """
    out_dir = Path(out_dir)
    rgb = np.asarray(calibration_rgb)
    if rgb.dtype != np.uint8 or rgb.ndim != 4 or rgb.shape[1:] != (spec.height, spec.width, 3):
        raise ValueError(
            f"calibration_rgb: expected uint8 (N, {spec.height}, {spec.width}, 3), "
            f"got {rgb.dtype} {rgb.shape}"
        )
    if spec.width % 2 or spec.height % 2:
        raise UserError(
            f"nv12 input needs an even width and height, got {spec.width}x{spec.height}"
        )
    cal_dir = out_dir / "calibration_data_rgb"
    cal_dir.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(rgb):
        np.ascontiguousarray(img.transpose(2, 0, 1)).tofile(cal_dir / f"{i:04d}.rgb")
    mean, scale = _vendor_norm(spec)
    config = {
        "model_parameters": {
            "onnx_model": Path(onnx_path).name,
            "march": "bernoulli2",  # the X3's BPU
            "layer_out_dump": False,
            "working_dir": "model_output",
            "output_model_file_prefix": f"{model_name}_{spec.width}x{spec.height}_nv12",
        },
        "input_parameters": {
            "input_name": ONNX_INPUT_NAME,
            "input_type_rt": "nv12",
            "input_type_train": "rgb",
            "input_layout_train": "NCHW",
            "input_shape": f"1x3x{spec.height}x{spec.width}",
            "norm_type": "data_mean_and_scale",
            "mean_value": mean,
            "scale_value": scale,
        },
        "calibration_parameters": {
            "cal_data_dir": f"./{cal_dir.name}",
            "cal_data_type": "uint8",
            "preprocess_on": False,
            "calibration_type": "kl",
        },
        "compiler_parameters": {
            "compile_mode": "latency",
            "debug": False,
            "optimize_level": "O3",
        },
    }
    path = out_dir / "hb_mapper_config.yaml"
    header = (
        "# hb_mapper makertbin --config hb_mapper_config.yaml --model-type onnx\n"
        f"# Written by edgedrive for {Path(onnx_path).name}; {len(rgb)} calibration images.\n"
        "# Not validated here: the vendor toolchain does not run on this machine.\n"
    )
    path.write_text(header + yaml.safe_dump(config, sort_keys=False), encoding="utf-8")
    return path
