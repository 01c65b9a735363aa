"""Intrinsics and distortion from views of a board: collection, calibration, outputs.

:class:`Collector` takes frames one at a time and says what it did with each, as ROS's
camera_calibration does while a person waves the board: a frame is *accepted*, or rejected as
*no board*, *blurred* (its edges wider than ``max_blur_px``), *duplicate* (its board within
``min_change`` of an accepted view's, see :func:`view_params`) or *wrong size*; every rejected
frame is counted and named. Coverage is the range of the accepted views' x, y, size and skew
against ROS's targets (0.7, 0.7, 0.4, 0.5): 100 % each means the board has been seen across
the image, near and far, and tilted.

:func:`calibrate` fits the pinhole model with radial-tangential distortion (``plumb_bob``,
``cv2.calibrateCamera``; ``rational_polynomial`` adds k4..k6) or the fisheye model
(``equidistant``, ``cv2.fisheye.calibrate``), and gives the RMS reprojection error (px) and
each frame's. :func:`write_profile` merges the result into a base camera profile,
:func:`camera_info_yaml` writes ROS's camera_info YAML (camera_info_manager's format) and
:func:`residual_image` draws the residuals.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from edgedrive.calibration.boards import Board, Detection, edge_width_px
from edgedrive.camera import CameraSpec
from edgedrive.config import ConfigError
from edgedrive.errors import UserError

#: The views' parameter ranges that count as full coverage (ROS camera_calibration's).
COVERAGE_TARGETS = {"x": 0.7, "y": 0.7, "size": 0.4, "skew": 0.5}
MODELS = ("plumb_bob", "rational_polynomial", "equidistant")


def view_params(det: Detection, board: Board, width: int, height: int) -> np.ndarray:
    """(x, y, size, skew) of a view in 0..1, as ROS's camera_calibration measures them: the
    board's mean position across the image (its own extent taken off the range), the square
    root of its area over the image's, and how far the angle at one outer corner is from
    90 degrees (2 |pi/2 - angle|, capped at 1)."""
    pts = det.image_points
    quad = _outer_quad(det, board)
    area = abs(cv2.contourArea(quad.astype(np.float32))) if quad is not None else 0.0
    if quad is None:
        area = abs(cv2.contourArea(cv2.convexHull(pts.astype(np.float32))))
    border = math.sqrt(area)
    mx, my = pts.mean(axis=0)
    px = min(1.0, max(0.0, (mx - border / 2) / max(width - border, 1.0)))
    py = min(1.0, max(0.0, (my - border / 2) / max(height - border, 1.0)))
    size = math.sqrt(area / (width * height))
    skew = 0.0
    if quad is not None:
        a, b, c = quad[0], quad[1], quad[2]
        ab, cb = a - b, c - b
        cosang = float(np.dot(ab, cb) / max(np.linalg.norm(ab) * np.linalg.norm(cb), 1e-9))
        angle = math.acos(min(1.0, max(-1.0, cosang)))
        skew = min(1.0, 2.0 * abs(math.pi / 2 - angle))
    return np.array([px, py, size, skew])


def _outer_quad(det: Detection, board: Board) -> np.ndarray | None:
    """The four outermost inner corners (in grid order) when they were all found."""
    nc, nr = board.inner
    want = [0, nc - 1, nc * nr - 1, nc * (nr - 1)]
    where = {int(i): k for k, i in enumerate(det.ids)}
    if not all(w in where for w in want):
        return None
    return det.image_points[[where[w] for w in want]]


@dataclass
class Verdict:
    """What the collector did with one frame: ``status`` accepted or the rejection reason."""

    name: str
    status: str
    detail: str = ""


@dataclass
class Collector:
    """Frames in, accepted views out; see the module docstring for the rules."""

    board: Board
    max_blur_px: float = 4.0
    min_change: float = 0.1
    size: tuple[int, int] | None = None  # (w, h) px; the first frame's when None
    views: list[Detection] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    params: list[np.ndarray] = field(default_factory=list)
    rejected: Counter = field(default_factory=Counter)
    rejected_names: dict[str, list[str]] = field(default_factory=dict)
    frames: int = 0

    def _reject(self, name: str, reason: str, detail: str) -> Verdict:
        self.rejected[reason] += 1
        self.rejected_names.setdefault(reason, []).append(name)
        return Verdict(name, reason, detail)

    def add(self, name: str, image: np.ndarray) -> Verdict:
        """Look at one frame (BGR or grey uint8)."""
        self.frames += 1
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        h, w = gray.shape[:2]
        if self.size is None:
            self.size = (w, h)
        elif (w, h) != self.size:
            return self._reject(name, "wrong size", f"{w}x{h}, not {self.size[0]}x{self.size[1]}")
        det = self.board.detect(gray)
        if det is None:
            return self._reject(name, "no board", "")
        blur = edge_width_px(gray, det.image_points)
        if blur > self.max_blur_px:
            return self._reject(
                name, "blurred", f"edges {blur:.1f} px wide > --max-blur {self.max_blur_px:g}"
            )
        p = view_params(det, self.board, w, h)
        if self.params:
            dist = min(float(np.abs(p - q).sum()) for q in self.params)
            if dist < self.min_change:
                return self._reject(
                    name, "duplicate", f"moved {dist:.3f} < --min-change {self.min_change:g}"
                )
        self.views.append(det)
        self.names.append(name)
        self.params.append(p)
        return Verdict(name, "accepted", f"{len(det.ids)} corners, edges {blur:.1f} px")

    def coverage(self) -> dict[str, float]:
        """Each of x, y, size, skew: the accepted views' range over its target, 0..1."""
        if not self.params:
            return dict.fromkeys(COVERAGE_TARGETS, 0.0)
        arr = np.array(self.params)
        span = arr.max(axis=0) - arr.min(axis=0)
        return {
            k: float(min(1.0, span[i] / t)) for i, (k, t) in enumerate(COVERAGE_TARGETS.items())
        }

    def coverage_line(self) -> str:
        cov = self.coverage()
        return "coverage " + ", ".join(f"{k} {v * 100:3.0f} %" for k, v in cov.items())

    def rejection_lines(self) -> list[str]:
        """One line per rejection reason: its count and the frames' names (the first 8)."""
        out = []
        for reason, n in sorted(self.rejected.items()):
            names = self.rejected_names[reason]
            more = f" and {len(names) - 8} more" if len(names) > 8 else ""
            out.append(f"rejected {n} {reason}: {', '.join(names[:8])}{more}")
        return out


