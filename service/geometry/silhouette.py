"""Small far objects: fit the box's faces to the object's outline in the colour images.

An object a few centimetres across, two metres away, covers 10-30 pixels; its depth points are few,
noisy (σ ≈ 7 mm at 2 m) and biased along the ray, and a face may be seen only at a grazing angle,
so the box from the points can be a few millimetres off, which is one or two pixels: a large part
of a small 2D box. The colour image is not biased. In each view where the box's image is small,
:func:`colour_outline` finds the object's outline: its own pixels (depth points inside the box)
give the object's colour, the pixels around the box give the background's, and the pixels whose
colour is nearer one of the object's than any of the background's, connected to its own pixels, are
the object. :func:`fit_to_outlines` then moves the
box's side faces and top (the support plane keeps the bottom) by at most ``max_face_shift_m`` so
that its projected 2D box matches the outlines of all those views best (mean IoU), a small prior
pulling each face back to the depth fit.

Frames: camera optical; the box frame has its origin at the box centre, z up; ``T_a_b`` maps
points of b into a. Pixels: the centre of the top-left pixel is (0, 0). Units: metres.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.evaluation import iou_2d
from labelbot.service.geometry.lens import pixel_rays
from labelbot.service.geometry.projection import box_2d_in_front
from labelbot.wire.spatial import apply_T, invert_T, make_T
from labelbot.wire.types import CameraIntrinsics


@dataclass(frozen=True)
class OutlineSettings:
    max_size_px: float = 40.0          # views whose 2D box (longer side) is at most this are used
    pad_px: int = 5                    # the search region: the projected 2D box grown by this
    seed_grow_m: float = 0.004         # the object's own pixels: depth points in the box grown by this
    seed_bottom_cut_m: float = 0.008   # ... and this far above its bottom (not the support)
    min_seed_px: int = 8
    min_seed_kept: float = 0.9         # the outline must hold this share of the object's own pixels
    max_background_samples: int = 400
    background_spread: float = 3.0     # a colour this many times the background's own spread away is not it
    min_colour_step: float = 24.0      # ... and at least this far (0-255 RGB)
    max_face_shift_m: float = 0.012
    prior_m: float = 0.004             # each face's pull back to the depth fit (IoU per prior_m²)
    min_views: int = 2


@dataclass(frozen=True)
class OutlineView:
    """One view: its colour and depth images, intrinsics, and the box's pose in its camera."""

    color_rgb: np.ndarray
    depth_mm: np.ndarray
    intrinsics: CameraIntrinsics
    T_camera_box: np.ndarray


@dataclass
class OutlineFit:
    """The box moved to the outlines: ``dimensions_m``, ``T_box_fitted`` (a shift in the box frame),
    the faces' moves (−x, +x, −y, +y, top; metres outward) and the views' outlines used."""

    dimensions_m: np.ndarray
    T_box_fitted: np.ndarray
    face_shifts_m: np.ndarray
    outlines: dict[int, list[float]]
    iou_before: float
    iou_after: float
    reason: str = ""


def _box_2d(T_camera_box: np.ndarray, dims: np.ndarray, intr: CameraIntrinsics) -> list[float] | None:
    corners = box_corners(T_camera_box, dims)
    if np.any(corners[:, 2] <= 0.1):
        return None
    return box_2d_in_front(corners, intr)


