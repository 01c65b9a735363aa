"""Domain randomization in named conditions.

A condition is a set of ranges; every episode samples concrete values from them with a seeded
RNG. Conditions have names (``nominal``, ``dim``, ``bright``, ``shadows``, ``warm``, ...) so that
an experiment can train on some and hold others out. The built-in set is in
``conditions.yaml`` beside this file; a user file with the same schema adds or replaces them.

Ranges are ``[low, high]`` (sampled uniformly); a single number means a fixed value.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import Field, field_validator

from edgedrive.config import ConfigError, StrictModel, load_yaml, validate
from edgedrive.sim.textures import FloorTexture

Range = tuple[float, float]


def _as_range(v: object) -> object:
    if isinstance(v, int | float):
        return (float(v), float(v))
    return v


class ConditionSpec(StrictModel):
    """Ranges of appearance parameters for one named condition."""

    description: str = ""
    brightness: Range = (1.0, 1.0)  # exposure gain, 1 = nominal
    contrast: Range = (1.0, 1.0)
    gamma: Range = (1.0, 1.0)
    color_temp_k: Range = (5500.0, 5500.0)  # 5500 K = neutral white balance
    vignette: Range = (0.0, 0.0)  # lens light falloff at the image corners, 0..1
    spotlights: tuple[int, int] = (0, 0)  # how many bright pools of light on the floor
    spotlight_gain: Range = (0.5, 1.0)  # added illumination at a spot's centre
    shadow_bands: tuple[int, int] = (0, 0)  # hard shadows of long objects (table edges, doors)
    shadow_blobs: tuple[int, int] = (0, 0)  # hard shadows of compact objects (chairs, people)
    shadow_darkness: Range = (0.4, 0.6)  # illumination inside a shadow, 0..1
    floor_textures: list[FloorTexture] | None = None  # None: the world's own texture
    floor_color_jitter: Annotated[float, Field(ge=0, le=128)] = 0.0  # per channel, 0..255
    line_color_jitter: Annotated[float, Field(ge=0, le=128)] = 0.0
    line_width_scale: Range = (1.0, 1.0)
    line_wear: Range = (0.0, 0.0)  # fraction of the line's length faded, 0..1
    noise_std: Range = (1.0, 1.0)  # sensor noise, 0..255 units
    exposure_ms: Range = (8.0, 8.0)  # for motion blur while turning
    jpeg_quality: tuple[int, int] | None = None  # None: no compression artifacts
    blur_sigma_px: Range = (0.0, 0.0)

    _ranges = field_validator(
        "brightness",
        "contrast",
        "gamma",
        "color_temp_k",
        "vignette",
        "spotlight_gain",
        "shadow_darkness",
        "line_width_scale",
        "line_wear",
        "noise_std",
        "exposure_ms",
        "blur_sigma_px",
        mode="before",
    )(_as_range)

    @field_validator("*", mode="after")
    @classmethod
    def _ordered(cls, v: object, info) -> object:  # type: ignore[no-untyped-def]
        is_range = isinstance(v, tuple) and len(v) == 2
        if is_range and all(isinstance(x, int | float) for x in v) and v[0] > v[1]:
            raise ValueError(f"range low {v[0]} is above high {v[1]}")
        return v


@dataclass(frozen=True)
class Appearance:
    """Concrete appearance values for one episode, sampled from a condition."""

    condition: str
    brightness: float
    contrast: float
    gamma: float
    color_temp_k: float
    vignette: float
    spotlights: int
    spotlight_gain: float
    shadow_bands: int
    shadow_blobs: int
    shadow_darkness: float
    floor_texture: FloorTexture | None
    floor_color_delta: tuple[float, float, float]
    line_color_delta: tuple[float, float, float]
    line_width_scale: float
    line_wear: float
    noise_std: float
    exposure_ms: float
    jpeg_quality: int | None
    blur_sigma_px: float


def sample(name: str, spec: ConditionSpec, rng: np.random.Generator) -> Appearance:
    """Draw one episode's appearance from ``spec``."""

    def u(r: Range) -> float:
        return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])

    def n(r: tuple[int, int]) -> int:
        return int(rng.integers(r[0], r[1] + 1))

    tex = None
    if spec.floor_textures:
        tex = spec.floor_textures[int(rng.integers(len(spec.floor_textures)))]
    fj, lj = spec.floor_color_jitter, spec.line_color_jitter
    return Appearance(
        condition=name,
        brightness=u(spec.brightness),
        contrast=u(spec.contrast),
        gamma=u(spec.gamma),
        color_temp_k=u(spec.color_temp_k),
        vignette=u(spec.vignette),
        spotlights=n(spec.spotlights),
        spotlight_gain=u(spec.spotlight_gain),
        shadow_bands=n(spec.shadow_bands),
        shadow_blobs=n(spec.shadow_blobs),
        shadow_darkness=u(spec.shadow_darkness),
        floor_texture=tex,
        floor_color_delta=tuple(float(x) for x in rng.uniform(-fj, fj, 3)) if fj else (0.0,) * 3,
        line_color_delta=tuple(float(x) for x in rng.uniform(-lj, lj, 3)) if lj else (0.0,) * 3,
        line_width_scale=u(spec.line_width_scale),
        line_wear=u(spec.line_wear),
        noise_std=u(spec.noise_std),
        exposure_ms=u(spec.exposure_ms),
        jpeg_quality=n(spec.jpeg_quality) if spec.jpeg_quality else None,
        blur_sigma_px=u(spec.blur_sigma_px),
    )


