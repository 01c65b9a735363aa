"""A planar renderer: the floor is one plane, so a pinhole view of it is one homography.

Per episode, :class:`Scene` bakes the floor's albedo (texture, guide line, distractors) and the
world-fixed lighting (spotlights, hard shadows) into one top-down image, and passes it through the
episode's camera response (exposure, white balance, gamma, contrast: one lookup table). Per frame,
:class:`Renderer` warps it into the camera with ``cv2.warpPerspective`` (exact perspective,
bilinear sampling) and applies the effects that vary over the image or over time: vignetting,
lens and motion blur, sensor noise and JPEG. Vertical objects (signs, obstacles) are drawn over
the floor by :class:`edgedrive.sim.object_render.ObjectLayer` before those effects, so blur, noise and
JPEG apply to them too; a world without them costs nothing extra.

Applying the pointwise camera response before the warp instead of after it differs only where
bilinear sampling mixes two texels (a fraction of a grey level), and saves a pass per frame.

A camera with lens distortion (or a rolled one, whose horizon is not a row) goes through
:class:`LensWarp`: the floor, the wall and the objects are rendered as above into a larger
pinhole image of the same focal length, which one ``cv2.remap`` bends into the lens's image;
the effects then apply to the lens's image. A profile without distortion or roll takes the
planar path unchanged, byte for byte.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from edgedrive.camera import Camera, CameraSpec
from edgedrive.sim.conditions import Appearance, white_balance_gains
from edgedrive.sim.object_render import ObjectLayer
from edgedrive.sim.objects import WorldObjects
from edgedrive.sim.textures import image_floor, make_floor
from edgedrive.sim.world import BorderSpec, CrossingLineSpec, PatchSpec, StainSpec, WorldSpec

_SHIFT = 4  # fixed-point bits for sub-pixel cv2 drawing
_ONE = 1 << _SHIFT


def camera_response_lut(a: Appearance) -> np.ndarray:
    """The episode's exposure, white balance, gamma and contrast as a 256x1x3 BGR lookup table."""
    x = np.arange(256, dtype=np.float32) / 255.0
    gains = white_balance_gains(a.color_temp_k)
    lut = np.empty((256, 1, 3), np.uint8)
    for ch in range(3):
        y = np.clip(x * a.brightness * gains[ch], 0.0, 1.0) ** a.gamma
        y = (y - 0.5) * a.contrast + 0.5
        lut[:, 0, ch] = np.clip(y * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return lut


class Scene:
    """The baked floor of one episode: a BGR uint8 top-down image at ``resolution`` m/px."""

    def __init__(
        self,
        world: WorldSpec,
        appearance: Appearance,
        rng: np.random.Generator,
        resolution: float = 0.002,
    ):
        self.world = world
        self.appearance = appearance
        self.resolution = resolution
        sx, sy = world.floor.size
        self.size_px = (int(math.ceil(sx / resolution)), int(math.ceil(sy / resolution)))
        # Texture pixel (col, row) -> world (x, y): x = -sx/2 + col*res, y = sy/2 - row*res.
        self.tex_to_world = np.array(
            [[resolution, 0.0, -sx / 2], [0.0, -resolution, sy / 2], [0.0, 0.0, 1.0]]
        )
        self.world_to_tex = np.linalg.inv(self.tex_to_world)
        a = appearance
        floor_rgb = np.clip(np.add(world.floor.color, a.floor_color_delta[::-1]), 0, 255)
        if world.floor.image is not None and a.floor_texture is None:
            # A photographed floor; a condition that picks a texture replaces it, as any floor.
            tex = image_floor(world.floor.image, self.size_px)
            tex += np.asarray(a.floor_color_delta, np.float32) * (1.0 / 255.0)  # BGR tint
            np.clip(tex, 0.0, 1.0, out=tex)
        else:
            tex = make_floor(
                a.floor_texture or world.floor.texture,
                tuple(int(c) for c in floor_rgb),
                self.size_px,
                resolution,
                rng,
                world.floor.texture_scale,
            )
        self._draw_distractors(tex, rng)
        line_rgb = np.clip(np.add(world.line.color, a.line_color_delta[::-1]), 0, 255)
        self._draw_line(
            tex,
            world.path.points,
            world.line.closed,
            world.line.width * a.line_width_scale,
            tuple(int(c) for c in line_rgb),
            rng,
            wear=a.line_wear,
        )
        tex *= self._illumination(rng)[..., None]
        self.lut = camera_response_lut(appearance)
        self.texture = cv2.LUT(np.clip(tex * 255.0 + 0.5, 0, 255).astype(np.uint8), self.lut)
        self._mips: dict[int, np.ndarray] = {0: self.texture}
        self.beyond_bgr = tuple(float(v) for v in self.respond(world.floor.beyond_color))
        self.wall_bgr = tuple(int(v) for v in self.respond(world.floor.wall_color))

    def mip(self, level: int) -> tuple[np.ndarray, np.ndarray]:
        """The texture halved ``level`` times, and its texture-pixel -> world matrix."""
        if level not in self._mips:
            self._mips[level] = cv2.pyrDown(self.mip(level - 1)[0])
        tex = self._mips[level]
        f = 2.0**level
        # pyrDown maps pixel centres 2i -> i, so a coarse pixel j covers fine pixels near 2j.
        return tex, self.tex_to_world @ np.diag([f, f, 1.0])

    def respond(self, rgb: tuple[int, int, int]) -> np.ndarray:
        """An RGB colour as the episode's camera sees it, BGR."""
        bgr = np.array([[rgb[::-1]]], np.uint8)
        return cv2.LUT(bgr, self.lut)[0, 0]

    # -- baking -----------------------------------------------------------------------------

    def _to_px(self, pts_world: np.ndarray) -> np.ndarray:
        p = np.column_stack([pts_world, np.ones(len(pts_world))]) @ self.world_to_tex.T
        return np.round(p[:, :2] * _ONE).astype(np.int32)

    def _draw_line(self, tex, pts, closed, width_m, rgb, rng, wear=0.0) -> None:
        # Anti-aliasing in OpenCV works on 8-bit images only, so draw the coverage in uint8.
        mask8 = np.zeros(tex.shape[:2], np.uint8)
        thick = max(int(round(width_m / self.resolution)), 1)
        cv2.polylines(mask8, [self._to_px(pts)], closed, 255, thick, cv2.LINE_AA, _SHIFT)
        mask = mask8.astype(np.float32) * (1.0 / 255.0)
        if wear > 0:
            # Worn tape: long stretches fade towards the floor, with ragged edges.
            h, w = mask.shape
            cell = max(int(0.15 / self.resolution), 2)
            coarse = rng.uniform(0, 1, (h // cell + 2, w // cell + 2)).astype(np.float32)
            noise = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
            faded = np.clip((wear - noise) * 4.0, 0.0, 0.85)
            mask *= 1.0 - faded
        color = np.array(rgb[::-1], np.float32) / 255.0
        tex += mask[..., None] * (color - tex)

    def _draw_distractors(self, tex, rng) -> None:
        for d in self.world.distractors:
            if isinstance(d, PatchSpec):
                rect = (
                    (*(self._to_px(np.array([d.center]))[0] / _ONE),),
                    (
                        d.size[0] / self.resolution,
                        d.size[1] / self.resolution,
                    ),
                    -d.yaw_deg,
                )
                box = cv2.boxPoints(rect)
                mask8 = np.zeros(tex.shape[:2], np.uint8)
                cv2.fillPoly(
                    mask8, [np.round(box * _ONE).astype(np.int32)], 255, cv2.LINE_AA, _SHIFT
                )
                mask = mask8.astype(np.float32) * (1.0 / 255.0)
                tex += mask[..., None] * (np.array(d.color[::-1], np.float32) / 255.0 - tex)
            elif isinstance(d, StainSpec):
                c = self._to_px(np.array([d.center]))[0] / _ONE
                r = d.radius / self.resolution
                h, w = tex.shape[:2]
                x0, x1 = int(max(c[0] - r, 0)), int(min(c[0] + r + 1, w))
                y0, y1 = int(max(c[1] - r, 0)), int(min(c[1] + r + 1, h))
                if x1 <= x0 or y1 <= y0:
                    continue
                yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
                dist = np.hypot(xx - c[0], yy - c[1]) / r
                edge = max(d.softness, 1e-3)
                alpha = np.clip((1.0 - dist) / edge, 0.0, 1.0) * 0.8
                col = np.array(d.color[::-1], np.float32) / 255.0
                roi = tex[y0:y1, x0:x1]
                roi += alpha[..., None] * (col - roi)
            elif isinstance(d, CrossingLineSpec):
                from edgedrive.sim.path import Path as LinePath

                p = LinePath(d.waypoints, closed=False)
                self._draw_line(tex, p.points, False, d.width, d.color, rng)
            elif isinstance(d, BorderSpec):
                path = self.world.path
                normal = np.stack([-np.sin(path.yaw), np.cos(path.yaw)], axis=1)
                pts = path.points + d.offset * normal
                self._draw_line(tex, pts, path.closed, d.width, d.color, rng)

    def _illumination(self, rng: np.random.Generator) -> np.ndarray:
        """World-fixed light on the floor: 1 = nominal; spotlights add, shadows multiply."""
        a = self.appearance
        w, h = self.size_px
        light = np.ones((h, w), np.float32)
        if a.spotlights:
            # Coarse grid is enough for smooth pools of light.
            f = 8
            gy, gx = np.mgrid[0 : h // f + 1, 0 : w // f + 1].astype(np.float32) * f
            small = np.zeros(gx.shape, np.float32)
            for _ in range(a.spotlights):
                cx, cy = rng.uniform(0, w), rng.uniform(0, h)
                sigma = rng.uniform(0.25, 0.6) / self.resolution
                small += a.spotlight_gain * np.exp(
                    -((gx - cx) ** 2 + (gy - cy) ** 2) / (2 * sigma**2)
                )
            light += cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        shadow = np.zeros((h, w), np.uint8)
        diag = math.hypot(w, h)
        for _ in range(a.shadow_bands):
            ang = rng.uniform(0, math.pi)
            cx, cy = rng.uniform(0.2 * w, 0.8 * w), rng.uniform(0.2 * h, 0.8 * h)
            half_w = rng.uniform(0.08, 0.35) / self.resolution
            d = np.array([math.cos(ang), math.sin(ang)])
            nrm = np.array([-d[1], d[0]])
            c = np.array([cx, cy])
            quad = np.array(
                [
                    c + diag * d + half_w * nrm,
                    c - diag * d + half_w * nrm,
                    c - diag * d - half_w * nrm,
                    c + diag * d - half_w * nrm,
                ]
            )
            cv2.fillPoly(shadow, [np.round(quad).astype(np.int32)], 255)
        for _ in range(a.shadow_blobs):
            cx, cy = rng.uniform(0, w), rng.uniform(0, h)
            n = int(rng.integers(5, 9))
            ang = np.sort(rng.uniform(0, 2 * math.pi, n))
            rad = rng.uniform(0.1, 0.35, n) / self.resolution
            poly = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], axis=1)
            cv2.fillPoly(shadow, [np.round(poly).astype(np.int32)], 255)
        if a.shadow_bands or a.shadow_blobs:
            # A few millimetres of penumbra, as from a real, not a point, light source.
            soft = cv2.GaussianBlur(shadow, (0, 0), max(0.004 / self.resolution, 0.5))
            light *= 1.0 - (1.0 - a.shadow_darkness) * (soft.astype(np.float32) / 255.0)
        return light


class LensWarp:
    """The remap from a pinhole render to a distorted (or rolled) camera's image.

    ``pinhole`` is a virtual camera with the same focal lengths, mounting and roll and no
    distortion, whose image is large enough to hold every ray the lens sees (up to ``margin``
    image sizes beyond each side: a fisheye's rays near 90 degrees would need an unbounded
    one; pixels beyond are black). ``apply`` maps its image to the lens's, a row band at a
    time; the maps are fixed point (1/32 px), OpenCV's fast form. ``sky_rows`` gives, per row
    band of the lens's image, which rows of the pinhole image it reads.
    """

    def __init__(self, camera: Camera, margin: float = 1.0):
        spec = camera.spec
        w, h = spec.width, spec.height
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
        ideal = camera.undistort_pixels(np.column_stack([uu.ravel(), vv.ravel()]))
        iu = ideal[:, 0].reshape(h, w)
        iv = ideal[:, 1].reshape(h, w)
        lo_u, hi_u = -margin * w, (1 + margin) * w
        lo_v, hi_v = -margin * h, (1 + margin) * h
        ok = np.isfinite(iu) & (iu >= lo_u) & (iu <= hi_u) & (iv >= lo_v) & (iv <= hi_v)
        if not ok.any():
            raise ValueError(f"camera {spec.name}: no pixel of its lens model maps to a ray")
        u0 = math.floor(float(iu[ok].min())) - 2
        v0 = math.floor(float(iv[ok].min())) - 2
        big_w = math.ceil(float(iu[ok].max())) - u0 + 3
        big_h = math.ceil(float(iv[ok].max())) - v0 + 3
        cx, cy = spec.principal_point
        # model_copy does not validate: the canvas may exceed a profile's 4096 px limit.
        self.pinhole = Camera(
            spec.model_copy(
                update=dict(
                    width=big_w,
                    height=big_h,
                    cx=cx - u0,
                    cy=cy - v0,
                    distortion_model="none",
                    distortion=[],
                )
            )
        )
        map_x = np.where(ok, iu - u0, -10.0).astype(np.float32)
        map_y = np.where(ok, iv - v0, -10.0).astype(np.float32)
        self.map1, self.map2 = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)
        # The pinhole rows each lens row reads (bilinear: the row below too).
        ys = np.where(ok, map_y, np.nan)
        with np.errstate(all="ignore"):
            self._row_lo = np.nan_to_num(np.nanmin(ys, axis=1), nan=big_h).astype(np.int64)
            self._row_hi = np.nan_to_num(np.nanmax(ys, axis=1), nan=-1).astype(np.int64) + 2
        self.size = (w, h)
        # Which pinhole pixels see no floor (a level robot): their rays point up or level.
        pc = self.pinhole
        gv, gu = np.mgrid[0:big_h, 0:big_w].astype(np.float32)
        m = pc.R_base_cam @ pc.K_inv  # pixel (u, v, 1) -> ray in the base frame
        up = m[2, 0] * gu + m[2, 1] * gv + m[2, 2]
        self.pinhole_sky = up >= -1e-9

    def pinhole_rows(self, r0: int, r1: int) -> tuple[int, int]:
        """The rows of the pinhole image that lens rows r0..r1 read (empty: lo >= hi)."""
        lo = int(max(self._row_lo[r0:r1].min(initial=1 << 30), 0))
        hi = int(min(self._row_hi[r0:r1].max(initial=-1), self.pinhole.height))
        return lo, hi

    def apply(self, pinhole_img: np.ndarray, out: np.ndarray, r0: int, r1: int) -> None:
        """Write lens rows r0..r1 of ``out`` from the pinhole image (black beyond its view)."""
        cv2.remap(
            pinhole_img,
            self.map1[r0:r1],
            self.map2[r0:r1],
            cv2.INTER_LINEAR,
            dst=out[r0:r1],
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )


_LENS_CACHE: dict[str, LensWarp] = {}


def lens_warp(camera: Camera) -> LensWarp:
    """The :class:`LensWarp` of a camera profile, built once per profile per process (a few
    hundred ms at 960x544)."""
    key = camera.spec.model_dump_json()
    warp = _LENS_CACHE.get(key)
    if warp is None:
        if len(_LENS_CACHE) > 8:
            _LENS_CACHE.clear()
        warp = _LENS_CACHE[key] = LensWarp(camera)
    return warp


def needs_lens_warp(spec: CameraSpec) -> bool:
    """Whether a profile takes the remap path (distortion, or a roll that tilts the horizon)."""
    return spec.has_distortion or spec.roll_deg != 0.0


class Renderer:
    """Renders a :class:`Scene` through a :class:`Camera` at a robot pose, with the world's
    signs and obstacles (``objects``, at the time they were last updated) when given."""

    def __init__(
        self,
        camera: Camera,
        scene: Scene,
        rng: np.random.Generator,
        objects: WorldObjects | None = None,
    ):
        self.camera = camera
        self.scene = scene
        self.rng = rng
        self.lens = lens_warp(camera) if needs_lens_warp(camera.spec) else None
        # The camera the floor and the objects are drawn through: the lens's pinhole canvas.
        geom = self.lens.pinhole if self.lens is not None else camera
        self.objects = (
            ObjectLayer(objects, geom, scene.lut) if objects is not None and objects else None
        )
        a = scene.appearance
        w, h = camera.width, camera.height
        self.first_floor_row = int(min(max(math.floor(camera.horizon_row) + 1, 0), h))
        self.texture, self.tex_to_world = scene.mip(self._mip_level())
        self.background = self._background(w, h)
        if self.lens is not None:
            pc = self.lens.pinhole
            # The wall over the whole canvas, with the same gradient down to the horizon.
            rows = max(int(min(max(math.floor(pc.horizon_row) + 1, 1), pc.height)), 1)
            g = np.linspace(0.8, 1.0, rows, dtype=np.float32)
            g = np.concatenate([g, np.ones(pc.height - rows, np.float32)])[:, None, None]
            wall = np.array(self.scene.wall_bgr, np.float32)[None, None, :] * g
            wall = np.clip(wall, 0, 255).astype(np.uint8)
            self._lens_background = np.broadcast_to(wall, (pc.height, pc.width, 3)).copy()
            self._lens_buf = np.zeros((pc.height, pc.width, 3), np.uint8)
        self.vignette = self._vignette(w, h, a.vignette) if a.vignette > 0 else None
        sigma = a.noise_std + camera.spec.noise_std
        self.noise_pos = self.noise_neg = None
        if sigma > 0:
            pad = 32
            n = rng.normal(0.0, sigma, (h + pad, w + pad, 3)).astype(np.float32)
            self.noise_pos = np.clip(n, 0, 255).astype(np.uint8)
            self.noise_neg = np.clip(-n, 0, 255).astype(np.uint8)
            self._pad = pad
        self.blur_sigma = a.blur_sigma_px + camera.spec.blur_sigma_px
        self._buf = np.empty((h, w, 3), np.uint8)

    def _mip_level(self) -> int:
        """The coarsest texture level whose texels are still no larger than one camera pixel's
        footprint across the line-follower crop's middle row (bilinear minification beyond 2:1
        aliases, and a big texture costs cache misses)."""
        cam = self.camera
        top, bottom = cam.line_crop_rows()
        mid = (top + bottom) / 2
        cx = cam.spec.principal_point[0]
        pts = cam.pixel_to_floor((0.0, 0.0, 0.0), np.array([[cx, mid], [cx + 1.0, mid]]))
        if not np.isfinite(pts).all():
            return 0
        footprint = float(np.hypot(*(pts[1] - pts[0])))
        return int(
            np.clip(math.floor(math.log2(max(footprint / self.scene.resolution, 1.0))), 0, 3)
        )

    def _background(self, w: int, h: int) -> np.ndarray:
        """Above the horizon: a wall, a little darker towards the top."""
        rows = max(self.first_floor_row, 1)
        g = np.linspace(0.8, 1.0, rows, dtype=np.float32)[:, None, None]
        wall = np.array(self.scene.wall_bgr, np.float32)[None, None, :] * g
        return np.broadcast_to(np.clip(wall, 0, 255).astype(np.uint8), (rows, w, 3)).copy()

    @staticmethod
    def _vignette(w: int, h: int, strength: float) -> np.ndarray:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        r2 = ((xx - w / 2) / (w / 2)) ** 2 + ((yy - h / 2) / (w / 2)) ** 2
        g = np.clip(1.0 - strength * r2, 0.0, 1.0)
        return np.repeat((g * 255).astype(np.uint8)[..., None], 3, axis=2)

    def render(
        self,
        pose: tuple[float, float, float],
        angular_z: float = 0.0,
        rows: tuple[int, int] | None = None,
    ) -> np.ndarray:
        """The camera image (HxWx3 uint8 BGR) at a robot pose (x m, y m, yaw rad).

        ``rows`` renders only that band of rows (the rest is left black), for consumers that
        only read the line-follower crop. ``angular_z`` (rad/s) sets the motion blur.
        """
        cam = self.camera
        h, w = cam.height, cam.width
        r0, r1 = rows if rows is not None else (0, h)
        out = self._buf
        if rows is not None:
            out[:] = 0
        if self.lens is not None:
            self._render_lens(pose, out, r0, r1)
            return self._effects(out, angular_z, r0, r1)
        top = min(self.first_floor_row, r1)
        if top > r0:
            out[r0:top] = self.background[r0:top]
        a0 = max(r0, self.first_floor_row)
        if r1 > a0:
            hmat = cam.floor_homography(pose) @ self.tex_to_world
            shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -a0], [0.0, 0.0, 1.0]])
            cv2.warpPerspective(
                self.texture,
                shift @ hmat,
                (w, r1 - a0),
                dst=out[a0:r1],
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
                borderValue=self.scene.beyond_bgr,
            )
        if self.objects is not None:
            self.objects.draw(out, pose, (r0, r1))
        return self._effects(out, angular_z, r0, r1)

    def _render_lens(self, pose: tuple[float, float, float], out: np.ndarray, r0: int, r1: int):
        """Floor, wall and objects through the lens: rendered into the pinhole canvas (only
        the rows the band reads), then remapped into rows r0..r1 of ``out``."""
        lens = self.lens
        assert lens is not None
        pc = lens.pinhole
        a0, a1 = lens.pinhole_rows(r0, r1)
        if a1 <= a0:
            out[r0:r1] = 0
            return
        canvas = self._lens_buf
        hmat = pc.floor_homography(pose) @ self.tex_to_world
        shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -a0], [0.0, 0.0, 1.0]])
        cv2.warpPerspective(
            self.texture,
            shift @ hmat,
            (pc.width, a1 - a0),
            dst=canvas[a0:a1],
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=self.scene.beyond_bgr,
        )
        # Rays at or above the horizon see the wall (the warp mirrors the floor there).
        np.copyto(
            canvas[a0:a1],
            self._lens_background[a0:a1],
            where=lens.pinhole_sky[a0:a1, :, None],
        )
        if self.objects is not None:
            self.objects.draw(canvas, pose, (a0, a1))
        lens.apply(canvas, out, r0, r1)

    def _effects(self, out: np.ndarray, angular_z: float, r0: int, r1: int) -> np.ndarray:
        """Vignetting, motion and lens blur, noise and JPEG on rows r0..r1; a copy of ``out``."""
        cam = self.camera
        w = cam.width
        band = out[r0:r1]
        if self.vignette is not None:
            cv2.multiply(band, self.vignette[r0:r1], dst=band, scale=1.0 / 255.0)
        # Motion blur along the rows while turning: the image sweeps by f * omega * exposure px.
        blur_px = int(abs(angular_z) * cam.spec.fx * self.scene.appearance.exposure_ms * 1e-3)
        if blur_px >= 2:
            cv2.blur(band, (blur_px, 1), dst=band)
        if self.blur_sigma >= 0.3:  # below that a 3x3 kernel changes almost nothing
            # OpenCV sizes the kernel at +-3 sigma; below 0.7 px a 3x3 kernel holds > 99% of it.
            k = 3 if self.blur_sigma < 0.7 else 0
            cv2.GaussianBlur(band, (k, k), self.blur_sigma, dst=band)
        if self.noise_pos is not None:
            dy, dx = (int(v) for v in self.rng.integers(0, self._pad, 2))
            cv2.add(band, self.noise_pos[dy + r0 : dy + r1, dx : dx + w], dst=band)
            cv2.subtract(band, self.noise_neg[dy + r0 : dy + r1, dx : dx + w], dst=band)
        q = self.scene.appearance.jpeg_quality
        if q is not None:
            ok, enc = cv2.imencode(".jpg", band, [cv2.IMWRITE_JPEG_QUALITY, int(q)])
            if ok:
                band[:] = cv2.imdecode(enc, cv2.IMREAD_COLOR)
        return out.copy()