def colour_outline(view: OutlineView, dimensions_m: npt.ArrayLike,
                   settings: OutlineSettings | None = None) -> list[float] | None:
    """The object's outline in one view as a 2D box ``[x0, y0, x1, y1]`` (pixel edges), or None when
    the view does not show enough of it or its colour does not stand out from the background."""


    s = settings or OutlineSettings()
    dims = np.asarray(dimensions_m, float)
    intr = view.intrinsics
    box = _box_2d(view.T_camera_box, dims, intr)
    if box is None:
        return None
    h, w = intr.height, intr.width
    u0, v0 = max(0, int(np.floor(box[0])) - s.pad_px), max(0, int(np.floor(box[1])) - s.pad_px)
    u1, v1 = min(w, int(np.ceil(box[2])) + s.pad_px + 1), min(h, int(np.ceil(box[3])) + s.pad_px + 1)
    if u1 - u0 < 3 or v1 - v0 < 3:
        return None
    z = np.asarray(view.depth_mm)[v0:v1, u0:u1].astype(np.float64) * 0.001
    rays = pixel_rays(intr)[v0:v1, u0:u1]
    pts = np.concatenate([rays * z[..., None], z[..., None]], axis=-1).reshape(-1, 3)
    p = apply_T(invert_T(view.T_camera_box), pts)
    half = dims / 2.0
    seed = ((z.reshape(-1) > 0.1) & np.all(np.abs(p[:, :2]) <= half[:2] + s.seed_grow_m, axis=1)
            & (p[:, 2] >= -half[2] + s.seed_bottom_cut_m) & (p[:, 2] <= half[2] + s.seed_grow_m))
    seed = seed.reshape(v1 - v0, u1 - u0)
    if seed.sum() < s.min_seed_px:
        return None
    rgb = np.asarray(view.color_rgb)[v0:v1, u0:u1].astype(np.float64)
    obj = rgb[seed]
    if len(obj) > s.max_background_samples:
        obj = obj[np.linspace(0, len(obj) - 1, s.max_background_samples).astype(int)]
    # the background: the search region's pixels outside the projected box grown by 2 px
    uu, vv = np.meshgrid(np.arange(u0, u1), np.arange(v0, v1))
    ring = (uu < box[0] - 2) | (uu > box[2] + 2) | (vv < box[1] - 2) | (vv > box[3] + 2)
    bg = rgb[ring & ~seed]
    if len(bg) < 8:
        return None
    if len(bg) > s.max_background_samples:
        bg = bg[np.linspace(0, len(bg) - 1, s.max_background_samples).astype(int)]
    flat = rgb.reshape(-1, 3)
    d_obj = np.min(np.linalg.norm(flat[:, None, :] - obj[None, :, :], axis=2), axis=1)
    d_bg = np.min(np.linalg.norm(flat[:, None, :] - bg[None, :, :], axis=2), axis=1)
    # the background's own spread: a colour further from all of it than that is not background
    # (another shade of the object, e.g. its top lit differently)
    d_bb = np.linalg.norm(bg[:, None, :] - bg[None, :, :], axis=2)
    np.fill_diagonal(d_bb, np.inf)
    spread = max(s.min_colour_step, s.background_spread * float(np.quantile(d_bb.min(axis=1), 0.95)))
    mask = ((d_obj < d_bg) | (d_bg > spread)).reshape(seed.shape)
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    keep = np.unique(labels[seed & mask])
    keep = keep[keep > 0]
    if len(keep) == 0:
        return None
    outline = np.isin(labels, keep)
    if (outline & seed).sum() < s.min_seed_kept * seed.sum():
        return None     # the object's colour is not its own (textured, or like the background)
    ys, xs = np.nonzero(outline)
    if xs.min() == 0 or ys.min() == 0 or xs.max() == outline.shape[1] - 1 or ys.max() == outline.shape[0] - 1:
        return None     # it runs out of the search region: not an outline of this box
    return [float(xs.min() + u0 - 0.5), float(ys.min() + v0 - 0.5), float(xs.max() + u0 + 0.5),
            float(ys.max() + v0 + 0.5)]


def _moved(dims: np.ndarray, shifts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box with its −x, +x, −y, +y faces and its top moved outward by ``shifts``: (dims, T_box_new)."""
    mx, px, my, py, top = shifts
    new = dims + np.array([mx + px, my + py, top])
    return new, make_T(np.eye(3), np.array([(px - mx) / 2.0, (py - my) / 2.0, top / 2.0]))


def fit_to_outlines(views: Sequence[OutlineView], dimensions_m: npt.ArrayLike,
                    settings: OutlineSettings | None = None) -> OutlineFit:
    """Move the box's side faces and top to the objects' outlines in the views where it is small."""
    from scipy.optimize import minimize  # lazy: start-up cost (scipy, only where it is used)

    s = settings or OutlineSettings()
    dims = np.asarray(dimensions_m, float)
    outlines: dict[int, list[float]] = {}
    for i, v in enumerate(views):
        b = _box_2d(v.T_camera_box, dims, v.intrinsics)
        if b is None or max(b[2] - b[0], b[3] - b[1]) > s.max_size_px:
            continue
        o = colour_outline(v, dims, s)
        if o is not None:
            outlines[i] = o
    none = OutlineFit(dims, np.eye(4), np.zeros(5), outlines, float("nan"), float("nan"))
    if len(outlines) < s.min_views:
        none.reason = f"{len(outlines)} view(s) with a small box and a clear outline (need {s.min_views})"
        return none

    def mean_iou(x: np.ndarray) -> float:
        d, T = _moved(dims, x)
        return float(np.mean([iou_2d(_box_2d(views[i].T_camera_box @ T, d, views[i].intrinsics), o)
                              for i, o in outlines.items()]))

    def cost(x: np.ndarray) -> float:
        return -mean_iou(x) + float(np.sum((x / s.prior_m) ** 2)) * 1e-3

    bound = s.max_face_shift_m
    res = minimize(cost, np.zeros(5), method="Powell", bounds=[(-bound, bound)] * 5,
                   options={"xtol": 2e-4, "ftol": 1e-5})
    x = np.asarray(res.x, float)
    before, after = mean_iou(np.zeros(5)), mean_iou(x)
    if after <= before:
        none.iou_before = none.iou_after = before
        none.reason = "the outlines do not improve on the depth fit"
        return none
    d, T = _moved(dims, x)
    return OutlineFit(d, T, x, outlines, before, after)
