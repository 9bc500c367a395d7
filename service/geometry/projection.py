"""Project a 3D box into the image (near-plane clipping, distortion-aware 2D box) and its visibility.

Corners are camera-frame points ``(8, 3)`` in metres in the order of docs/conventions.md; pixels
(u, v) with the centre of the top-left pixel at (0, 0). The image covers u in [-0.5, W-0.5],
v in [-0.5, H-0.5].
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.lens import distort_normalized, project_points, undistort_pixels
from labelbot.wire.types import CameraIntrinsics

EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4),
         (0, 4), (1, 5), (2, 6), (3, 7))
# Faces as corner quadruples (a, b, c, d) going around; used for visibility sampling.
FACES = ((0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))


# A straight piece of a drawn edge: ((u0, v0), (u1, v1)) pixels.
Segment2D = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class BoxProjection:
    """The box in the image. ``box_2d_px`` is [x_min, y_min, x_max, y_max] clipped to the image, or None.

    ``truncation`` is the fraction of the unclipped 2D box area outside the image (0..1);
    ``edges_px`` are short straight pieces of the near-plane-clipped edges (curved under distortion).
    """

    corners_px: np.ndarray
    box_2d_px: list[float] | None
    truncation: float
    in_front: np.ndarray
    edges_px: list[Segment2D] = field(default_factory=list)


_RADIUS_CACHE: dict[tuple, float] = {}


def _max_valid_radius(intr: CameraIntrinsics) -> float:
    """A normalised radius beyond which the distortion polynomial is not trusted.

    1.5× the radius of the undistorted image corners; points further out are outside the image,
    so they are pulled in along their direction to that radius before distorting (keeps them
    outside the image instead of letting the rational polynomial fold them back in).
    """
    key = (intr.width, intr.height, intr.K.tobytes(), intr.distortion.tobytes())
    if key not in _RADIUS_CACHE:
        w, h = intr.width - 0.5, intr.height - 0.5
        corners = np.array([[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]])
        _RADIUS_CACHE[key] = 1.5 * float(np.max(np.linalg.norm(undistort_pixels(corners, intr), axis=1)))
    return _RADIUS_CACHE[key]


def _project_clamped(points_cam: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Like project_points (all z > 0 here) but safe for points far outside the field of view."""
    if not np.any(intr.distortion):
        return project_points(points_cam, intr)
    xy = points_cam[:, :2] / points_cam[:, 2:3]
    r = np.linalg.norm(xy, axis=1)
    r_max = _max_valid_radius(intr)
    far = r > r_max
    xy[far] *= (r_max / r[far])[:, None]
    xyd = distort_normalized(xy, intr.distortion)
    K = intr.K
    u = K[0, 0] * xyd[:, 0] + K[0, 1] * xyd[:, 1] + K[0, 2]
    v = K[1, 1] * xyd[:, 1] + K[1, 2]
    return np.stack([u, v], axis=1)


