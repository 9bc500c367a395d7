"""Instance masks of a view: the pixels of each labeled box's object, from depth and colour.

Pure functions of (depth, colour, intrinsics, the view's boxes in the camera frame); no I/O. OpenCV
is used for computation only (GrabCut, morphology, contours).

Per box, in the region of its projected silhouette (grown by a few pixels):

1. **Seeds from depth.** The depth pixels whose 3D point lies inside the box, grown by
   ``SIDE_MARGIN_M`` on the sides and the top and cut ``FLOOR_CUT_M`` above its bottom face (the
   floor or table it stands on is not the object), and not inside any other box of the view.
2. **Clearly not the object.** Depth pixels whose point is more than ``FAR_MARGIN_M`` outside the
   box, pixels inside another box, and everything outside the projected silhouette.
3. **Colour where depth is ragged** (``method = "grabcut"``). OpenCV's GrabCut on a crop around
   the box, seeded by 1 (eroded seeds: sure object; the rest of the seeds and the pixels without a
   depth reading inside the silhouette: probably object; depth pixels in the band between 1 and 2:
   probably not; 2: sure not). A crop larger than ``GRABCUT_MAX_PX`` pixels is run at a reduced
   scale and the result scaled back (the sure pixels are re-applied at full resolution).
   ``method = "depth"`` skips this step: the seeds, closed by a 5x5 kernel.
4. **Cleaned.** Opened by a 3x3 kernel, holes smaller than 1 % of the mask filled, and only the
   connected parts that hold a sure seed kept.

Then one instance image: 0 = background, ``k + 1`` = the k-th box. A pixel that is a depth seed of
a box belongs to that box; other pixels two masks claim go to the box whose centre is nearer the
camera.

Encodings: :func:`rle_encode` / :func:`rle_decode` are COCO's *uncompressed* RLE
(``{"size": [H, W], "counts": [...]}``, column-major, the first count is of zeros), which
``pycocotools.mask.frPyObjects`` reads; :func:`mask_polygon` gives the outer contour of the largest
part of a mask (Ultralytics segment labels).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.lens import pixel_rays
from labelbot.service.geometry.projection import project_box
from labelbot.wire.spatial import invert_T
from labelbot.wire.types import CameraIntrinsics

MASK_METHODS = ("grabcut", "depth", "off")
SIDE_MARGIN_M = 0.01        # seeds: the box grown this much on its sides and top
FLOOR_CUT_M = 0.015         # seeds: not within this height above the box's bottom face
FAR_MARGIN_M = 0.04         # depth points further than this outside the box are sure background
SILHOUETTE_PAD_PX = 3       # the projected silhouette grown by this (distortion, rounding)
CROP_PAD_PX = 12            # GrabCut's crop around the silhouette
GRABCUT_ITERATIONS = 2
GRABCUT_MAX_PX = 40_000     # a larger crop is run at a reduced scale
MIN_SEEDS = 12              # fewer depth seeds than this: no mask for the box


@dataclass(frozen=True)
class MaskBox:
    """A labeled box in the view's camera frame (object frame of docs/conventions.md)."""

    T_camera_object: np.ndarray      # (4, 4)
    dimensions_m: np.ndarray         # (3,) length, width, height


