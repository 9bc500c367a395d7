"""Small geometry helpers for the simulator: 4×4 transforms and the camera lens model.

Frames and naming follow docs/conventions.md (``p_a = T_a_b @ p_b``, points as ``(N, 3)`` rows).
The lens model is OpenCV's rational model ``k1 k2 p1 p2 k3 k4 k5 k6`` (what the Azure Kinect reports).
"""
from __future__ import annotations

import numpy as np

from ..types import CameraIntrinsics

# camerabase (x forward, y left, z up) -> optical (x right, y down, z forward); columns are optical axes.
R_CAMERABASE_OPTICAL = np.array([[0.0, 0.0, 1.0],
                                 [-1.0, 0.0, 0.0],
                                 [0.0, -1.0, 0.0]])


def make_T(R: np.ndarray, t) -> np.ndarray:
    """4×4 transform from a 3×3 rotation and a translation (metres)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=np.float64).ravel()[:3]
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform."""
    R = T[:3, :3]
    return make_T(R.T, -R.T @ T[:3, 3])


def rot_x(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Points ``(N, 3)`` in frame b -> frame a."""
    p_b = np.asarray(p_b, dtype=np.float64).reshape(-1, 3)
    return p_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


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


def distort_normalized(xy: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Ideal normalized coordinates ``(N, 2)`` (x/z, y/z) -> distorted normalized coordinates."""
    k1, k2, p1, p2, k3, k4, k5, k6 = np.asarray(distortion, dtype=np.float64)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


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
