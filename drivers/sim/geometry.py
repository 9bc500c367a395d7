"""The simulator's camera: its ground-truth projection and pixel rays.

Transforms come from :mod:`labelbot.wire.spatial` and the distortion's definition from
:func:`labelbot.wire.types.distort_normalized` (one home each). The *inverse* lens model here
(undistortion by fixed-point iteration, as OpenCV does it) is deliberately independent of the
service's Newton solver in ``labelbot.service.geometry.lens``: the simulator renders the truth the
service is measured against, so an error in the service's undistortion shows up as a measured error
instead of cancelling out.
"""
from __future__ import annotations

import numpy as np

from labelbot.wire.spatial import R_CAMERABASE_OPTICAL, apply_T, make_T, rot_x, rot_y, rot_z  # noqa: F401 (the sim's helpers)
from labelbot.wire.spatial import invert_T as inv_T  # noqa: F401
from labelbot.wire.types import CameraIntrinsics, distort_normalized


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Points ``(N, 3)`` in frame b -> frame a (always 2-D, also for one point)."""
    return apply_T(T_a_b, np.asarray(p_b, dtype=np.float64).reshape(-1, 3))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit direction ``a`` onto unit direction ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: turn half a circle about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def undistort_normalized(xy_d: np.ndarray, distortion: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Distorted normalized coordinates -> ideal ones (fixed-point iteration, as OpenCV does)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = np.asarray(distortion, dtype=np.float64)
    xd, yd = xy_d[:, 0], xy_d[:, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        inv_radial = (1 + r2 * (k4 + r2 * (k5 + r2 * k6))) / (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd - dx) * inv_radial
        y = (yd - dy) * inv_radial
    return np.stack([x, y], axis=1)


def project_points(p_camera: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(N, 3)`` in the optical camera frame (metres) -> pixels ``(N, 2)`` and depth z (m).

    Points with z <= 0 get NaN pixels.
    """
    p = np.asarray(p_camera, dtype=np.float64).reshape(-1, 3)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = p[:, :2] / z[:, None]
    xy[z <= 1e-9] = np.nan
    xy_d = distort_normalized(xy, intr.distortion)
    uv = np.empty_like(xy_d)
    uv[:, 0] = intr.fx * xy_d[:, 0] + intr.K[0, 1] * xy_d[:, 1] + intr.cx
    uv[:, 1] = intr.fy * xy_d[:, 1] + intr.cy
    return uv, z


def pixel_ray_directions(intr: CameraIntrinsics) -> np.ndarray:
    """Ray direction ``(H*W, 3)`` with z = 1 (camera frame) for every pixel centre, row-major.

    Uses the undistorted coordinate of each pixel, so ray parameter t equals the optical depth z.
    """
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    yd = (v.ravel() - intr.cy) / intr.fy
    xd = (u.ravel() - intr.cx - intr.K[0, 1] * yd) / intr.fx
    xy = undistort_normalized(np.stack([xd, yd], axis=1), intr.distortion)
    return np.column_stack([xy, np.ones(len(xy))])
