"""The camera model shared by the robot and the simulator: intrinsics, mounting, projection.

:class:`CameraSpec` is a camera profile (YAML, validated); :class:`Camera` projects world points
to pixels, back-projects pixels onto the floor (the line controller's pursuit steering) and
gives the floor homography (the simulator's renderer). Robot-side: numpy and pydantic only.

Frames: the robot base frame is REP 103 (x forward, y left, z up, origin on the floor below the
axle centre). The camera's optical frame is x right, y down, z forward. The camera sits at
(x_m, y_m, height_m) in the base frame, yawed by ``yaw_deg`` (left positive), pitched down by
``pitch_deg`` and rolled by ``roll_deg`` about its optical axis (positive: its right side down,
so the image turns counter-clockwise). Pixels are (u right, v down) with (0, 0) at the centre of
the top-left pixel, as OpenCV uses.

Lens distortion (``distortion_model`` and ``distortion``, measured by ``edgedrive calibrate
camera``) follows OpenCV and ROS: ``plumb_bob`` (k1, k2, p1, p2, k3: radial-tangential, the
pinhole model of ``cv2.calibrateCamera``), ``rational_polynomial`` (k1, k2, p1, p2, k3, k4, k5,
k6) and ``equidistant`` (k1..k4: the fisheye model of ``cv2.fisheye``). :meth:`Camera.project`
distorts, :meth:`Camera.pixel_to_floor` undistorts first; :meth:`Camera.floor_homography` and
:attr:`Camera.horizon_row` are those of the undistorted (pinhole) image. A profile without
distortion behaves exactly as before the fields existed.
"""

from __future__ import annotations

import math
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from edgedrive import contract
from edgedrive.config import ConfigError, StrictModel, load_model
from edgedrive.profile_source import local_file, names_a_file

DistortionModel = Literal["none", "plumb_bob", "rational_polynomial", "equidistant"]
#: How many coefficients each distortion model takes.
DISTORTION_COEFFS: dict[str, int] = {
    "none": 0,
    "plumb_bob": 5,
    "rational_polynomial": 8,
    "equidistant": 4,
}
DISTORTION_NAMES: dict[str, str] = {
    "plumb_bob": "k1, k2, p1, p2, k3",
    "rational_polynomial": "k1, k2, p1, p2, k3, k4, k5, k6",
    "equidistant": "k1, k2, k3, k4",
}


class CameraSpec(StrictModel):
    """Intrinsics (px), mounting (m, deg), resolution (px), rate (Hz) and lens effects."""

    name: str = "custom"
    width: Annotated[int, Field(ge=16, le=4096)]
    height: Annotated[int, Field(ge=16, le=4096)]
    # Upper bounds keep the geometry's arrays and kernels a sane size (a focal length of 1e12
    # px made OpenCV allocate without end).
    fx: Annotated[float, Field(gt=0, le=1e5)]
    fy: Annotated[float, Field(gt=0, le=1e5)]
    cx: Annotated[float, Field(ge=-1e5, le=1e5)] | None = None  # default: the image centre
    cy: Annotated[float, Field(ge=-1e5, le=1e5)] | None = None
    height_m: Annotated[float, Field(gt=0.01, le=2.0)]
    pitch_deg: Annotated[float, Field(ge=-10, le=89)]  # down positive
    x_m: Annotated[float, Field(ge=-2.0, le=2.0)] = 0.0  # forward offset from the base origin
    y_m: Annotated[float, Field(ge=-2.0, le=2.0)] = 0.0
    yaw_deg: Annotated[float, Field(ge=-360.0, le=360.0)] = 0.0
    roll_deg: Annotated[float, Field(ge=-45.0, le=45.0)] = 0.0  # about the optical axis
    distortion_model: DistortionModel = "none"
    # Coefficients in OpenCV's (and camera_info's D) order; their count follows the model.
    distortion: list[Annotated[float, Field(ge=-1e3, le=1e3)]] = []
    rate_hz: Annotated[float, Field(gt=0, le=240)] = 30.0
    encoding: str = "bgr8"
    blur_sigma_px: Annotated[float, Field(ge=0, le=10)] = 0.0  # lens blur
    noise_std: Annotated[float, Field(ge=0, le=50)] = 0.0  # sensor noise, in 0..255 units

    @model_validator(mode="after")
    def _check(self) -> CameraSpec:
        if self.encoding not in ("bgr8", "rgb8", "mono8"):
            raise ValueError(f"encoding: {self.encoding!r} is not one of bgr8, rgb8, mono8")
        n = DISTORTION_COEFFS[self.distortion_model]
        if len(self.distortion) != n:
            what = f"{n} ({DISTORTION_NAMES[self.distortion_model]})" if n else "none"
            raise ValueError(
                f"distortion: {self.distortion_model} takes {what} coefficients, "
                f"got {len(self.distortion)}"
            )
        return self

    @property
    def has_distortion(self) -> bool:
        """True when the lens model bends rays (a model with a non-zero coefficient)."""
        return any(c != 0.0 for c in self.distortion)

    @property
    def fisheye(self) -> bool:
        return self.distortion_model == "equidistant"

    @property
    def principal_point(self) -> tuple[float, float]:
        cx = self.cx if self.cx is not None else (self.width - 1) / 2.0
        cy = self.cy if self.cy is not None else (self.height - 1) / 2.0
        return cx, cy


