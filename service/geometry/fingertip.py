"""The index fingertip's 3D point from the depth image (docs/hands.md, "fingertip depth").

A fingertip is 2-3 px wide at 2 m; its disc in the depth image mixes the finger, mixed pixels and the
background seen past its edge. :func:`fingertip_point` takes the nearest depth layer; :func:`finger_point`
falls back to the DIP/PIP joint carried to the tip by MediaPipe's metric hand shape.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.lens import backproject
from labelbot.wire.types import CameraIntrinsics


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


class DepthOptions(TypedDict, total=False):
    """The tuning of :func:`fingertip_point` that :func:`finger_point` passes on."""

    radius_px: int
    min_depth_m: float
    max_depth_m: float
    min_valid: int
    foreground_m: float


def fingertip_point(depth_mm: np.ndarray, px_uv: npt.ArrayLike, intr: CameraIntrinsics, radius_px: int = 3,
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


def finger_point(depth_mm: np.ndarray, landmarks_px: npt.ArrayLike, world_m: npt.ArrayLike | None, intr: CameraIntrinsics,
                 **options: Unpack[DepthOptions]) -> DepthPoint:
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
