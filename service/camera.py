"""Camera model: pinhole + OpenCV rational Brown–Conrady distortion, back-projection, fingertip depth.

Frames and units (docs/conventions.md): points in the color camera optical frame (x right, y down,
z forward) in metres; pixels (u, v) with the centre of the top-left pixel at (0, 0); depth images
uint16 millimetres, 0 = no reading. Distortion order ``k1 k2 p1 p2 k3 k4 k5 k6``.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from labelbot.drivers.types import CameraIntrinsics

_UNDISTORT_ITERATIONS = 20
_UNDISTORT_TOL = 1e-12


def _as_points(points: np.ndarray, n_cols: int, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 1 and p.shape[0] == n_cols:
        p = p.reshape(1, n_cols)
    if p.ndim != 2 or p.shape[1] != n_cols:
        raise ValueError(f"{name} must have shape (N, {n_cols}), got {p.shape}")
    return p


def distort_normalized(xy: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """Apply the rational distortion to normalised coordinates ``(N, 2)`` (x/z, y/z)."""
    k1, k2, p1, p2, k3, k4, k5, k6 = np.asarray(distortion, dtype=np.float64)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def _distort_with_jacobian(x: np.ndarray, y: np.ndarray, d: np.ndarray):
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    dnum = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    dden = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    dradial_dr2 = (dnum * den - num * dden) / (den * den)
    dr_dx, dr_dy = dradial_dr2 * 2 * x, dradial_dr2 * 2 * y
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    j11 = radial + x * dr_dx + 2 * p1 * y + 6 * p2 * x
    j12 = x * dr_dy + 2 * p1 * x + 2 * p2 * y
    j21 = y * dr_dx + 2 * p1 * x + 2 * p2 * y
    j22 = radial + y * dr_dy + 6 * p1 * y + 2 * p2 * x
    return xd, yd, j11, j12, j21, j22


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

    Inverts the distortion with Newton iterations (analytic Jacobian), starting at the distorted
    coordinates; converges to ~1e-12 inside the lens' field of view.
    """
    uv = _as_points(px, 2, "px")
    K = intr.K
    yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
    xd = (uv[:, 0] - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    d = intr.distortion
    if not np.any(d):
        return np.stack([xd, yd], axis=1)
    x, y = xd.copy(), yd.copy()
    for _ in range(_UNDISTORT_ITERATIONS):
        fx, fy, j11, j12, j21, j22 = _distort_with_jacobian(x, y, d)
        ex, ey = fx - xd, fy - yd
        det = j11 * j22 - j12 * j21
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        step_x = (j22 * ex - j12 * ey) / det
        step_y = (-j21 * ex + j11 * ey) / det
        x -= step_x
        y -= step_y
        if np.nanmax(np.abs(step_x) + np.abs(step_y), initial=0.0) < _UNDISTORT_TOL:
            break
    return np.stack([x, y], axis=1)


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


@dataclass(frozen=True)
class DepthPoint:
    """A fingertip's 3D point (camera frame, metres) from the depth around its pixel.

    ``point_m`` is None when rejected; ``reason`` then says why. ``n_valid`` of ``n_total``
    neighbourhood pixels had a usable depth; ``depth_m`` is their median (NaN when none).
    """

    point_m: np.ndarray | None
    depth_m: float
    n_valid: int
    n_total: int
    reason: str | None = None
    landmark: int = 8               # the hand landmark whose depth was read (8 = the index tip)


def fingertip_point(depth_mm: np.ndarray, px_uv, intr: CameraIntrinsics, radius_px: int = 3,
                    min_depth_m: float = 0.25, max_depth_m: float = 5.0,
                    min_valid: int = 3, foreground_m: float = 0.03) -> DepthPoint:
    """3D point of pixel ``px_uv`` from the median depth of the nearest layer of its disc.

    The nearest layer: starting at the nearest depth that has another one within ``foreground_m``,
    the valid pixels no more than ``foreground_m`` behind it (so a background seen past the
    finger's edge, and mixed pixels between the two, are left out).

    Pixels with 0, NaN or out-of-[min_depth_m, max_depth_m] depth are left out (never averaged in).
    Rejected (``point_m=None``) when the pixel is outside the image or fewer than ``min_valid``
    neighbourhood pixels are valid. The point uses the sub-pixel ``px_uv`` and the median depth.
    """
    depth = np.asarray(depth_mm)
    if depth.ndim != 2:
        raise ValueError(f"depth_mm must be a 2D image, got shape {depth.shape}")
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth image is {depth.shape[1]}x{depth.shape[0]}, intrinsics say "
                         f"{intr.width}x{intr.height}")
    u, v = (float(c) for c in np.asarray(px_uv, dtype=np.float64).reshape(2))
    if not (np.isfinite(u) and np.isfinite(v)):
        return DepthPoint(None, float("nan"), 0, 0, "pixel is not finite")
    ui, vi = int(round(u)), int(round(v))
    h, w = depth.shape
    if not (0 <= ui < w and 0 <= vi < h):
        return DepthPoint(None, float("nan"), 0, 0, f"pixel ({u:.1f}, {v:.1f}) is outside the {w}x{h} image")
    r = int(radius_px)
    dv, du = np.mgrid[-r:r + 1, -r:r + 1]
    disc = du * du + dv * dv <= r * r
    uu, vv = ui + du[disc], vi + dv[disc]
    inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
    n_total = int(disc.sum())
    z_m = depth[vv[inside], uu[inside]].astype(np.float64) * 0.001
    ok = np.isfinite(z_m) & (z_m > 0) & (z_m >= min_depth_m) & (z_m <= max_depth_m)
    n_valid = int(ok.sum())
    if n_valid < min_valid:
        return DepthPoint(None, float("nan"), n_valid, n_total,
                          f"only {n_valid} of {n_total} pixels around ({u:.1f}, {v:.1f}) have a depth in "
                          f"[{min_depth_m}, {max_depth_m}] m (need {min_valid})")
    # The fingertip is in front of whatever it touches: where the disc reaches past the finger's
    # silhouette it catches the background, so only the nearest depth layer is used.
    # Mixed ("flying") pixels at the silhouette lie between finger and background, so the layer is
    # the nearest group of >= 2 depths within foreground_m, not a percentile (a far finger is 2-3 px).
    valid = np.sort(z_m[ok])
    ends = np.searchsorted(valid, valid + foreground_m, side="right")
    grouped = ends - np.arange(valid.size) >= 2
    if grouped.any():
        first = int(np.argmax(grouped))
        z = float(np.median(valid[first:ends[first]]))
    else:                       # no two depths agree: no layer to prefer
        z = float(np.median(valid))
    point = backproject(np.array([[u, v]]), np.array([z]), intr)[0]
    return DepthPoint(point, z, n_valid, n_total, None)


