"""Drawing a world's signs and obstacles into a camera frame, and the signs' ground truth.

:class:`ObjectLayer` draws a :class:`~edgedrive.sim.objects.WorldObjects` through a
:class:`~edgedrive.camera.Camera` over a rendered floor. Every face of an object is a plane, so
its image is a homography of its texture. A face is clipped against the camera's near plane
(:data:`NEAR_M`), warped with ``cv2.warpPerspective`` into the bounding box of its image only
(never the whole frame) and composited with premultiplied alpha. Objects are drawn after the
floor, farthest first (painter's order by the distance from the camera to the object's centre;
walls are cut into pieces of at most :data:`WALL_PIECE_M` so this order holds for them too);
faces that look away from the camera are culled, so the faces of one convex object never
overlap. Colours pass through the episode's camera response (``Scene.lut``) after a simple
shading term, so a dim condition dims signs and boxes as it dims the floor.

While drawing, a sign-id buffer records which sign covers each pixel; from it the layer makes
one :class:`~edgedrive.sim.objects.SignTruth` per sign in view (its geometry only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

import cv2
import numpy as np

from edgedrive.camera import Camera
from edgedrive.sim.objects import Obstacle, PlacedSign, SignTruth, WorldObjects
from edgedrive.sim.sign_faces import draw_sign_face, legend_box

NEAR_M: Final = 0.03  # near clipping plane of the object renderer, m along the optical axis
WALL_PIECE_M: Final = 0.25  # walls are drawn in pieces no longer than this, m
CYLINDER_SIDES: Final = 16

# One light for the vertical objects: azimuth and elevation in the world frame.
LIGHT_DIR: Final = np.array(
    [
        math.cos(math.radians(50)) * math.cos(math.radians(30)),
        math.cos(math.radians(50)) * math.sin(math.radians(30)),
        math.sin(math.radians(50)),
    ]
)
_TEX_LEVELS: Final = (16, 32, 64, 128, 256)
_OCCLUDER: Final = -2  # id-buffer value of anything that is not a sign
_EMPTY: Final = -1
_NO_SHIFT: Final = np.zeros(3)


def shade(normal: np.ndarray) -> float:
    """Brightness factor of a face with a world unit ``normal``: 1 facing the light, darker
    facing away (an ambient floor keeps every face readable)."""
    return float(np.clip(0.82 + 0.25 * float(np.dot(normal, LIGHT_DIR)), 0.55, 1.05))


class _Texture:
    """A face texture at a few sizes, premultiplied BGRA uint8, made on first use."""

    def __init__(self, make):
        self._make = make  # size_px -> premultiplied BGRA (size, size, 4) uint8
        self._levels: dict[int, np.ndarray] = {}

    def get(self, footprint_px: float) -> np.ndarray:
        # The smallest level at least as large as the face's image keeps bilinear sampling
        # from aliasing when the face is far away and from blurring when it is near.
        n = next((s for s in _TEX_LEVELS if s >= footprint_px), _TEX_LEVELS[-1])
        if n not in self._levels:
            self._levels[n] = self._make(n)
        return self._levels[n]


@dataclass
class _Face:
    """A planar face. ``corners`` (N, 3) world m at the body's rest position; a textured face
    has 4 corners ordered top-left, top-right, bottom-right, bottom-left as seen from the side
    its ``normal`` points to. ``normal`` None: a billboard that always faces the camera."""

    corners: np.ndarray
    normal: np.ndarray | None
    texture: _Texture | None = None
    color: tuple[int, int, int] = (0, 0, 0)  # BGR after the camera response, flat faces
    sign: int = _OCCLUDER  # id-buffer value: the sign's index, or _OCCLUDER
    front: bool = True  # for signs: the front of the face (else its back)
    billboard_width: float = 0.0  # billboards: width (m) of the quad centred on the axis

    def __post_init__(self) -> None:
        self.center = self.corners.mean(axis=0)


@dataclass
class _Body:
    faces: list[_Face]
    center: np.ndarray  # (3,) m at the rest position
    radius: float  # bounding sphere, m
    obstacle: Obstacle | None = None
    sign: PlacedSign | None = None

    def shift(self) -> np.ndarray:
        """Translation (m) from the rest position to the current one."""
        o = self.obstacle
        if o is None or o.route is None:
            return _NO_SHIFT
        return np.array([o.x - o.x0, o.y - o.y0, 0.0])


def _premultiply(bgr: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    a = alpha.astype(np.float32) * (1.0 / 255.0)
    pm = np.clip(bgr.astype(np.float32) * a[..., None] + 0.5, 0, 255).astype(np.uint8)
    return np.dstack([pm, alpha])


class ObjectLayer:
    """Draws a :class:`WorldObjects` through a :class:`Camera` over a rendered floor.

    ``lut`` is the episode's camera response (``Scene.lut``); without it the layer can only
    compute sign ground truth (:meth:`sign_truth`), which needs no colours.
    """

    def __init__(self, objects: WorldObjects, camera: Camera, lut: np.ndarray | None = None):
        self.objects = objects
        self.camera = camera
        self.lut = lut
        w, h = camera.width, camera.height
        self._ids = np.empty((h, w), np.int16) if objects.signs else None
        self._frustum = self._frustum_planes()
        self.bodies: list[_Body] = []
        self._sign_hull: dict[str, np.ndarray] = {}
        self._legend: dict[str, np.ndarray | None] = {}
        for s in objects.signs:
            self.bodies.append(self._sign_body(s))
        for o in objects.obstacles:
            self.bodies.extend(self._obstacle_bodies(o))
        self.last_signs: list[SignTruth] = []

    # -- building faces -------------------------------------------------------------------

    def _respond(self, bgr: np.ndarray) -> np.ndarray:
        """Camera response of a BGR uint8 image (identity without a LUT)."""
        return cv2.LUT(bgr, self.lut) if self.lut is not None else bgr

    def _flat_color(self, rgb, normal: np.ndarray | None) -> tuple[int, int, int]:
        k = shade(normal) if normal is not None else 1.0
        bgr = np.clip(np.array(rgb[::-1], np.float32) * k + 0.5, 0, 255).astype(np.uint8)
        return tuple(int(v) for v in self._respond(bgr.reshape(1, 1, 3))[0, 0])

    def _sign_body(self, s: PlacedSign) -> _Body:
        sp = s.spec
        n = np.array([math.cos(s.yaw), math.sin(s.yaw), 0.0])
        # The right of a viewer in front of the face, looking along -n.
        right = np.array([-math.sin(s.yaw), math.cos(s.yaw), 0.0])
        c = np.array([s.x, s.y, sp.post_height + sp.size / 2])
        half = sp.size / 2
        up = np.array([0.0, 0.0, half])
        tl, tr = c - right * half + up, c + right * half + up
        br, bl = c + right * half - up, c - right * half - up
        name = sp.class_name
        k_front, k_back = shade(n), shade(-n)

        def front(size: int) -> np.ndarray:
            face = draw_sign_face(name, size)
            bgr = np.clip(face[..., :3].astype(np.float32) * k_front + 0.5, 0, 255)
            return _premultiply(self._respond(bgr.astype(np.uint8)), face[..., 3])

        def back(size: int) -> np.ndarray:
            alpha = cv2.flip(draw_sign_face(name, size)[..., 3], 1)
            col = np.array(sp.back_color[::-1], np.float32) * k_back
            bgr = np.broadcast_to(np.clip(col + 0.5, 0, 255).astype(np.uint8), (size, size, 3))
            return _premultiply(self._respond(np.ascontiguousarray(bgr)), alpha)

        if name not in self._sign_hull:
            a = draw_sign_face(name, 256)[..., 3]
            hull = cv2.convexHull(cv2.findNonZero((a > 127).astype(np.uint8))).reshape(-1, 2)
            self._sign_hull[name] = (hull.astype(np.float64) + 0.5) / 256.0  # face fractions
            box = legend_box(name)
            if box is None:
                self._legend[name] = None
            else:
                a0, b0, a1, b1 = box
                self._legend[name] = np.array([[a0, b0], [a1, b0], [a1, b1], [a0, b1]])
        # The post stands just behind the face, up to its centre.
        post_axis = np.array([s.x, s.y, 0.0]) - n * (sp.post_radius + 0.002)
        post = _Face(
            np.array([post_axis, post_axis + [0.0, 0.0, c[2]]]),
            None,
            color=self._flat_color(sp.post_color, None),
            billboard_width=2 * sp.post_radius,
        )
        faces = [
            post,
            _Face(np.array([tl, tr, br, bl]), n, _Texture(front), sign=s.index, front=True),
            _Face(np.array([tr, tl, bl, br]), -n, _Texture(back), sign=s.index, front=False),
        ]
        return _Body(faces, c, math.hypot(half, c[2]), sign=s)

    def _box_texture(self, o: Obstacle, normal: np.ndarray) -> _Texture:
        """Cardboard-ish: the colour with faint blotches and darker edges, shaded."""
        rng = np.random.default_rng([0xB0C5, o.index])  # its own stream: the episode's is untouched
        base = 64
        noise = cv2.resize(rng.uniform(-1, 1, (6, 6)).astype(np.float32), (base, base))
        yy, xx = np.mgrid[0:base, 0:base]
        edge = np.minimum(np.minimum(xx, base - 1 - xx), np.minimum(yy, base - 1 - yy))
        # Darker edges show a box's shape; a wall's pieces must join without seams.
        rim = 0.85 if o.kind == "box" else 1.0
        k = shade(normal) * (1.0 + (0.05 if o.kind == "box" else 0.02) * noise)
        k = k * np.where(edge < 2, rim, 1.0)
        albedo = np.array(o.color[::-1], np.float32)[None, None, :] * k[..., None]
        img = self._respond(np.clip(albedo + 0.5, 0, 255).astype(np.uint8))
        full = _premultiply(img, np.full((base, base), 255, np.uint8))

        def make(size: int) -> np.ndarray:
            return (
                full
                if size >= base
                else cv2.resize(full, (size, size), interpolation=cv2.INTER_AREA)
            )

        return _Texture(make)

    def _obstacle_bodies(self, o: Obstacle) -> list[_Body]:
        h = o.height
        if o.round:
            ang = np.linspace(0, 2 * math.pi, CYLINDER_SIDES, endpoint=False)
            ring = np.stack([o.x0 + o.radius * np.cos(ang), o.y0 + o.radius * np.sin(ang)], 1)
            faces = []
            for i in range(CYLINDER_SIDES):
                a, b = ring[i], ring[(i + 1) % CYLINDER_SIDES]
                mid = ang[i] + math.pi / CYLINDER_SIDES
                n = np.array([math.cos(mid), math.sin(mid), 0.0])
                quad = np.array([[*b, h], [*a, h], [*a, 0.0], [*b, 0.0]])
                faces.append(_Face(quad, n, color=self._flat_color(o.color, n)))
            up = np.array([0.0, 0.0, 1.0])
            top = np.column_stack([ring, np.full(CYLINDER_SIDES, h)])
            faces.append(_Face(top, up, color=self._flat_color(o.color, up)))
            return [_Body(faces, np.array([o.x0, o.y0, h / 2]), math.hypot(o.radius, h / 2), o)]
        # Boxes and walls; a long wall becomes pieces so that painter's order holds.
        pieces = max(int(math.ceil(2 * o.hx / WALL_PIECE_M)), 1) if o.kind == "wall" else 1
        ca, sa = math.cos(o.yaw), math.sin(o.yaw)
        ax, ay = np.array([ca, sa, 0.0]), np.array([-sa, ca, 0.0])
        bodies = []
        for p in range(pieces):
            lx = o.hx / pieces
            cx = -o.hx + lx * (2 * p + 1)
            c = np.array([o.x0, o.y0, 0.0]) + ax * cx
            faces = []
            # Four sides: normals +x, +y, -x, -y of the box frame; the ends between two pieces
            # of a wall are inside it.
            sides = [(ay, o.hy, lx), (-ay, o.hy, lx)]
            if p == pieces - 1:
                sides.append((ax, lx, o.hy))
            if p == 0:
                sides.append((-ax, lx, o.hy))
            for n_loc, half_n, half_t in sides:
                t_dir = np.cross([0.0, 0.0, 1.0], n_loc)  # right, seen from outside
                f_c = c + n_loc * half_n
                quad = np.array([
                    f_c - t_dir * half_t + [0, 0, h], f_c + t_dir * half_t + [0, 0, h],
                    f_c + t_dir * half_t, f_c - t_dir * half_t,
                ])  # fmt: skip
                faces.append(_Face(quad, n_loc, self._box_texture(o, n_loc)))
            up = np.array([0.0, 0.0, 1.0])
            top = np.array([
                c + ax * lx + ay * o.hy, c - ax * lx + ay * o.hy,
                c - ax * lx - ay * o.hy, c + ax * lx - ay * o.hy,
            ]) + [0, 0, h]  # fmt: skip
            faces.append(_Face(top, up, self._box_texture(o, up)))
            bodies.append(_Body(faces, c + [0, 0, h / 2], math.sqrt(lx**2 + o.hy**2 + h**2 / 4), o))
        return bodies

    def _frustum_planes(self) -> np.ndarray:
        """Inward normals (4, 3) of the side planes of the view frustum, optical frame."""
        w, h = self.camera.width, self.camera.height
        corners = np.array(
            [[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1], [-0.5, h - 0.5, 1]]
        )
        rays = corners @ self.camera.K_inv.T
        n = np.cross(rays, np.roll(rays, -1, axis=0))
        n *= np.sign(n @ np.array([0.0, 0.0, 1.0]))[:, None]
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    # -- drawing ---------------------------------------------------------------------------

    def sign_truth(self, pose: tuple[float, float, float]) -> list[SignTruth]:
        """Sign ground truth at a robot pose without drawing colours (for a simulator that
        renders only some rows, or nothing)."""
        return self.draw(None, pose)

    def draw(
        self,
        out: np.ndarray | None,
        pose: tuple[float, float, float],
        rows: tuple[int, int] | None = None,
    ) -> list[SignTruth]:
        """Draw the objects over ``out`` (HxWx3 uint8 BGR, modified in place) within ``rows``.

        Returns the sign ground truth when it could be computed (the whole frame was drawn or
        ``out`` is None: no colours, ids only), else an empty list.
        """
        cam = self.camera
        h = cam.height
        r0, r1 = rows if rows is not None else (0, h)
        full = (r0, r1) == (0, h)
        ids = self._ids if full else None
        if out is None:
            r0, r1 = 0, h
            ids = self._ids
        r, t = cam.world_to_camera(pose)
        cam_w = -r.T @ t
        order = []
        for k, b in enumerate(self.bodies):
            sh = b.shift()
            pc = r @ (b.center + sh) + t
            if pc[2] < NEAR_M - b.radius or (self._frustum @ pc < -b.radius).any():
                continue
            order.append((-float(np.hypot(*(b.center[:2] + sh[:2] - cam_w[:2]))), k, b, sh))
        order.sort(key=lambda e: (e[0], e[1]))
        first_sign = next((i for i, e in enumerate(order) if e[2].sign is not None), None)
        if ids is not None and first_sign is None:
            ids = None  # no sign in view: nothing to account for
            self.last_signs = []
            if out is None:
                return []
        if out is None:
            # Without colours, what lies behind the farthest sign cannot hide any sign.
            order = order[first_sign:]
        if ids is not None:
            ids.fill(_EMPTY)
        records: dict[int, dict] = {}
        for _, _, body, sh in order:
            faces = body.faces
            if body.sign is not None:
                # Seen from the front the post is behind the face; from behind, in front.
                n = body.faces[1].normal
                if float(n @ (cam_w - body.center)) < 0:  # type: ignore[operator]
                    faces = [faces[2], faces[0]]
                else:
                    faces = [faces[0], faces[1]]
            for f in faces:
                self._draw_face(out, ids, f, sh, r, t, cam_w, r0, r1, records)
        if ids is None:
            self.last_signs = []
            return []
        self.last_signs = self._truths(records, ids, r, t, cam_w)
        return self.last_signs

    def _draw_face(self, out, ids, f: _Face, sh, r, t, cam_w, r0, r1, records) -> None:
        cam = self.camera
        w = cam.width
        corners = f.corners + sh
        if f.normal is None:
            # Billboard: a vertical quad about its axis, turned to face the camera.
            a, b = corners
            d = cam_w[:2] - a[:2]
            nd = math.hypot(*d)
            if nd < 1e-6:
                return
            side = np.array([-d[1], d[0], 0.0]) / nd * (f.billboard_width / 2)
            corners = np.array([b + side, b - side, a - side, a + side])
        elif float(f.normal @ (cam_w - f.center - sh)) <= 1e-9:
            return  # looks away from the camera
        pc = corners @ r.T + t
        clipped = _clip_near(pc)
        if clipped is None:
            return
        poly_c, was_clipped = clipped
        K = cam.K
        uv = np.column_stack(
            [
                K[0, 0] * poly_c[:, 0] / poly_c[:, 2] + K[0, 2],
                K[1, 1] * poly_c[:, 1] / poly_c[:, 2] + K[1, 2],
            ]
        )
        x0, y0 = max(int(math.floor(uv[:, 0].min())), 0), max(int(math.floor(uv[:, 1].min())), r0)
        x1, y1 = (
            min(int(math.ceil(uv[:, 0].max())) + 1, w),
            min(int(math.ceil(uv[:, 1].max())) + 1, r1),
        )
        if x1 <= x0 or y1 <= y0:
            return
        rw, rh = x1 - x0, y1 - y0
        poly_roi = np.round((uv - (x0, y0)) * 16).astype(np.int32)
        if f.texture is None:
            if out is not None:
                cv2.fillConvexPoly(out[y0:y1, x0:x1], poly_roi, f.color, cv2.LINE_8, 4)
            if ids is not None:
                cv2.fillConvexPoly(ids[y0:y1, x0:x1], poly_roi, f.sign, cv2.LINE_8, 4)
            return
        # Texture pixel (col, row) -> face fractions (a, b) -> world -> image.
        p0, e1, e2 = corners[0], corners[1] - corners[0], corners[3] - corners[0]
        plane = np.column_stack([r @ e1, r @ e2, r @ p0 + t])
        h_face = cam.K @ plane  # (a, b, 1) -> image
        if was_clipped:
            span = float(max(rw, rh))  # the face is at least this large in the image
        else:
            span = max(float(np.hypot(*(uv[1] - uv[0]))), float(np.hypot(*(uv[3] - uv[0]))))
        tex = f.texture.get(span)
        n = tex.shape[0]
        to_frac = np.array([[1.0 / n, 0.0, 0.5 / n], [0.0, 1.0 / n, 0.5 / n], [0.0, 0.0, 1.0]])
        shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]])
        hm = shift @ h_face @ to_frac
        src = tex if out is not None else np.ascontiguousarray(tex[..., 3])
        warped = cv2.warpPerspective(
            src, hm, (rw, rh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        alpha = warped[..., 3] if out is not None else warped
        if was_clipped:
            # Pixels outside the part in front of the near plane would sample the face's
            # mirror image behind the camera: mask them out.
            m = np.zeros((rh, rw), np.uint8)
            cv2.fillConvexPoly(m, poly_roi, 255, cv2.LINE_8, 4)
            alpha = cv2.bitwise_and(alpha, m)
            if out is not None:
                warped = cv2.bitwise_and(warped, np.dstack([m] * 4))
        if out is not None:
            # Premultiplied "over": roi * (1 - alpha) + colour, in 8 bits.
            roi = out[y0:y1, x0:x1]
            keep = cv2.merge([cv2.bitwise_not(alpha)] * 3)
            cv2.multiply(roi, keep, dst=roi, scale=1.0 / 255.0)
            cv2.add(roi, warped[..., :3], dst=roi)
        if ids is not None:
            inside = alpha > 127
            ids[y0:y1, x0:x1][inside] = f.sign
            if f.sign >= 0:
                # What the truth needs: the shape's pixels had nothing been drawn over them.
                records[f.sign] = {
                    "face": f,
                    "sh": sh,
                    "roi": (x0, y0, x1, y1),
                    "alone": int(np.count_nonzero(inside)),
                    "uv": uv,
                    "clipped": was_clipped,
                    "h_face": h_face,
                }

    def _truths(self, records, ids, r, t, cam_w) -> list[SignTruth]:
        cam = self.camera
        w, h = cam.width, cam.height
        out = []
        image_rect = np.array(
            [[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], np.float32
        )
        for idx in sorted(records):
            rec = records[idx]
            ps = self.objects.signs[idx]
            f: _Face = rec["face"]
            x0, y0, x1, y1 = rec["roi"]
            visible = int(np.count_nonzero(ids[y0:y1, x0:x1] == idx))
            uv = rec["uv"]
            if rec["clipped"]:
                pts = uv
            else:
                hull = self._sign_hull[ps.spec.class_name]
                if not f.front:
                    hull = np.column_stack([1.0 - hull[:, 0], hull[:, 1]])
                q = np.column_stack([hull, np.ones(len(hull))]) @ rec["h_face"].T
                pts = q[:, :2] / q[:, 2:3]
            bx0, by0 = np.clip(pts.min(axis=0) + 0.5, 0, (w, h))
            bx1, by1 = np.clip(pts.max(axis=0) + 0.5, 0, (w, h))
            quad_area = abs(cv2.contourArea(uv.astype(np.float32)))
            inter, _ = cv2.intersectConvexConvex(uv.astype(np.float32), image_rect)
            in_image = min(inter / quad_area, 1.0) if quad_area > 0 else 0.0
            frac = visible / rec["alone"] * in_image if rec["alone"] > 0 else 0.0
            legend = self._legend[ps.spec.class_name]
            legend_frac = (
                None
                if legend is None or rec["clipped"] or not f.front
                else _region_visible(legend, rec["h_face"], ids, idx, image_rect)
            )
            centre = f.corners.mean(axis=0) + rec["sh"]
            to_cam = cam_w - centre
            dist = float(np.linalg.norm(to_cam))
            n = f.normal if f.front else -f.normal  # the face's own (front) normal
            cos_v = float(n @ to_cam) / max(dist, 1e-9)
            view = math.degrees(math.acos(float(np.clip(abs(cos_v), 0.0, 1.0))))
            facing = cos_v > 0
            box = (float(bx0), float(by0), float(bx1), float(by1))
            out.append(
                SignTruth(
                    index=idx,
                    class_id=ps.class_id,
                    class_name=ps.spec.class_name,
                    box_xyxy=box,
                    visible_fraction=float(min(frac, 1.0)),
                    distance_m=dist,
                    depth_m=float((r @ centre + t)[2]),
                    facing=facing,
                    view_angle_deg=view if facing else 180.0 - view,
                    truncated=in_image < 1.0 - 1e-6,
                    legend_visible_fraction=legend_frac,
                )
            )
        return out


def _region_visible(
    quad: np.ndarray, h_face: np.ndarray, ids: np.ndarray, idx: int, image_rect: np.ndarray
) -> float:
    """Visible share (0..1) of a face region: ``quad`` (4, 2) in face fractions, ``h_face`` the
    face-fraction-to-image homography, ``ids`` the frame's sign-id buffer, ``idx`` the sign.

    The part inside the image (exact polygon clipping) times the share of its pixels inside
    the image that show this sign (nothing nearer drawn over them)."""
    q = np.column_stack([quad, np.ones(4)]) @ h_face.T
    poly = (q[:, :2] / q[:, 2:3]).astype(np.float32)
    area = abs(cv2.contourArea(poly))
    inter, _ = cv2.intersectConvexConvex(poly, image_rect)
    if area <= 0 or inter <= 0:
        return 0.0
    in_image = min(inter / area, 1.0)
    h, w = ids.shape
    x0, y0 = max(int(math.floor(poly[:, 0].min())), 0), max(int(math.floor(poly[:, 1].min())), 0)
    x1 = min(int(math.ceil(poly[:, 0].max())) + 1, w)
    y1 = min(int(math.ceil(poly[:, 1].max())) + 1, h)
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, np.round((poly - (x0, y0)) * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    inside = mask.astype(bool)
    n_in = int(np.count_nonzero(inside))
    if n_in == 0:  # thinner than a pixel row or column: no pixel centre to test
        return in_image
    seen = int(np.count_nonzero(ids[y0:y1, x0:x1][inside] == idx))
    return in_image * seen / n_in


def _clip_near(pc: np.ndarray) -> tuple[np.ndarray, bool] | None:
    """Clip a polygon (N, 3), optical frame, to z >= NEAR_M: (polygon, clipped) or None."""
    z = pc[:, 2]
    front = z >= NEAR_M
    if front.all():
        return pc, False
    if not front.any():
        return None
    out = []
    n = len(pc)
    for i in range(n):
        a, b = pc[i], pc[(i + 1) % n]
        if front[i]:
            out.append(a)
        if front[i] != front[(i + 1) % n]:
            out.append(a + (NEAR_M - a[2]) / (b[2] - a[2]) * (b - a))
    return (np.array(out), True) if len(out) >= 3 else None
