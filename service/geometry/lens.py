"""Camera model: pinhole + OpenCV rational Brown–Conrady distortion, projection and back-projection.

Frames and units (docs/conventions.md): points in the color camera optical frame (x right, y down,
z forward) in metres; pixels (u, v) with the centre of the top-left pixel at (0, 0); depth images
uint16 millimetres, 0 = no reading. Distortion order ``k1 k2 p1 p2 k3 k4 k5 k6``.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np

from labelbot.wire.lens import undistort_normalized
from labelbot.wire.types import CameraIntrinsics, distort_normalized  # noqa: F401 (part of the lens model's API)


def _as_points(points: np.ndarray, n_cols: int, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == n_cols:
        p = p.reshape(1, n_cols)
    if p.ndim != 2 or p.shape[1] != n_cols:
        raise ValueError(f"{name} must have shape (N, {n_cols}), got {p.shape}")
    return p


def project_points(points_cam: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Pixels ``(N, 2)`` of camera-frame points ``(N, 3)`` in metres; rows with z ≤ 0 are NaN."""
    p = _as_points(points_cam, 3, "points_cam")
    out = np.full((p.shape[0], 2), np.nan)
    front = p[:, 2] > 0
    if not np.any(front):
        return out
    q = p[front]
    xy = q[:, :2] / q[:, 2:3]
    xyd = distort_normalized(xy, intr.distortion) if np.any(intr.distortion) else xy
    K = intr.K
    out[front, 0] = K[0, 0] * xyd[:, 0] + K[0, 1] * xyd[:, 1] + K[0, 2]
    out[front, 1] = K[1, 1] * xyd[:, 1] + K[1, 2]
    return out


def undistort_pixels(px: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Normalised image coordinates ``(N, 2)`` (x/z, y/z) of pixels ``(N, 2)``.

    Inverts the distortion with :func:`labelbot.wire.lens.undistort_normalized` (Newton iterations,
    analytic Jacobian); converges to ~1e-12 inside the lens' field of view.
    """
    uv = _as_points(px, 2, "px")
    K = intr.K
    yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
    xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    return undistort_normalized(np.stack([xd, yd], axis=1), intr.distortion)


_RAY_CACHE: "OrderedDict[tuple, np.ndarray]" = OrderedDict()
_RAY_CACHE_SIZE = 4


def _intr_key(intr: CameraIntrinsics) -> tuple:
    return (intr.width, intr.height, intr.K.tobytes(), intr.distortion.tobytes())


def pixel_rays(intr: CameraIntrinsics) -> np.ndarray:
    """Normalised coordinates (x/z, y/z) of every pixel centre, ``(H, W, 2)`` float64, read-only.

    Cached per intrinsics (a few entries), so building clouds frame after frame costs no undistortion.
    """
    key = _intr_key(intr)
    rays = _RAY_CACHE.get(key)
    if rays is not None:
        _RAY_CACHE.move_to_end(key)
        return rays
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    px = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
    rays = undistort_pixels(px, intr).reshape(intr.height, intr.width, 2)
    rays.setflags(write=False)
    _RAY_CACHE[key] = rays
    while len(_RAY_CACHE) > _RAY_CACHE_SIZE:
        _RAY_CACHE.popitem(last=False)
    return rays


def backproject(px: np.ndarray, depth_m: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Camera-frame points ``(N, 3)`` of pixels ``(N, 2)`` with depth (z, metres) ``(N,)``."""
    xy = undistort_pixels(px, intr)
    z = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    if z.shape[0] != xy.shape[0]:
        raise ValueError(f"backproject: {xy.shape[0]} pixels but {z.shape[0]} depths")
    return np.stack([xy[:, 0] * z, xy[:, 1] * z, z], axis=1)
