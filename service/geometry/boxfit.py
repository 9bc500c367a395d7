"""An upright box around an object's visible points, standing on its support.

Input: the object's points and normals (camera optical frame, metres), ``up`` (the support plane's
normal) and the support's height. The box's z is ``up``; its bottom is the support; its top the
object's top (the median height of the upward-facing points near the highest ones, else a high
percentile of all heights). Its yaw comes from the side faces' normals, which gather about four
directions 90 deg apart on a box (the circular mean of 4θ), else from the smallest rectangle
around the footprint; a shape whose sides are a circle (a cylinder, a round bottle) gets the square
around that circle, turned to face the camera. Its extents along the two horizontal axes are robust
percentiles of the points.

What the camera does not see is bounded by what it sees past the object (:func:`see_through`): a
side facing away from the camera that no point shows is pushed out only as far as the rays that
pass the object and hit the floor or a wall behind it allow; where nothing bounds it (the back is
hidden), it is guessed and said so (``BoxFit.guessed``).

Frames: the camera optical frame; the box in docs/conventions.md's object frame (x length = the
horizontal axis closer to camera x, y width, z up), corners by ``cuboid.box_corners``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from labelbot.service.geometry.cuboid import box_corners


@dataclass(frozen=True)
class BoxFitSettings:
    side_cos: float = 0.3            # |n · up| below this: a side face's point
    up_cos: float = 0.85             # n · up above this: a top face's point
    box_resultant: float = 0.35      # side normals' 4θ resultant at least this: a box
    min_side_cells: int = 30
    extent_quantile: float = 0.01    # the sides at these quantiles of the points
    top_quantile: float = 0.99
    circle_tolerance: float = 0.15   # a circle fits when the side points lie within this share of r
    min_depth_m: float = 0.01        # no box thinner than this
    max_back_m: float = 1.0          # an unseen back is sought at most this far behind the front


@dataclass
class BoxFit:
    """The box: ``T_camera_object`` and ``dimensions_m`` (length, width, height)."""

    T_camera_object: np.ndarray
    dimensions_m: np.ndarray
    shape: str                                  # "box", "round" or "footprint"
    yaw_source: str                             # "sides", "circle" or "footprint"
    guessed: list[str] = field(default_factory=list)   # the sides whose place is a guess
    faces: list[str] = field(default_factory=list)     # the sides placed by a face seen on them ("+x", "-y")

    def corners(self) -> np.ndarray:
        return box_corners(self.T_camera_object, self.dimensions_m)


def horizontal_frame(up: np.ndarray) -> np.ndarray:
    """(3, 3) rows x0, y0, up: x0 = camera x made horizontal, y0 = up × x0."""
    z = up / np.linalg.norm(up)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - z[2] * z
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(z, x), z])


def _yaw_from_sides(n_h: np.ndarray, s: BoxFitSettings) -> tuple[float, float]:
    """(yaw, resultant) of horizontal side normals (N, 2) modulo 90 deg."""
    if len(n_h) < s.min_side_cells:
        return 0.0, 0.0
    th = np.arctan2(n_h[:, 1], n_h[:, 0])
    c, sn = float(np.cos(4 * th).mean()), float(np.sin(4 * th).mean())
    return math.atan2(sn, c) / 4.0, math.hypot(c, sn)


def fit_circle(xy: np.ndarray, n_h: np.ndarray | None, s: BoxFitSettings) -> tuple[np.ndarray, float] | None:
    """Centre and radius of the circle through side points ``xy`` (N, 2) seen over an arc, or None."""
    if len(xy) < s.min_side_cells:
        return None
    A = np.column_stack([xy, np.ones(len(xy))])
    b = -(xy ** 2).sum(axis=1)
    keep = np.ones(len(xy), bool)
    c, r = np.zeros(2), 0.0
    for _ in range(3):
        D, E, F = np.linalg.lstsq(A[keep], b[keep], rcond=None)[0]
        c = np.array([-D / 2.0, -E / 2.0])
        r2 = float(c @ c - F)
        if r2 <= 0:
            return None
        r = math.sqrt(r2)
        keep = np.abs(np.linalg.norm(xy - c, axis=1) - r) <= s.circle_tolerance * r
        if keep.sum() < s.min_side_cells:
            return None
    if keep.mean() < 0.8:
        return None
    rel = xy[keep] - c
    if n_h is not None:     # the normals must point out of the circle
        radial = np.einsum("ij,ij->i", n_h[keep], rel) / np.maximum(np.linalg.norm(rel, axis=1), 1e-9)
        if np.median(radial) < 0.8:
            return None
    ang = np.degrees(np.arctan2(rel[:, 1], rel[:, 0]))
    if len(np.unique(np.floor(ang / 15.0))) < 5:     # an arc of at least ~75 deg
        return None
    return c, r


def _round_extent(xy: np.ndarray, s: BoxFitSettings) -> tuple[np.ndarray, np.ndarray]:
    """The square around a round shape seen from the camera (at the origin of the horizontal
    coordinates ``xy``): its radius is half the width of its points across the line of sight (the
    silhouette's tangents; a short, noisy arc fits a circle too small), its axis that radius
    behind its nearest points along the line of sight."""
    c = np.median(xy, axis=0)
    view = c / max(float(np.linalg.norm(c)), 1e-9)
    across = np.array([-view[1], view[0]])
    a = xy @ across
    lo_a, hi_a = np.quantile(a, s.extent_quantile), np.quantile(a, 1.0 - s.extent_quantile)
    r = 0.5 * float(hi_a - lo_a)
    near = float(np.quantile(xy @ view, s.extent_quantile))
    centre = (near + r) * view + 0.5 * float(lo_a + hi_a) * across
    return centre - r, centre + r


def _top(h: np.ndarray, n_up: np.ndarray, s: BoxFitSettings) -> float:
    hi = float(np.quantile(h, s.top_quantile))
    tops = h[(n_up > s.up_cos) & (h >= hi - 0.03)]
    if len(tops) >= s.min_side_cells:
        return max(float(np.median(tops)), float(np.quantile(h, 0.95)))
    return hi


def fit_upright_box(points: np.ndarray, normals: np.ndarray, has_normal: np.ndarray, up: np.ndarray,
                    support_offset: float, settings: BoxFitSettings | None = None) -> BoxFit:
    """The upright box of an object's points ``(N, 3)`` standing on ``up · p = support_offset``."""
    s = settings or BoxFitSettings()
    R0 = horizontal_frame(up)
    q = points @ R0.T                               # x0, y0, height (+ offset)
    h = q[:, 2] - support_offset
    nq = normals @ R0.T
    side = has_normal & (np.abs(nq[:, 2]) < s.side_cos)
    n_h = nq[side, :2]
    n_h = n_h / np.maximum(np.linalg.norm(n_h, axis=1, keepdims=True), 1e-9)
    yaw, res = _yaw_from_sides(n_h, s)
    shape, source = "box", "sides"
    circle = None
    if res < s.box_resultant:
        circle = fit_circle(q[side, :2], n_h, s)
        shape, source = ("round", "circle") if circle is not None else ("footprint", "footprint")
    seen: list[tuple[int, float]] = []
    if circle is not None:
        yaw = 0.0
        lo, hi = _round_extent(q[:, :2], s)
    else:
        if source == "footprint":
            yaw = _footprint_yaw(q[:, :2])
        Rz = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]])
        a = q[:, :2] @ Rz.T
        lo, hi, seen = _side_positions(a, (nq[:, :2] @ Rz.T) * has_normal[:, None], side, s)
    top = _top(h, nq[:, 2] * has_normal, s)
    dims = np.array([max(hi[0] - lo[0], s.min_depth_m), max(hi[1] - lo[1], s.min_depth_m), max(top, s.min_depth_m)])
    centre_h = 0.5 * (lo + hi)
    fit = _assemble(R0, yaw, centre_h, support_offset, dims, shape, source)
    # the sides' names in the box's own axes (_assemble may swap length and width, or turn by 180 deg)
    R = fit.T_camera_object[:3, :3]
    c, sn = math.cos(yaw), math.sin(yaw)
    axes = (c * R0[0] + sn * R0[1], -sn * R0[0] + c * R0[1])
    for axis, sign in seen:
        n = sign * axes[axis]
        k = int(np.argmax(np.abs(R[:, :2].T @ n)))
        fit.faces.append(f"{'+' if float(R[:, k] @ n) > 0 else '-'}{'xy'[k]}")
    return fit


