"""Point clouds from RGB-D frames and cropping them to an oriented box.

Clouds are in the color camera optical frame (x right, y down, z forward), metres, float32 points
``(N, 3)`` with uint8 RGB colours ``(N, 3)``. Depth is uint16 millimetres along z, 0 = no reading.
"""
from __future__ import annotations

from typing import Literal

import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.lens import pixel_rays
from labelbot.wire.spatial import invert_T, is_rotation
from labelbot.wire.types import CameraIntrinsics

CropBackend = Literal["numpy", "open3d"]
CROP_BACKENDS: tuple[CropBackend, ...] = ("numpy", "open3d")


def rgbd_to_cloud(color_rgb: np.ndarray, depth_mm: np.ndarray, intr: CameraIntrinsics, stride: int = 1,
                  min_depth_m: float = 0.1, max_depth_m: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Back-project every ``stride``-th pixel with a depth in [min_depth_m, max_depth_m] (distortion-aware).

    Returns (points_m (N, 3) float32, colors (N, 3) uint8), row-major pixel order.
    """
    depth = np.asarray(depth_mm)
    color = np.asarray(color_rgb)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth image is {depth.shape[1]}x{depth.shape[0]}, intrinsics say "
                         f"{intr.width}x{intr.height}")
    if color.shape != (intr.height, intr.width, 3):
        raise ValueError(f"color image must be ({intr.height}, {intr.width}, 3) RGB, got {color.shape}")
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    rays = pixel_rays(intr)[::stride, ::stride]
    z = depth[::stride, ::stride].astype(np.float64) * 0.001
    ok = np.isfinite(z) & (z > 0) & (z >= min_depth_m) & (z <= max_depth_m)
    zs = z[ok]
    r = rays[ok]
    points = np.empty((zs.shape[0], 3), dtype=np.float32)
    points[:, 0] = r[:, 0] * zs
    points[:, 1] = r[:, 1] * zs
    points[:, 2] = zs
    colors = np.ascontiguousarray(color[::stride, ::stride][ok], dtype=np.uint8)
    return points, colors


def _check_box(T_frame_object: npt.ArrayLike, dimensions_m: npt.ArrayLike,
               margin_m: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    T = np.asarray(T_frame_object, dtype=np.float64)
    dims = np.asarray(dimensions_m, dtype=np.float64).reshape(-1)
    margin = np.broadcast_to(np.asarray(margin_m, dtype=np.float64), (3,))
    if T.shape != (4, 4) or dims.shape != (3,):
        raise ValueError(f"need T_frame_object (4, 4) and dimensions_m (3,), got {T.shape}, {dims.shape}")
    if np.any(dims < 0) or not np.all(np.isfinite(dims)):
        raise ValueError(f"dimensions_m must be finite and non-negative, got {dims.tolist()}")
    return T, dims / 2.0 + margin


def _crop_numpy(points: np.ndarray, T: np.ndarray, half: np.ndarray) -> np.ndarray:
    T_obj = invert_T(T)
    p = np.asarray(points)
    mask = np.ones(p.shape[0], dtype=bool)
    # One axis at a time: a (N,3)·(3,) product per axis is much faster than a (N,3)@(3,3) product.
    for i in range(3):
        coord = p @ T_obj[i, :3].astype(p.dtype)
        coord += p.dtype.type(T_obj[i, 3])
        np.abs(coord, out=coord)
        mask &= coord <= p.dtype.type(half[i])
    return mask


def _crop_open3d(points: np.ndarray, T: np.ndarray, half: np.ndarray) -> np.ndarray:
    import open3d as o3d  # lazy: start-up cost (open3d, only where it is used)

    if not is_rotation(T[:3, :3], tol=1e-6):
        raise ValueError("the open3d crop backend needs a proper rotation in T_frame_object")
    box = o3d.geometry.OrientedBoundingBox(T[:3, 3], T[:3, :3], 2.0 * half)
    idx = box.get_point_indices_within_bounding_box(
        o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    mask = np.zeros(len(points), dtype=bool)
    mask[np.asarray(idx, dtype=np.int64)] = True
    return mask


def crop_mask(points: np.ndarray, T_frame_object: np.ndarray, dimensions_m: npt.ArrayLike,
              margin_m: npt.ArrayLike = (0.0, 0.0, 0.0), backend: CropBackend = "numpy") -> np.ndarray:
    """Boolean ``(N,)``: points (frame coordinates, metres) inside the box enlarged by ``margin_m`` per side.

    The box is ``dimensions_m`` = [L, W, H] centred at the object origin, axes of ``T_frame_object``.
    ``backend="numpy"`` (default, the faster; see benchmarks/crop.py) or ``"open3d"``.
    """
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {p.shape}")
    T, half = _check_box(T_frame_object, dimensions_m, margin_m)
    if backend == "numpy":
        return _crop_numpy(p, T, half)
    if backend == "open3d":
        return _crop_open3d(p, T, half)
    raise ValueError(f"unknown crop backend {backend!r}, choose one of {', '.join(CROP_BACKENDS)}")