CAMERA_DIR = Path(__file__).resolve().parent / "cameras"
CAMERA_PROFILES = (
    "originbot_x3",
    "turtlebot4_yolo",
    "donkey_160x120",
    "jetbot_224",
    "oakd_preview",
)
#: Older profile names, still accepted.
CAMERA_ALIASES: dict[str, str] = {"seed000": "originbot_x3", "seed002": "turtlebot4_yolo"}


def load_camera(name_or_path: str | Path) -> CameraSpec:
    """A camera profile by name or a YAML file.

    Profiles (``cameras/NAME.yaml``): ``originbot_x3`` (960x544, the line follower's camera),
    ``turtlebot4_yolo`` (300x150, the sign detector's camera), ``donkey_160x120`` (a Donkey
    car's, for pilots), ``jetbot_224`` (a JetBot's 224x224 CSI camera) and ``oakd_preview`` (a
    TurtleBot 4's OAK-D preview, 250x250); the names in :data:`CAMERA_ALIASES` also work. A file may be an ``s3://``/``gs://`` URL of a
    YAML file in an uploaded folder (fetched and hash-checked first).
    """
    source = str(name_or_path)  # not a Path: that would fold a URL's // into /
    name = CAMERA_ALIASES.get(source, source)
    if name in CAMERA_PROFILES:  # a built-in name wins over a file of that name
        return load_model(CameraSpec, CAMERA_DIR / f"{name}.yaml")
    if names_a_file(source):  # a YAML file, or a URL (fetched)
        return load_model(CameraSpec, local_file(source), source=source)
    raise ConfigError(
        f"unknown camera {source!r}: give a YAML path or URL, or one of "
        f"{', '.join(CAMERA_PROFILES)}"
    )


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def distort_normalized(spec: CameraSpec, x: np.ndarray, y: np.ndarray) -> tuple[Any, Any]:
    """The lens model: ideal normalised image coordinates (x = X/Z, y = Y/Z) to distorted ones,
    as OpenCV's ``projectPoints`` (pinhole) and ``fisheye.projectPoints`` (equidistant)."""
    d = spec.distortion
    if not spec.has_distortion:
        return x, y
    if spec.fisheye:
        k1, k2, k3, k4 = d
        r = np.hypot(x, y)
        th = np.arctan(r)
        t2 = th * th
        th_d = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(r > 1e-12, th_d / np.where(r > 1e-12, r, 1.0), 1.0)
        return x * scale, y * scale
    k1, k2, p1, p2, k3 = d[:5]
    k4, k5, k6 = d[5:8] if len(d) == 8 else (0.0, 0.0, 0.0)
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def undistort_normalized(
    spec: CameraSpec, xd: np.ndarray, yd: np.ndarray, iterations: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`distort_normalized` by Newton's method (numerical Jacobian),
    starting from the distorted point; NaN where it does not converge to 1e-9 (a point
    outside the lens's field of view)."""
    xd = np.asarray(xd, np.float64)
    yd = np.asarray(yd, np.float64)
    if not spec.has_distortion:
        return xd, yd
    x, y = xd.copy(), yd.copy()
    if spec.fisheye:
        # Radial only: solve theta_d(theta) = r_d for theta in [0, pi/2).
        k1, k2, k3, k4 = spec.distortion
        rd = np.hypot(xd, yd)
        th = np.clip(rd, 0.0, 1.5)
        for _ in range(iterations):
            t2 = th * th
            f = th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            th = np.clip(th - f / np.where(np.abs(df) > 1e-12, df, 1e-12), 0.0, 1.5707)
        t2 = th * th
        err = np.abs(th * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - rd)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(rd > 1e-12, np.tan(th) / np.where(rd > 1e-12, rd, 1.0), 1.0)
        ok = (err < 1e-9) & (th < 1.5706)
        return np.where(ok, xd * scale, np.nan), np.where(ok, yd * scale, np.nan)
    eps = 1e-7
    x, y = x.ravel(), y.ravel()
    txd, tyd = xd.ravel(), yd.ravel()
    todo = np.arange(x.size)
    for _ in range(iterations):
        # Newton converges in a handful of steps where a solution exists: iterate on the rest.
        px, py = x[todo], y[todo]
        fx, fy = distort_normalized(spec, px, py)
        ex, ey = fx - txd[todo], fy - tyd[todo]
        moving = (np.abs(ex) > 1e-14) | (np.abs(ey) > 1e-14)
        todo, px, py, fx, fy, ex, ey = (a[moving] for a in (todo, px, py, fx, fy, ex, ey))
        if not todo.size:
            break
        ax, ay = distort_normalized(spec, px + eps, py)
        bx, by = distort_normalized(spec, px, py + eps)
        j11, j21 = (ax - fx) / eps, (ay - fy) / eps
        j12, j22 = (bx - fx) / eps, (by - fy) / eps
        det = j11 * j22 - j12 * j21
        det = np.where(np.abs(det) > 1e-12, det, 1e-12)
        x[todo] = px - (j22 * ex - j12 * ey) / det
        y[todo] = py - (-j21 * ex + j11 * ey) / det
    x, y = x.reshape(xd.shape), y.reshape(yd.shape)
    fx, fy = distort_normalized(spec, x, y)
    ok = np.hypot(fx - xd, fy - yd) < 1e-9
    # A radial model folds back beyond its field of view; a solution there is not the ray.
    r2 = x * x + y * y
    dr = np.hypot(*distort_normalized(spec, x * 1.001, y * 1.001)) - np.hypot(fx, fy)
    ok &= (dr > 0) | (r2 < 1e-12)
    return np.where(ok, x, np.nan), np.where(ok, y, np.nan)


def camera_info_fields(spec: CameraSpec) -> dict[str, Any]:
    """The sensor_msgs/CameraInfo fields of a profile: width, height, distortion_model, d, k, r
    and p (row-major lists). A profile without distortion says ``plumb_bob`` with five zeros,
    as ROS drivers do for an uncalibrated camera; P is K with a zero fourth column (a monocular
    camera, no rectification)."""
    cx, cy = spec.principal_point
    model = "plumb_bob" if spec.distortion_model == "none" else spec.distortion_model
    d = list(spec.distortion) if spec.distortion_model != "none" else [0.0] * 5
    return {
        "width": spec.width,
        "height": spec.height,
        "distortion_model": model,
        "d": [float(v) for v in d],
        "k": [spec.fx, 0.0, cx, 0.0, spec.fy, cy, 0.0, 0.0, 1.0],
        "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "p": [spec.fx, 0.0, cx, 0.0, 0.0, spec.fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }


class Camera:
    """Projection between world points and pixels for a camera on a robot at a planar pose."""

    def __init__(self, spec: CameraSpec):
        self.spec = spec
        cx, cy = spec.principal_point
        self.K = np.array([[spec.fx, 0.0, cx], [0.0, spec.fy, cy], [0.0, 0.0, 1.0]])
        self.K_inv = np.linalg.inv(self.K)
        th = math.radians(spec.pitch_deg)
        # Columns: the optical axes (x right, y down, z forward) expressed in the base frame.
        z_c = np.array([math.cos(th), 0.0, -math.sin(th)])
        x_c = np.array([0.0, -1.0, 0.0])
        y_c = np.cross(z_c, x_c)
        r_mount = _rot_z(math.radians(spec.yaw_deg)) @ np.stack([x_c, y_c, z_c], axis=1)
        if spec.roll_deg != 0.0:  # skipped at 0 so that older profiles keep their exact floats
            # About the optical z axis: x (right) turns towards y (down) for a positive roll.
            r_mount = r_mount @ _rot_z(math.radians(spec.roll_deg))
        self.R_base_cam = r_mount  # camera -> base rotation
        self.t_base_cam = np.array([spec.x_m, spec.y_m, spec.height_m])

    @property
    def width(self) -> int:
        return self.spec.width

    @property
    def height(self) -> int:
        return self.spec.height

    def world_to_camera(self, pose: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Rotation and translation mapping world points into the optical frame."""
        x, y, yaw = pose
        r_wb = _rot_z(yaw)
        r_wc = r_wb @ self.R_base_cam
        t_wc = np.array([x, y, 0.0]) + r_wb @ self.t_base_cam
        r_cw = r_wc.T
        return r_cw, -r_cw @ t_wc

    @property
    def distorted(self) -> bool:
        """True when the lens bends rays (the profile has non-zero distortion)."""
        return self.spec.has_distortion

    def distort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of the ideal pinhole image (same K) to the lens's image."""
        uv = np.asarray(uv, np.float64)
        if not self.distorted:
            return uv
        x = (uv[:, 0] - self.K[0, 2]) / self.K[0, 0]
        y = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]
        xd, yd = distort_normalized(self.spec, x, y)
        return np.stack([xd * self.K[0, 0] + self.K[0, 2], yd * self.K[1, 1] + self.K[1, 2]], 1)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) pixels of the lens's image to the ideal pinhole image (same K); NaN for a
        pixel no ray reaches (outside the model's field of view)."""
        uv = np.asarray(uv, np.float64)
        if not self.distorted:
            return uv
        xd = (uv[:, 0] - self.K[0, 2]) / self.K[0, 0]
        yd = (uv[:, 1] - self.K[1, 2]) / self.K[1, 1]
        x, y = undistort_normalized(self.spec, xd, yd)
        return np.stack([x * self.K[0, 0] + self.K[0, 2], y * self.K[1, 1] + self.K[1, 2]], 1)

    def project(self, pose: tuple[float, float, float], pts_world: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points (m) to (N, 3): u, v in px (through the lens's
        distortion) and depth z in m (z <= 0: behind)."""
        r, t = self.world_to_camera(pose)
        pc = pts_world @ r.T + t
        z = pc[:, 2]
        if self.distorted:
            with np.errstate(divide="ignore", invalid="ignore"):
                x, y = pc[:, 0] / z, pc[:, 1] / z
                xd, yd = distort_normalized(self.spec, x, y)
                # Beyond the lens's field of view a polynomial folds back into the image.
                far = np.hypot(x, y) > self.max_radius
            xd, yd = np.where(far, np.nan, xd), np.where(far, np.nan, yd)
            u = self.K[0, 0] * xd + self.K[0, 2]
            v = self.K[1, 1] * yd + self.K[1, 2]
            return np.stack([u, v, z], axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.K[0, 0] * pc[:, 0] / z + self.K[0, 2]
            v = self.K[1, 1] * pc[:, 1] / z + self.K[1, 2]
        return np.stack([u, v, z], axis=1)

    def pixel_to_floor(self, pose: tuple[float, float, float], uv: np.ndarray) -> np.ndarray:
        """Back-project (N, 2) pixels (undistorted first) onto the floor plane z = 0; NaN
        where a ray misses it."""
        r, t = self.world_to_camera(pose)
        uv = self.undistort_pixels(uv)
        rays_c = np.column_stack([uv, np.ones(len(uv))]) @ self.K_inv.T
        rays_w = rays_c @ r  # r.T applied to each row
        origin = -r.T @ t
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = -origin[2] / rays_w[:, 2]
        out = origin[None, :2] + lam[:, None] * rays_w[:, :2]
        out[~(lam > 0)] = np.nan
        return out

    def floor_homography(self, pose: tuple[float, float, float]) -> np.ndarray:
        """3x3 homography from floor points (x, y, 1) in m to pixels (u, v, 1) of the
        undistorted (pinhole) image."""
        r, t = self.world_to_camera(pose)
        return self.K @ np.column_stack([r[:, 0], r[:, 1], t])

    @cached_property
    def max_radius(self) -> float:
        """The largest ideal normalised radius (tan of the angle off the axis) the lens model
        maps one to one: where the distorted radius stops growing (inf without distortion)."""
        if not self.distorted:
            return math.inf
        r = np.linspace(0.0, 20.0, 20001)
        if self.spec.fisheye:
            r = np.tan(np.linspace(0.0, math.pi / 2 - 1e-3, 20001))
        xd, _ = distort_normalized(self.spec, r, np.zeros_like(r))
        # Tangential terms aside, the radial image of the x axis is representative.
        stop = np.flatnonzero(np.diff(xd) <= 0)
        return float(r[stop[0]]) if len(stop) else float(r[-1])

    @cached_property
    def horizon_row(self) -> float:
        """The image row (px) of the horizon for a level robot, in the undistorted image (at the
        principal column when the camera is rolled); rows below it see the floor."""
        # A point far ahead on the floor projects onto the horizon.
        far = self.R_base_cam.T @ np.array([1e6, 0.0, -self.spec.height_m])
        return float(self.K[1, 1] * far[1] / far[2] + self.K[1, 2])

    def line_crop_rows(self) -> tuple[int, int]:
        """Rows of the line-follower crop for this camera: the contract crop at 960x544, else
        the same fraction of the image height."""
        if (self.width, self.height) == (contract.FRAME_WIDTH, contract.FRAME_HEIGHT):
            return contract.CROP_TOP, contract.CROP_BOTTOM
        top = round(self.height * contract.CROP_TOP / contract.FRAME_HEIGHT)
        bottom = round(self.height * contract.CROP_BOTTOM / contract.FRAME_HEIGHT)
        return top, bottom