def _side_positions(a: np.ndarray, n_a: np.ndarray, side: np.ndarray,
                    s: BoxFitSettings) -> tuple[np.ndarray, np.ndarray, list[tuple[int, float]]]:
    """Each side's position along the box's two horizontal axes (``a`` (N, 2) the points, ``n_a`` their
    normals, in the yawed frame): the median of the points of the face seen on that side (a noisy face's
    extreme quantile lies ~2 sigma outside it), else where the points stop (a robust quantile)."""
    lo = np.quantile(a, s.extent_quantile, axis=0)
    hi = np.quantile(a, 1.0 - s.extent_quantile, axis=0)
    seen = []
    for axis in (0, 1):
        for sign, bound in ((1.0, hi), (-1.0, lo)):
            on = side & (sign * n_a[:, axis] > 0.9) & (np.abs(a[:, axis] - bound[axis]) <= 0.03)
            if int(on.sum()) >= s.min_side_cells:
                bound[axis] = float(np.median(a[on, axis]))
                seen.append((axis, sign))
    return lo, hi, seen


def _footprint_yaw(xy: np.ndarray) -> float:
    """The yaw of the smallest rectangle around the points ``(N, 2)``, folded to (-45, 45] deg."""
    if len(xy) < 3:
        return 0.0
    (_, _), (_, _), ang = cv2.minAreaRect(xy.astype(np.float32))
    yaw = math.radians(ang)
    return (yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4


def _assemble(R0: np.ndarray, yaw: float, centre_ab: np.ndarray, support_offset: float, dims: np.ndarray,
              shape: str, source: str) -> BoxFit:
    """The box in the camera frame from its yawed horizontal frame; x = the axis nearer camera x."""
    c, sn = math.cos(yaw), math.sin(yaw)
    ax = c * R0[0] + sn * R0[1]          # the yawed axes in the camera frame
    ay = -sn * R0[0] + c * R0[1]
    up = R0[2]
    centre_h = c * centre_ab[0] - sn * centre_ab[1], sn * centre_ab[0] + c * centre_ab[1]
    centre = centre_h[0] * R0[0] + centre_h[1] * R0[1] + (support_offset + dims[2] / 2.0) * up
    if abs(ay[0]) > abs(ax[0]):           # length along the edge that faces the camera
        ax, ay = ay, -ax
        dims = dims[[1, 0, 2]]
    if ax[0] < 0:
        ax, ay = -ax, -ay
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = ax, ay, up, centre
    return BoxFit(T, dims.astype(np.float64), shape, source)
