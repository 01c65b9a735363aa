"""Sign-behaviour profiles: what each sign does, when a sign is close, turn limits, timeouts.

A profile is a YAML file validated into :class:`SignControllerConfig` (speeds in m/s, times in
s, angles in deg, left positive; box sizes in the detector's image px). The shipped profiles
are in ``configs/``: ``turtlebot4_yolo`` (``signs_turtlebot4_yolo.yaml``: "close" is a box width,
alias ``seed``) and ``camera`` (``signs_camera.yaml``: "close" is a pinhole distance). The
behaviour itself is :mod:`edgedrive.control.sign_controller`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from edgedrive.config import StrictModel, load_model
from edgedrive.signs import SIGN_CLASSES

CONFIG_DIR = Path(__file__).parent / "configs"
SIGN_PROFILES: dict[str, Path] = {
    "turtlebot4_yolo": CONFIG_DIR / "signs_turtlebot4_yolo.yaml",
    "camera": CONFIG_DIR / "signs_camera.yaml",
}
#: Older profile names, still accepted.
SIGN_PROFILE_ALIASES: dict[str, str] = {"seed": "turtlebot4_yolo"}

Speed = Annotated[float, Field(ge=0, le=2.0, allow_inf_nan=False)]  # m/s
Seconds = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PosSeconds = Annotated[float, Field(gt=0, allow_inf_nan=False)]
OptPx = Annotated[float, Field(gt=0, allow_inf_nan=False)] | None
OptM = Annotated[float, Field(gt=0, allow_inf_nan=False)] | None


class SpeedAction(StrictModel):
    type: Literal["speed"]
    speed_mps: Speed


class SlowAction(StrictModel):
    type: Literal["slow"]
    speed_mps: Speed
    hold_after_lost_s: Seconds


class GoAction(StrictModel):
    type: Literal["go"]


class _CloseAction(StrictModel):
    # Per-sign override of the proximity threshold (only the one matching proximity.method).
    close_width_px: OptPx = None
    trigger_distance_m: OptM = None


class TurnAction(_CloseAction):
    type: Literal["turn"]
    angle_deg: Annotated[float, Field(ge=-360, le=360, allow_inf_nan=False)]  # left positive

    @field_validator("angle_deg")
    @classmethod
    def _nonzero(cls, v: float) -> float:
        if v == 0:
            raise ValueError("a turn of 0 deg does nothing")
        return v


class StopAction(_CloseAction):
    type: Literal["stop"]
    hold_s: Seconds


Action = Annotated[
    SpeedAction | SlowAction | GoAction | TurnAction | StopAction, Field(discriminator="type")
]


class BoxWidthProximity(StrictModel):
    """A sign is close when its box is at least this wide (px) (the turtlebot4_yolo profile)."""

    method: Literal["box_width"]
    close_width_px: Annotated[float, Field(gt=0, allow_inf_nan=False)]


class PinholeProximity(StrictModel):
    """Distance from the box height and the camera: d = fy_px * sign_height_m / height_px."""

    method: Literal["pinhole"]
    fy_px: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    sign_height_m: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    trigger_distance_m: Annotated[float, Field(gt=0, allow_inf_nan=False)]


Proximity = Annotated[BoxWidthProximity | PinholeProximity, Field(discriminator="method")]


class TurnConfig(StrictModel):
    angular_speed_radps: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)]
    min_angular_speed_radps: Annotated[float, Field(gt=0, le=10, allow_inf_nan=False)]
    tolerance_deg: Annotated[float, Field(gt=0, le=45, allow_inf_nan=False)]
    slow_zone_deg: Annotated[float, Field(ge=0, le=180, allow_inf_nan=False)]
    timeout_s: PosSeconds

    @model_validator(mode="after")
    def _check(self) -> TurnConfig:
        if self.min_angular_speed_radps > self.angular_speed_radps:
            raise ValueError("min_angular_speed_radps must be <= angular_speed_radps")
        return self


class SignControllerConfig(StrictModel):
    """A sign-behaviour profile (see the module docstring); speeds m/s, times s."""

    profile: str = "custom"
    min_confidence: Annotated[float, Field(ge=0, le=1)]
    confirm_frames: Annotated[int, Field(ge=1, le=30)] = 1
    default_speed_mps: Speed
    base_speed_mode: Literal["replace", "scale"] = "replace"
    rearm_after_s: Seconds
    lost_timeout_s: PosSeconds
    detections_timeout_s: PosSeconds
    odometry_timeout_s: PosSeconds
    turn: TurnConfig
    proximity: Proximity
    actions: dict[str, Action]

    @field_validator("actions")
    @classmethod
    def _all_classes(cls, v: dict[str, Action]) -> dict[str, Action]:
        unknown = sorted(set(v) - set(SIGN_CLASSES))
        missing = [c for c in SIGN_CLASSES if c not in v]
        if unknown:
            raise ValueError(f"unknown sign classes {unknown}; expected {list(SIGN_CLASSES)}")
        if missing:
            raise ValueError(f"missing sign classes {missing}; every class needs an action")
        return v

    @model_validator(mode="after")
    def _override_matches_method(self) -> SignControllerConfig:
        wrong = "trigger_distance_m" if self.proximity.method == "box_width" else "close_width_px"
        for name, a in self.actions.items():
            if isinstance(a, _CloseAction) and getattr(a, wrong) is not None:
                raise ValueError(
                    f"actions.{name}.{wrong} does not apply to proximity.method "
                    f"{self.proximity.method!r}"
                )
        return self


def load_sign_config(source: str | Path = "turtlebot4_yolo") -> SignControllerConfig:
    """Load a profile by name (``turtlebot4_yolo``, ``camera``: the shipped YAML files; or an
    alias in :data:`SIGN_PROFILE_ALIASES`) or a YAML path."""
    key = SIGN_PROFILE_ALIASES.get(str(source), str(source))
    path = SIGN_PROFILES.get(key, Path(source))
    return load_model(SignControllerConfig, path)