def _clip_segment(a: np.ndarray, b: np.ndarray, near_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The part of segment a→b with z ≥ near_m, or None."""
    za, zb = a[2], b[2]
    if za < near_m and zb < near_m:
        return None
    if za >= near_m and zb >= near_m:
        return a, b
    s = (near_m - za) / (zb - za)
    cut = a + s * (b - a)
    cut[2] = near_m
    return (cut, b) if za < near_m else (a, cut)


def _camera_inside(corners: np.ndarray) -> bool:
    """True when the camera origin lies inside the parallelepiped spanned at corner 0."""
    A = np.column_stack([corners[1] - corners[0], corners[3] - corners[0], corners[4] - corners[0]])
    if abs(np.linalg.det(A)) < 1e-15:
        return False
    s = np.linalg.solve(A, -corners[0])
    return bool(np.all((s > 0) & (s < 1)))


def project_box(corners_cam: np.ndarray, intr: CameraIntrinsics, near_m: float = 0.1,
                samples_per_edge: int = 8) -> BoxProjection:
    """Project the 8 corners and the 12 edges (clipped at z = near_m, sampled for distortion)."""
    c = np.asarray(corners_cam, dtype=np.float64)
    if c.shape != (8, 3) or not np.all(np.isfinite(c)):
        raise ValueError(f"corners_cam must be 8 finite 3D points (8, 3), got shape {c.shape}")
    if near_m <= 0:
        raise ValueError(f"near_m must be positive, got {near_m}")
    n_s = max(2, int(samples_per_edge))
    in_front = c[:, 2] >= near_m
    corners_px = np.full((8, 2), np.nan)
    if np.any(in_front):
        corners_px[in_front] = _project_clamped(c[in_front], intr)

    t = np.linspace(0.0, 1.0, n_s)[:, None]
    edges_px: list[Segment2D] = []
    all_px = []
    for i, j in EDGES:
        seg = _clip_segment(c[i], c[j], near_m)
        if seg is None:
            continue
        pts = seg[0] + t * (seg[1] - seg[0])
        px = _project_clamped(pts, intr)
        all_px.append(px)
        edges_px.extend(((float(px[k, 0]), float(px[k, 1])), (float(px[k + 1, 0]), float(px[k + 1, 1])))
                        for k in range(n_s - 1))

    x0, y0, x1, y1 = -0.5, -0.5, intr.width - 0.5, intr.height - 0.5
    if _camera_inside(c):
        return BoxProjection(corners_px, [x0, y0, x1, y1], 0.0, in_front, edges_px)
    if not all_px:
        return BoxProjection(corners_px, None, 1.0, in_front, edges_px)
    pts = np.vstack(all_px)
    bx0, by0 = pts.min(axis=0)
    bx1, by1 = pts.max(axis=0)
    cx0, cy0, cx1, cy1 = max(bx0, x0), max(by0, y0), min(bx1, x1), min(by1, y1)
    if cx1 <= cx0 or cy1 <= cy0:
        return BoxProjection(corners_px, None, 1.0, in_front, edges_px)
    area = (bx1 - bx0) * (by1 - by0)
    inside = (cx1 - cx0) * (cy1 - cy0)
    truncation = float(np.clip(1.0 - inside / area, 0.0, 1.0)) if area > 0 else 0.0
    return BoxProjection(corners_px, [float(cx0), float(cy0), float(cx1), float(cy1)], truncation,
                         in_front, edges_px)


def box_2d_in_front(corners_cam: np.ndarray, intr: CameraIntrinsics, near_m: float = 0.1,
                    samples_per_edge: int = 8) -> list[float] | None:
    """``project_box(corners_cam, intr).box_2d_px`` for a box whose corners are all at z ≥ near_m
    (no edge is clipped and the camera is not inside it), in one projection of the 12 edges'
    samples: the same points, so the same box. None when a corner is nearer, or the box is outside
    the image. For loops that project one box many times (the outline fit's cost function)."""
    c = np.asarray(corners_cam, dtype=np.float64)
    if c.shape != (8, 3) or not np.all(np.isfinite(c)) or np.any(c[:, 2] < near_m):
        return None
    t = np.linspace(0.0, 1.0, max(2, int(samples_per_edge)))[None, :, None]
    i, j = _EDGE_I, _EDGE_J
    pts = (c[i][:, None, :] + t * (c[j] - c[i])[:, None, :]).reshape(-1, 3)
    px = _project_clamped(pts, intr)
    bx0, by0 = px.min(axis=0)
    bx1, by1 = px.max(axis=0)
    x0, y0, x1, y1 = -0.5, -0.5, intr.width - 0.5, intr.height - 0.5
    cx0, cy0, cx1, cy1 = max(bx0, x0), max(by0, y0), min(bx1, x1), min(by1, y1)
    if cx1 <= cx0 or cy1 <= cy0:
        return None
    return [float(cx0), float(cy0), float(cx1), float(cy1)]


_EDGE_I = np.array([e[0] for e in EDGES])
_EDGE_J = np.array([e[1] for e in EDGES])


def _face_samples(corners: np.ndarray, samples: int) -> np.ndarray:
    """Surface points ``(M, 3)`` on the camera-facing faces, about ``samples`` in all, spread by area."""
    centre = corners.mean(axis=0)
    facing = []
    for f in FACES:
        q = corners[list(f)]
        normal = np.cross(q[1] - q[0], q[3] - q[0])
        if normal @ (q.mean(axis=0) - centre) < 0:
            normal = -normal                         # outward
        area = np.linalg.norm(normal)
        if area > 0 and normal @ q.mean(axis=0) < 0:  # the camera (origin) is on the outer side
            facing.append((q, area))
    if not facing:
        return np.zeros((0, 3))
    total = sum(a for _, a in facing)
    out = []
    for q, area in facing:
        n = max(1, int(round(np.sqrt(samples * area / total))))
        s = (np.arange(n) + 0.5) / n
        a, b = np.meshgrid(s, s, indexing="ij")
        a, b = a.ravel()[:, None], b.ravel()[:, None]
        # Bilinear over the quad (a parallelogram for a box).
        out.append((1 - a) * (1 - b) * q[0] + a * (1 - b) * q[1] + a * b * q[2] + (1 - a) * b * q[3])
    return np.vstack(out)


def visibility(cuboid_in_camera: Cuboid, depth_mm: np.ndarray, intr: CameraIntrinsics,
               tolerance_m: float = 0.03, samples: int = 400, near_m: float = 0.1,
               in_image_only: bool = False) -> float:
    """Fraction (0..1) of the camera-facing surface samples that are in the image and not occluded.

    A sample is occluded when the depth reading at its pixel is nearer than its own depth minus
    ``tolerance_m`` (another object, a wall or a person is in front of it). Samples whose pixel has
    no depth reading (0) are unknown and left out of the fraction; samples outside the image or
    behind the near plane count as not visible, or, with ``in_image_only``, are left out too (then
    the fraction is the occlusion alone, truncation apart; 0 when no sample is in the image).
    """
    depth = np.asarray(depth_mm)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth image is {depth.shape}, intrinsics say {intr.height}x{intr.width}")
    pts = _face_samples(cuboid_in_camera.corners(), samples)
    if pts.shape[0] == 0:
        return 0.0
    visible = np.zeros(pts.shape[0], dtype=bool)
    known = np.ones(pts.shape[0], dtype=bool)
    front = pts[:, 2] >= near_m
    if np.any(front):
        px = _project_clamped(pts[front], intr)
        u = np.round(px[:, 0]).astype(np.int64)
        v = np.round(px[:, 1]).astype(np.int64)
        inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
        d_m = np.full(px.shape[0], np.nan)
        d_m[inside] = depth[v[inside], u[inside]].astype(np.float64) * 0.001
        missing = inside & ~(np.isfinite(d_m) & (d_m > 0))
        ok = inside & ~missing & (d_m >= pts[front, 2] - tolerance_m)
        idx = np.flatnonzero(front)
        known[idx[missing]] = False
        visible[idx[ok]] = True
        if in_image_only:
            known[idx[~inside]] = False
    if in_image_only:
        known[~front] = False
    n_known = int(known.sum())
    return float(visible.sum() / n_known) if n_known else 0.0