def white_balance_gains(temp_k: float) -> tuple[float, float, float]:
    """BGR gains that tint a neutral image as a light of ``temp_k`` kelvin would look to a
    camera white-balanced for 5500 K (warm light: more red, less blue)."""
    # A smooth fit of the blackbody colour, normalized to 5500 K; accurate to a few percent
    # over 2500..10000 K, which is all the randomization needs.
    t = np.clip(temp_k, 1500.0, 15000.0) / 100.0

    def rgb(t: float) -> np.ndarray:
        r = 255.0 if t <= 66 else 329.7 * (t - 60) ** -0.1332
        g = 99.47 * np.log(t) - 161.12 if t <= 66 else 288.1 * (t - 60) ** -0.0755
        b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5 * np.log(t - 10) - 305.0)
        return np.clip(np.array([r, g, b]), 1.0, 255.0)

    g = rgb(float(t)) / rgb(55.0)
    g = g / g.mean()
    return float(g[2]), float(g[1]), float(g[0])


_BUILTIN: dict[str, ConditionSpec] | None = None


def load_conditions(path: str | Path | None = None) -> dict[str, ConditionSpec]:
    """The built-in conditions, plus (overriding) those in a user YAML file."""
    global _BUILTIN
    if _BUILTIN is None:
        f = Path(str(resources.files("edgedrive.sim") / "conditions.yaml"))
        _BUILTIN = _parse(load_yaml(f), str(f))
    out = dict(_BUILTIN)
    if path is not None:
        out.update(_parse(load_yaml(path), str(path)))
    return out


def _parse(data: object, source: str) -> dict[str, ConditionSpec]:
    if not isinstance(data, dict) or not isinstance(data.get("conditions"), dict):
        raise ConfigError(
            f"{source}: expected a mapping with a 'conditions' mapping of name -> ranges"
        )
    extra = set(data) - {"conditions"}
    if extra:
        raise ConfigError(f"{source}: {sorted(extra)[0]}: unknown key")
    return {
        str(k): validate(ConditionSpec, v, f"{source}: conditions.{k}")
        for k, v in data["conditions"].items()
    }


def get_condition(name: str, path: str | Path | None = None) -> ConditionSpec:
    conds = load_conditions(path)
    if name not in conds:
        raise ConfigError(f"unknown condition {name!r}: choose one of {', '.join(sorted(conds))}")
    return conds[name]