@dataclass
class Result:
    """A calibration: K (3x3), ``distortion`` coefficients in OpenCV's order, the ``model``,
    the image ``size`` (w, h) px, the RMS reprojection error (px) over every corner, each
    frame's RMS error (px) and each corner's residual (N_i, 2) px, with the views' names."""

    model: str
    size: tuple[int, int]
    K: np.ndarray
    distortion: np.ndarray
    rms_px: float
    frame_rms_px: list[float]
    residuals: list[np.ndarray]
    points: list[np.ndarray]
    names: list[str]
    dropped: list[tuple[str, float]] = field(default_factory=list)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def summary(self) -> list[str]:
        w, h = self.size
        d = ", ".join(f"{v:+.5f}" for v in self.distortion)
        order = np.argsort(self.frame_rms_px)[::-1][:3]
        worst = ", ".join(f"{self.names[i]} {self.frame_rms_px[i]:.3f}" for i in order)
        return [
            f"model {self.model}, {w}x{h} px, {len(self.names)} views",
            f"fx {self.fx:.2f}  fy {self.fy:.2f}  cx {self.cx:.2f}  cy {self.cy:.2f} px",
            f"distortion [{d}]",
            f"RMS reprojection error {self.rms_px:.3f} px (worst frames: {worst} px)",
        ] + (
            [
                f"dropped {len(self.dropped)} outlier view(s): "
                + ", ".join(f"{n} {e:.2f} px" for n, e in self.dropped)
            ]
            if self.dropped
            else []
        )


def calibrate(
    views: list[Detection],
    names: list[str],
    size: tuple[int, int],
    model: str = "plumb_bob",
    outlier_factor: float = 3.0,
) -> Result:
    """Fit ``model`` to the views, then drop the views whose RMS error exceeds
    ``outlier_factor`` times the median (and 0.5 px: a corner found on the wrong edge) and fit
    again; the dropped views are named in ``Result.dropped``. UserError when there are too
    few views or the fit fails."""
    result = _fit(views, names, size, model)
    if outlier_factor <= 0 or len(views) < 6:
        return result
    limit = max(outlier_factor * float(np.median(result.frame_rms_px)), 0.5)
    keep = [i for i, e in enumerate(result.frame_rms_px) if e <= limit]
    if len(keep) == len(views) or len(keep) < 3:
        return result
    dropped = [(names[i], result.frame_rms_px[i]) for i in range(len(views)) if i not in keep]
    again = _fit([views[i] for i in keep], [names[i] for i in keep], size, model)
    again.dropped = dropped
    return again