def finger_point(depth_mm: np.ndarray, landmarks_px, world_m, intr: CameraIntrinsics, **options) -> DepthPoint:
    """The index fingertip's 3D point; when the tip itself has no depth, read further up the finger.

    A finger 2 m away is 2-3 px wide, and a time-of-flight camera drops or mixes most pixels at its
    silhouette (and on a table seen at a grazing angle), so the tip's disc can be empty. Then the
    depth at the DIP joint (landmark 7), else the PIP joint (6), is used and carried to the tip by
    the hand's own metric shape (MediaPipe's ``world_m``, camera-aligned axes): ``p_7 + (w_8 - w_7)``.
    ``options`` go to :func:`fingertip_point`. Without ``world_m`` only the tip is tried.
    """
    lm = np.asarray(landmarks_px, dtype=np.float64)
    tip = fingertip_point(depth_mm, lm[8], intr, **options)
    if tip.point_m is not None or world_m is None:
        return tip
    w = np.asarray(world_m, dtype=np.float64)
    if w.shape != (21, 3) or not np.all(np.isfinite(w)):
        return tip
    for k in (7, 6):
        joint = fingertip_point(depth_mm, lm[k], intr, **options)
        if joint.point_m is not None:
            point = joint.point_m + (w[8] - w[k])
            return DepthPoint(point, float(point[2]), joint.n_valid, joint.n_total, None, landmark=k)
    return tip
