"""A guide-line path: waypoints smoothed into a dense polyline with arc length.

Coordinates are world metres (x, y on the floor). The path is smoothed with a centripetal
Catmull-Rom spline through the waypoints (it passes through every waypoint and does not
overshoot on uneven spacing), then resampled uniformly in arc length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _catmull_rom(points: np.ndarray, closed: bool, samples_per_segment: int) -> np.ndarray:
    """Centripetal Catmull-Rom through ``points`` (N, 2); returns a dense (M, 2) polyline."""
    p = np.asarray(points, dtype=np.float64)
    if closed:
        ext = np.vstack([p[-1], p, p[0], p[1]])
    else:
        # Mirror the end points so the curve starts and ends at the first and last waypoint.
        ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    n_seg = len(p) if closed else len(p) - 1
    u = np.linspace(0.0, 1.0, samples_per_segment, endpoint=False)[:, None]
    for i in range(n_seg):
        p0, p1, p2, p3 = ext[i], ext[i + 1], ext[i + 2], ext[i + 3]
        t0 = 0.0
        t1 = t0 + max(np.linalg.norm(p1 - p0) ** 0.5, 1e-6)
        t2 = t1 + max(np.linalg.norm(p2 - p1) ** 0.5, 1e-6)
        t3 = t2 + max(np.linalg.norm(p3 - p2) ** 0.5, 1e-6)
        t = t1 + u * (t2 - t1)
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        out.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    if not closed:
        out.append(p[-1][None, :])
    return np.vstack(out)


@dataclass(frozen=True)
class Projection:
    """The closest point of the path to a query point."""

    s: float  # arc length of the closest point, m (wrapped into [0, length) on closed paths)
    point: np.ndarray  # (2,) world m
    tangent_yaw: float  # rad, direction of travel at that point
    signed_distance: float  # m; > 0 when the query point is left of the path (REP 103)
    index: int  # segment index


class Path:
    """A smoothed guide-line centreline, resampled every ``spacing`` metres."""

    def __init__(self, waypoints: np.ndarray | list, closed: bool, spacing: float = 0.005):
        wp = np.asarray(waypoints, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 2 or len(wp) < 2:
            raise ValueError("path waypoints must be a list of at least 2 [x, y] points")
        self.closed = closed
        dense = _catmull_rom(wp, closed, samples_per_segment=64) if len(wp) >= 3 else wp
        # Resample uniformly in arc length.
        seg = np.diff(np.vstack([dense, dense[:1]]) if closed else dense, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        self.length = float(cum[-1])
        n = max(int(np.ceil(self.length / spacing)), 2)
        s = np.linspace(0.0, self.length, n, endpoint=not closed)
        closed_pts = np.vstack([dense, dense[:1]]) if closed else dense
        x = np.interp(s, cum, closed_pts[:, 0])
        y = np.interp(s, cum, closed_pts[:, 1])
        self.points = np.stack([x, y], axis=1)
        self.s = s
        nxt = (
            np.roll(self.points, -1, axis=0)
            if closed
            else np.vstack([self.points[1:], self.points[-1:]])
        )
        d = nxt - self.points
        if not closed:
            d[-1] = self.points[-1] - self.points[-2]
        self.yaw = np.arctan2(d[:, 1], d[:, 0])
        self.curvature = self._curvature()
        self.waypoints = wp
        # Point lookups interpolate over these; on a closed path the first point repeats at the end.
        self._interp_pts = np.vstack([self.points, self.points[:1]]) if closed else self.points
        self._interp_s = np.append(self.s, self.length) if closed else self.s
        self._step = self.length / (len(self.points) if closed else len(self.points) - 1)

    def _curvature(self) -> np.ndarray:
        """Signed curvature (1/m, > 0 turning left) from the change of heading per metre."""
        dyaw = np.diff(np.unwrap(self.yaw))
        ds = self.length / len(self.points) if self.closed else np.diff(self.s)
        k = dyaw / ds
        k = (
            np.append(k, k[-1] if not self.closed else dyaw[0] / ds)
            if not self.closed
            else np.append(k, (np.angle(np.exp(1j * (self.yaw[0] - self.yaw[-1]))) / ds))
        )
        # Smooth over ~5 cm so the resampling noise does not show.
        w = max(int(0.05 / (self.length / len(self.points))), 1)
        kernel = np.ones(w) / w
        if self.closed:
            k = np.convolve(np.concatenate([k[-w:], k, k[:w]]), kernel, mode="same")[w:-w]
        else:
            k = np.convolve(k, kernel, mode="same")
        return k

    def wrap_s(self, s: float) -> float:
        return float(s % self.length) if self.closed else float(np.clip(s, 0.0, self.length))

    def point_at(self, s: float) -> np.ndarray:
        """The centreline point at arc length ``s`` (m), wrapped on closed paths."""
        s = self.wrap_s(s)
        pts, ss = self._interp_pts, self._interp_s
        return np.array([np.interp(s, ss, pts[:, 0]), np.interp(s, ss, pts[:, 1])])

    def _index(self, s: float) -> int:
        return min(int(round(self.wrap_s(s) / self._step)), len(self.points) - 1)

    def yaw_at(self, s: float) -> float:
        return float(self.yaw[self._index(s)])

    def curvature_at(self, s: float) -> float:
        return float(self.curvature[self._index(s)])

    def project(
        self, xy: np.ndarray | tuple, near_s: float | None = None, window: float = 0.6
    ) -> Projection:
        """Closest point on the path to ``xy``.

        With ``near_s``, only the stretch within ``window`` m of it is searched, so at a crossing
        (figure-eight) the projection stays on the branch being driven.
        """
        q = np.asarray(xy, dtype=np.float64)
        pts = self.points
        n = len(pts)
        if near_s is not None:
            step = self._step
            c = int(round(self.wrap_s(near_s) / step))
            h = int(window / step) + 1
            idx = np.arange(c - h, c + h + 1)
            idx = idx % n if self.closed else idx[(idx >= 0) & (idx < n)]
        else:
            idx = np.arange(n)
        if not self.closed:
            idx = idx[idx < n - 1]
        a = pts[idx]
        b = pts[(idx + 1) % n]
        ab = b - a
        denom = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        t = np.clip(np.einsum("ij,ij->i", q - a, ab) / denom, 0.0, 1.0)
        proj = a + t[:, None] * ab
        d2 = np.einsum("ij,ij->i", q - proj, q - proj)
        k = int(np.argmin(d2))
        i = int(idx[k])
        seg_len = float(np.sqrt(denom[k]))
        s = self.s[i] + t[k] * seg_len
        tangent = float(np.arctan2(ab[k, 1], ab[k, 0]))
        rel = q - proj[k]
        cross = np.cos(tangent) * rel[1] - np.sin(tangent) * rel[0]
        return Projection(
            s=self.wrap_s(s),
            point=proj[k],
            tangent_yaw=tangent,
            signed_distance=float(np.copysign(np.sqrt(d2[k]), cross)),
            index=i,
        )

    def window(self, s0: float, behind: float, ahead: float) -> tuple[np.ndarray, np.ndarray]:
        """Points and their forward arc distance from ``s0``, for the stretch [s0-behind, s0+ahead]."""
        step = self._step
        c = int(round(self.wrap_s(s0) / step))
        lo, hi = c - int(behind / step), c + int(ahead / step)
        idx = np.arange(lo, hi + 1)
        if self.closed:
            ds = (idx - c) * step
            idx = idx % len(self.points)
        else:
            keep = (idx >= 0) & (idx < len(self.points))
            idx = idx[keep]
            ds = (idx - c) * step
        return self.points[idx], ds
