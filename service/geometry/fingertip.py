"""The index fingertip's 3D point from the depth image (docs/hands.md, "fingertip depth").

A fingertip is 2-3 px wide at 2 m; its disc in the depth image mixes the finger, mixed pixels and the
background seen past its edge. :func:`fingertip_point` takes the nearest depth layer; :func:`finger_point`
falls back to the DIP/PIP joint carried to the tip by MediaPipe's metric hand shape.
"""
from __future__ import annotations

import functools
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


@functools.cache
def _disc(r: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets (du, dv) of the disc of radius ``r``, row by row."""
    dv, du = np.mgrid[-r:r + 1, -r:r + 1]
    disc = du * du + dv * dv <= r * r
    return du[disc], dv[disc]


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
    du, dv = _disc(int(radius_px))
    n_total = du.size
    if radius_px <= ui < w - radius_px and radius_px <= vi < h - radius_px:
        z_m = depth[vi + dv, ui + du] * 0.001            # the whole disc is inside (the usual case)
    else:
        uu, vv = ui + du, vi + dv
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        z_m = depth[vv[inside], uu[inside]] * 0.001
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


# How the point the finger touches is found from the tip's 3D point (docs/hands.md):
#   "centre"  the depth read at the tip pixel as it is: the finger's own front surface, about one
#             finger radius nearer than the contact (the paper's way);
#   "finger"  the finger as a capsule of FINGER_RADIUS_M: from the front surface one radius along
#             the viewing ray to the tip sphere's centre, then one radius along the finger
#             (MediaPipe's metric landmarks 7 -> 8) to where it touches;
#   "beyond"  the surface just past the tip in the image (along the finger's 2D direction), read
#             from the depth image, at the pixel one radius beyond the tip.
CONTACT_METHODS = ("centre", "finger", "beyond")
FINGER_RADIUS_M = 0.008      # an adult index fingertip (7-9 mm)


def finger_point(depth_mm: np.ndarray, landmarks_px: npt.ArrayLike, world_m: npt.ArrayLike | None, intr: CameraIntrinsics,
                 contact: str = "centre", **options: Unpack[DepthOptions]) -> DepthPoint:
    """The index fingertip's 3D point; when the tip itself has no depth, read further up the finger.

    A finger 2 m away is 2-3 px wide, and a time-of-flight camera drops or mixes most pixels at its
    silhouette (and on a table seen at a grazing angle), so the tip's disc can be empty. Then the
    depth at the DIP joint (landmark 7), else the PIP joint (6), is used and carried to the tip by
    the hand's own metric shape (MediaPipe's ``world_m``, camera-aligned axes): ``p_7 + (w_8 - w_7)``.
    ``contact`` (one of CONTACT_METHODS) says how the touched point is found from there.
    ``options`` go to :func:`fingertip_point`. Without ``world_m`` only the tip is tried.
    """
    if contact not in CONTACT_METHODS:
        raise ValueError(f"contact must be one of {', '.join(CONTACT_METHODS)}, got {contact!r}")
    lm = np.asarray(landmarks_px, dtype=np.float64)
    w = None if world_m is None else np.asarray(world_m, dtype=np.float64)
    if w is not None and (w.shape != (21, 3) or not np.all(np.isfinite(w))):
        w = None
    point = _finger_surface_point(depth_mm, lm, w, intr, options)
    if contact == "centre" or point.point_m is None:
        return point
    if contact == "beyond":
        beyond = _surface_beyond(depth_mm, lm, intr, point, options)
        if beyond is not None:
            return beyond
    return _capsule_contact(point, w)


def _finger_surface_point(depth_mm: np.ndarray, lm: np.ndarray, w: np.ndarray | None, intr: CameraIntrinsics,
                          options: DepthOptions) -> DepthPoint:
    tip = fingertip_point(depth_mm, lm[8], intr, **options)
    if tip.point_m is not None or w is None:
        return tip
    for k in (7, 6):
        joint = fingertip_point(depth_mm, lm[k], intr, **options)
        if joint.point_m is not None:
            point = joint.point_m + (w[8] - w[k])
            return DepthPoint(point, float(point[2]), joint.n_valid, joint.n_total, None, landmark=k)
    return tip


def _capsule_contact(point: DepthPoint, w: np.ndarray | None) -> DepthPoint:
    """From the finger's front surface to the point its tip touches (a capsule of FINGER_RADIUS_M)."""
    assert point.point_m is not None
    p = np.asarray(point.point_m, dtype=np.float64)
    ray = p / max(float(np.linalg.norm(p)), 1e-9)
    centre = p + FINGER_RADIUS_M * ray
    if w is not None:
        d = w[8] - w[7]
        n = float(np.linalg.norm(d))
        if n > 1e-6:
            centre = centre + FINGER_RADIUS_M * d / n
    return DepthPoint(centre, float(centre[2]), point.n_valid, point.n_total, None, landmark=point.landmark)


def _surface_beyond(depth_mm: np.ndarray, lm: np.ndarray, intr: CameraIntrinsics, point: DepthPoint,
                    options: DepthOptions) -> DepthPoint | None:
    """The surface the finger touches, read just past its tip in the image; None when there is none
    near the finger (nothing within 5 cm behind it)."""
    assert point.point_m is not None
    d2 = lm[8] - lm[7]
    n = float(np.linalg.norm(d2))
    if n < 1e-6:
        return None
    u = d2 / n
    z_tip = float(point.point_m[2])
    r_px = FINGER_RADIUS_M * intr.fx / max(z_tip, 1e-3)
    h, wid = np.asarray(depth_mm).shape
    zs = []
    for k in np.arange(r_px + 1.5, r_px + 5.5, 1.0):
        uu, vv = lm[8] + k * u
        ui, vi = int(round(uu)), int(round(vv))
        if 0 <= ui < wid and 0 <= vi < h:
            z = float(np.asarray(depth_mm)[vi, ui]) * 0.001
            if z_tip - 0.01 <= z <= z_tip + 0.05:
                zs.append(z)
    if len(zs) < 2:
        return None
    z = float(np.median(zs))
    px = lm[8] + r_px * u
    p = backproject(px[None], np.array([z]), intr)[0]
    return DepthPoint(p, z, len(zs), point.n_total, None, landmark=point.landmark)