def _fit(views: list[Detection], names: list[str], size: tuple[int, int], model: str) -> Result:
    if model not in MODELS:
        raise ConfigError(f"--model: {model!r} is not one of {', '.join(MODELS)}")
    if len(views) < 3:
        raise UserError(
            f"only {len(views)} usable view(s) of the board; calibration needs at least 3 "
            "(10-40 spread over the image is usual)"
        )
    w, h = size
    obj = [v.object_points.astype(np.float64) for v in views]
    img = [v.image_points.astype(np.float64) for v in views]
    criteria = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    if model == "equidistant":
        flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
        k0 = np.eye(3)
        d0 = np.zeros((4, 1))
        try:
            _, k, d, rvecs, tvecs = cv2.fisheye.calibrate(
                [o.reshape(-1, 1, 3) for o in obj],
                [i.reshape(-1, 1, 2) for i in img],
                (w, h),
                k0,
                d0,
                flags=flags,
                criteria=criteria,
            )
        except cv2.error as err:
            raise UserError(
                f"the fisheye fit failed ({_cv_reason(err)}); more varied views?"
            ) from None
        proj = [
            cv2.fisheye.projectPoints(o.reshape(-1, 1, 3), r, t, k, d)[0].reshape(-1, 2)
            for o, r, t in zip(obj, rvecs, tvecs, strict=True)
        ]
        dist = d.ravel()
    else:
        flags = cv2.CALIB_RATIONAL_MODEL if model == "rational_polynomial" else 0
        try:
            _, k, d, rvecs, tvecs = cv2.calibrateCamera(
                [o.astype(np.float32) for o in obj],
                [i.astype(np.float32) for i in img],
                (w, h),
                None,
                None,
                flags=flags,
                criteria=criteria,
            )
        except cv2.error as err:
            raise UserError(f"the fit failed ({_cv_reason(err)}); more varied views?") from None
        proj = [
            cv2.projectPoints(o, r, t, k, d)[0].reshape(-1, 2)
            for o, r, t in zip(obj, rvecs, tvecs, strict=True)
        ]
        dist = d.ravel()[: 8 if model == "rational_polynomial" else 5]
    res = [i - p for i, p in zip(img, proj, strict=True)]
    frame_rms = [float(np.sqrt((r**2).sum(axis=1).mean())) for r in res]
    allres = np.concatenate(res)
    rms = float(np.sqrt((allres**2).sum(axis=1).mean()))
    if not (np.isfinite(k).all() and np.isfinite(dist).all()):
        raise UserError("the fit diverged (non-finite intrinsics); more varied views?")
    return Result(model, (w, h), k, dist.astype(np.float64), rms, frame_rms, res, img, list(names))


def _cv_reason(err: cv2.error) -> str:
    text = str(err).strip().splitlines()
    return text[-1].strip() if text else "OpenCV error"


# -- outputs ------------------------------------------------------------------------------


def profile_from(result: Result, base: CameraSpec, name: str | None = None) -> CameraSpec:
    """``base`` with the measured size, intrinsics and distortion (mounting, rate, lens blur
    and the rest kept)."""
    data = base.model_dump()
    w, h = result.size
    data.update(
        name=name or base.name,
        width=w,
        height=h,
        fx=round(result.fx, 4),
        fy=round(result.fy, 4),
        cx=round(result.cx, 4),
        cy=round(result.cy, 4),
        distortion_model=result.model,
        distortion=[float(f"{v:.8g}") for v in result.distortion],
    )
    return CameraSpec(**data)


def profile_yaml(spec: CameraSpec, header: list[str]) -> str:
    """A camera profile as YAML with ``header`` as comment lines."""
    data = spec.model_dump()
    for key in ("cx", "cy"):
        if data[key] is None:
            del data[key]
    lines = [f"# {line}" for line in header]
    return "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def camera_info_dict(spec: CameraSpec, camera_name: str) -> dict[str, Any]:
    """camera_info_manager's YAML content for a profile."""
    from edgedrive.camera import camera_info_fields

    f = camera_info_fields(spec)

    def mat(rows: int, cols: int, data: list[float]) -> dict[str, Any]:
        return {"rows": rows, "cols": cols, "data": [float(v) for v in data]}

    return {
        "image_width": f["width"],
        "image_height": f["height"],
        "camera_name": camera_name,
        "camera_matrix": mat(3, 3, f["k"]),
        "distortion_model": f["distortion_model"],
        "distortion_coefficients": mat(1, len(f["d"]), f["d"]),
        "rectification_matrix": mat(3, 3, f["r"]),
        "projection_matrix": mat(3, 4, f["p"]),
    }


def camera_info_yaml(spec: CameraSpec, camera_name: str) -> str:
    # Flow-style leaf lists (data: [...]), as camera_info_manager writes them.
    return yaml.safe_dump(
        camera_info_dict(spec, camera_name), sort_keys=False, default_flow_style=None, width=1000
    )