def _object_coords(points: np.ndarray, T_object_camera: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) in the object frame (float32). One (N, 3)·(3,) product per axis:
    much faster than an (N, 3) @ (3, 3) product (as in geometry.cloud's crop)."""
    T = T_object_camera.astype(np.float32)
    return np.stack([points @ T[i, :3] + T[i, 3] for i in range(3)], axis=1)


def _overlaps(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _inside(p: np.ndarray, half: np.ndarray, grow: npt.ArrayLike, low_z: float | None = None) -> np.ndarray:
    g = np.broadcast_to(np.asarray(grow, float), (3,))
    ok = (np.abs(p[..., 0]) <= half[0] + g[0]) & (np.abs(p[..., 1]) <= half[1] + g[1]) \
        & (p[..., 2] <= half[2] + g[2])
    return ok & (p[..., 2] >= (-half[2] - g[2] if low_z is None else low_z))


Bounds = tuple[int, int, int, int]
Silhouette = tuple[np.ndarray, Bounds]


def _silhouette(box: MaskBox, intr: CameraIntrinsics) -> Silhouette | None:
    """The box's projected silhouette (bool, full image) grown by SILHOUETTE_PAD_PX and its pixel
    bounds ``(x0, y0, x1, y1)`` (exclusive ends), or None when it is not in the image."""
    corners = box_corners(box.T_camera_object, box.dimensions_m)
    proj = project_box(corners, intr)
    if proj.box_2d_px is None:
        return None
    H, W = intr.height, intr.width
    sil = np.zeros((H, W), np.uint8)
    bx0, by0, bx1, by1 = proj.box_2d_px
    pts = np.array([p for seg in proj.edges_px for p in seg], np.float64)
    if len(pts) >= 3 and not (bx0 <= -0.5 and by0 <= -0.5 and bx1 >= W - 0.5 and by1 >= H - 0.5
                              and np.all(corners[:, 2] < 0.1)):
        hull = cv2.convexHull(np.round(pts).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillConvexPoly(sil, hull, 1)
    else:   # the camera is inside the box or behind its corners: the 2D box is the silhouette
        sil[max(0, int(np.floor(by0))):int(np.ceil(by1)) + 1, max(0, int(np.floor(bx0))):int(np.ceil(bx1)) + 1] = 1
    k = 2 * SILHOUETTE_PAD_PX + 1
    grown = np.asarray(cv2.dilate(sil, np.ones((k, k), np.uint8))) > 0
    ys, xs = np.nonzero(grown)
    if ys.size == 0:
        return None
    return grown, (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1)


def _keep_seeded(mask: np.ndarray, sure: np.ndarray) -> np.ndarray:
    """The connected parts (8-connected) of ``mask`` that hold a ``sure`` pixel."""
    n, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    if n <= 1:
        return mask
    keep = np.zeros(n, bool)
    keep[np.unique(lab[sure & mask])] = True
    keep[0] = False
    return keep[lab]


def _fill_small_holes(mask: np.ndarray, max_fraction: float = 0.01) -> np.ndarray:
    inv = (~mask).astype(np.uint8)
    n, lab, stats, _ = cv2.connectedComponentsWithStats(inv, connectivity=4)
    if n <= 1:
        return mask
    h, w = mask.shape
    limit = max_fraction * max(1, int(mask.sum()))
    out = mask.copy()
    for i in range(1, n):
        x, y, bw, bh, area = stats[i]
        touches_border = x == 0 or y == 0 or x + bw == w or y + bh == h
        if not touches_border and area <= limit:
            out[lab == i] = True
    return out


def _grabcut(color: np.ndarray, init: np.ndarray) -> np.ndarray | None:
    """GrabCut initialised with ``init`` (cv2.GC_* labels); the object pixels, None if it cannot run."""
    labels = init.copy()
    if not np.any((labels == cv2.GC_BGD) | (labels == cv2.GC_PR_BGD)):
        return None
    if not np.any((labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)):
        return None
    h, w = labels.shape
    scale = min(1.0, float(np.sqrt(GRABCUT_MAX_PX / float(h * w))))
    img = np.ascontiguousarray(color[..., ::-1])     # OpenCV's BGR (GrabCut's GMMs do not care, but keep it plain)
    if scale < 1.0:
        size = (max(8, int(round(w * scale))), max(8, int(round(h * scale))))
        img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
        labels = cv2.resize(labels, size, interpolation=cv2.INTER_NEAREST)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    try:
        cv2.grabCut(img, labels, (0, 0, 0, 0), bgd, fgd, GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
    except cv2.error:
        return None
    fg = (labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)
    if scale < 1.0:
        fg = cv2.resize(fg.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)
    return fg


@dataclass(frozen=True)
class _BoxMask:
    mask: np.ndarray          # (H, W) bool
    seeds: np.ndarray         # (H, W) bool, depth pixels inside the box


def _box_mask(k: int, boxes: Sequence[MaskBox], silhouettes: Sequence[Silhouette | None], rays: np.ndarray,
              depth_m: np.ndarray, color: np.ndarray, method: str) -> _BoxMask | None:
    sil = silhouettes[k]
    if sil is None:
        return None
    silhouette, (x0, y0, x1, y1) = sil
    bounds = [None if s is None else s[1] for s in silhouettes]
    H, W = depth_m.shape
    cx0, cy0 = max(0, x0 - CROP_PAD_PX), max(0, y0 - CROP_PAD_PX)
    cx1, cy1 = min(W, x1 + CROP_PAD_PX), min(H, y1 + CROP_PAD_PX)
    crop = (slice(cy0, cy1), slice(cx0, cx1))
    z = depth_m[crop]
    sil_c = silhouette[crop]
    valid = z > 0
    # the 3D points of the depth pixels inside the silhouette (outside it nothing is the object)
    at = np.nonzero(valid & sil_c)
    zs = z[at]
    r = rays[crop][at].astype(np.float32)
    pts = np.stack([r[:, 0] * zs, r[:, 1] * zs, zs], axis=1)
    box = boxes[k]
    half = np.asarray(box.dimensions_m, float) / 2.0
    p = _object_coords(pts, invert_T(np.asarray(box.T_camera_object, float)))
    in_seed = _inside(p, half, SIDE_MARGIN_M, low_z=-half[2] + FLOOR_CUT_M)
    in_near = _inside(p, half, FAR_MARGIN_M)
    in_other = np.zeros(len(zs), bool)
    for j, b in enumerate(boxes):
        bj = bounds[j]
        if j != k and bj is not None and _overlaps(bj, (cx0, cy0, cx1, cy1)):
            q = _object_coords(pts, invert_T(np.asarray(b.T_camera_object, float)))
            in_other |= _inside(q, np.asarray(b.dimensions_m, float) / 2.0, 0.0)
    seeds, near, other = (np.zeros(z.shape, bool) for _ in range(3))
    seeds[at] = in_seed & ~in_other
    near[at] = in_near
    other[at] = in_other
    if int(seeds.sum()) < MIN_SEEDS:
        return None
    sure_bg = ~sil_c | other | (valid & ~near)
    sure_fg = cv2.erode(seeds.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~sure_bg
    if method == "grabcut":
        init = np.full(z.shape, cv2.GC_PR_BGD, np.uint8)
        init[~valid & sil_c] = cv2.GC_PR_FGD
        init[seeds] = cv2.GC_PR_FGD
        init[sure_fg] = cv2.GC_FGD
        init[sure_bg] = cv2.GC_BGD
        fg = _grabcut(color[crop], init)
        if fg is None:
            fg = seeds
        fg = (fg | sure_fg) & ~sure_bg
    else:
        fg = cv2.morphologyEx(seeds.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool)
        fg &= ~sure_bg
    fg = cv2.morphologyEx(fg.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)).astype(bool)
    fg = _fill_small_holes(fg) & ~sure_bg
    fg = _keep_seeded(fg, sure_fg if sure_fg.any() else seeds)
    mask = np.zeros((H, W), bool)
    mask[crop] = fg
    full_seeds = np.zeros((H, W), bool)
    full_seeds[crop] = seeds
    return _BoxMask(mask, full_seeds)


def instance_masks(depth_mm: np.ndarray, color_rgb: np.ndarray, intr: CameraIntrinsics,
                   boxes: Sequence[MaskBox], method: str = "grabcut") -> np.ndarray:
    """The view's instance image ``(H, W)``: 0 background, ``k + 1`` the pixels of ``boxes[k]``.

    uint8, or uint16 with more than 255 boxes. ``method``: ``grabcut`` (depth seeds refined with
    colour), ``depth`` (the depth seeds only, closed) or ``off`` (all zeros).
    """
    if method not in MASK_METHODS:
        raise ValueError(f"unknown mask method {method!r}; choose one of {', '.join(MASK_METHODS)}")
    depth = np.asarray(depth_mm)
    color = np.asarray(color_rgb)
    H, W = intr.height, intr.width
    if depth.shape != (H, W) or color.shape != (H, W, 3):
        raise ValueError(f"depth {depth.shape} and color {color.shape} must be {H}x{W} (color RGB)")
    dtype = np.uint8 if len(boxes) <= 255 else np.uint16
    ids = np.zeros((H, W), dtype)
    if method == "off" or not boxes:
        return ids
    rays = pixel_rays(intr)
    depth_m = depth.astype(np.float32) * np.float32(0.001)
    silhouettes = [_silhouette(b, intr) for b in boxes]
    results = [_box_mask(k, boxes, silhouettes, rays, depth_m, color, method) for k in range(len(boxes))]
    # far boxes first, so that a nearer box wins the pixels both claim; then every box's own seeds
    order = sorted(range(len(boxes)), key=lambda k: -float(np.asarray(boxes[k].T_camera_object)[2, 3]))
    for k in order:
        res = results[k]
        if res is not None:
            ids[res.mask] = k + 1
    for k in order:
        res = results[k]
        if res is not None:
            ids[res.seeds & res.mask] = k + 1
    return ids


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks (NaN when both are empty)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    union = int(np.count_nonzero(a | b))
    return float(np.count_nonzero(a & b)) / union if union else float("nan")


# ---------------------------------------------------------------- encodings

def rle_encode(mask: np.ndarray) -> dict:
    """COCO uncompressed RLE of a boolean ``(H, W)`` mask: column-major run lengths starting with
    a run of zeros (possibly 0 long), ``{"size": [H, W], "counts": [...]}``."""
    m = np.asarray(mask, bool)
    if m.ndim != 2:
        raise ValueError(f"a mask must be 2D, got shape {m.shape}")
    flat = m.T.ravel()          # column-major (Fortran order)
    if flat.size == 0:
        return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": []}
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat[0]:
        counts = [0] + counts
    return {"size": [int(m.shape[0]), int(m.shape[1])], "counts": [int(c) for c in counts]}


def rle_decode(rle: dict) -> np.ndarray:
    """The boolean mask of an uncompressed RLE made by :func:`rle_encode` (ValueError when malformed)."""
    try:
        h, w = (int(v) for v in rle["size"])
        counts = np.asarray(rle["counts"], dtype=np.int64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not an uncompressed RLE: {exc}") from None
    if h < 0 or w < 0 or counts.ndim != 1 or np.any(counts < 0) or int(counts.sum()) != h * w:
        raise ValueError(f"RLE counts must be non-negative and sum to {h}x{w}")
    values = np.zeros(counts.size, bool)
    values[1::2] = True
    flat = np.repeat(values, counts)
    return flat.reshape(w, h).T.copy()


def mask_polygon(mask: np.ndarray) -> np.ndarray | None:
    """The outer contour of the largest connected part of ``mask`` as ``(N, 2)`` pixel-edge
    coordinates (x, y; the top-left corner of the image is (0, 0)), at least 3 points; None when the
    mask is empty. Traced on the pixel corners, so a filled polygon covers the mask's pixels."""
    m = np.asarray(mask, bool)
    if not m.any():
        return None
    # trace at 2x on the pixel-corner grid: pixel (r, c) covers corners (r..r+1, c..c+1)
    up = np.zeros((2 * m.shape[0] + 1, 2 * m.shape[1] + 1), np.uint8)
    up[1::2, 1::2] = m
    up = cv2.dilate(up, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(up, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64) / 2.0
    if len(c) < 3:
        return None
    return c