def write_text(path: str | Path, text: str) -> None:
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)


def residual_image(result: Result, scale: float | None = None) -> np.ndarray:
    """The residuals as a BGR picture: each corner's error as an arrow (magnified ``scale``
    times, chosen so the largest is about 40 px) on the image plane, coloured by frame, and
    under it one bar per frame (its RMS px) with the overall RMS as a line."""
    w, h = result.size
    allres = np.concatenate(result.residuals)
    big = float(np.percentile(np.hypot(allres[:, 0], allres[:, 1]), 99)) or 1e-3
    scale = scale or max(1.0, round(40.0 / big))
    plot_h = 160
    img = np.full((h + plot_h + 40, max(w, 480), 3), 255, np.uint8)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (200, 200, 200), 1)
    n = len(result.residuals)
    for i, (pts, res) in enumerate(zip(result.points, result.residuals, strict=True)):
        hue = int(180 * i / max(n, 1))
        color = cv2.cvtColor(np.uint8([[[hue, 220, 200]]]), cv2.COLOR_HSV2BGR)[0, 0].tolist()
        for p, r in zip(pts, res, strict=True):
            a = (int(round(p[0])), int(round(p[1])))
            b = (int(round(p[0] + scale * r[0])), int(round(p[1] + scale * r[1])))
            cv2.line(img, a, b, color, 1, cv2.LINE_AA)
            cv2.circle(img, a, 1, color, -1)
    font = cv2.FONT_HERSHEY_SIMPLEX
    text = f"{result.model}: RMS {result.rms_px:.3f} px over {n} frames; arrows x{scale:g}"
    cv2.putText(img, text, (8, 20), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    # Per-frame RMS bars.
    y0 = h + 30
    top = max(max(result.frame_rms_px), result.rms_px) * 1.1 or 1.0
    bw = max((img.shape[1] - 20) // max(n, 1), 1)
    for i, e in enumerate(result.frame_rms_px):
        x = 10 + i * bw
        bh = int(round(plot_h * e / top))
        cv2.rectangle(
            img, (x, y0 + plot_h - bh), (x + max(bw - 2, 1), y0 + plot_h), (90, 90, 90), -1
        )
    yl = y0 + plot_h - int(round(plot_h * result.rms_px / top))
    cv2.line(img, (10, yl), (img.shape[1] - 10, yl), (0, 0, 255), 1)
    cv2.putText(
        img, f"per-frame RMS px (max {max(result.frame_rms_px):.3f})", (10, y0 - 6), font, 0.45,
        (0, 0, 0), 1, cv2.LINE_AA,
    )  # fmt: skip
    return img


# -- frames from a source -----------------------------------------------------------------


def iter_frames(
    source: str, image_topic: str | None = None, every: int = 1
) -> Iterator[tuple[str, np.ndarray]]:
    """(name, BGR image) of every ``every``-th frame of ``source``: a bag (``image_topic``),
    an image folder, a video file or a live camera (the camera node's source forms, read
    without pacing). A frame that cannot be decoded is named and skipped by the caller's
    count (``BadFrame`` is yielded as a name with a None image)."""
    from edgedrive.hardware.cameras import BadFrame, SourceLost, open_source, source_kind

    every = max(int(every), 1)
    if image_topic is not None:
        from edgedrive.data.bag import read_bag

        for k, m in enumerate(read_bag(source, [image_topic])):
            if k % every:
                continue
            data = getattr(m.msg, "data", None)
            if not isinstance(data, np.ndarray):
                raise UserError(f"{source}: {image_topic} holds {type(m.msg).__name__}, not images")
            img = data
            enc = getattr(m.msg, "encoding", "bgr8")
            if enc == "rgb8":
                img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
            yield f"{image_topic}@{m.stamp:.3f}", img
        return
    kind = source_kind(source)
    # A recording is read as fast as it decodes; a live camera at its own rate.
    src = open_source(source, sleep=lambda _s: None)
    src.open()
    try:
        k = 0
        while True:
            try:
                frame = src.read()
            except BadFrame as err:
                yield f"frame {k}: {err}", None  # type: ignore[misc]
                k += 1
                continue
            except SourceLost as err:
                if kind in ("folder", "file"):
                    raise UserError(f"{source}: {err}") from None
                raise UserError(f"{source}: the camera stopped ({err})") from None
            if frame is None:
                return
            if k % every == 0:
                folder = kind == "folder"
                name = src.files[frame.seq].name if folder else f"frame {frame.seq}"  # type: ignore[attr-defined]
                yield name, frame.bgr()
            k += 1
    finally:
        src.close()
