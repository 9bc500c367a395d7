"""One touch, one box: the object under a touched point, proposed from one RGB-D frame.

Pure (numpy, scipy, OpenCV's image operations), no I/O. :func:`propose_box` takes the frame, its
intrinsics, ``up`` (against gravity, camera frame; estimated from the frame when None) and the
touched 3D point (the finger's contact point, camera frame) and returns a :class:`Proposal`: an
upright box of the object under the finger (``cuboid``, the object frame and corner order of
docs/conventions.md, camera frame), its instance mask, its 2D box and a confidence, or a refusal
with the reason (``ok`` False, ``reason`` one sentence a person can act on).

The steps (docs/geometry.md, "One touch"):

1. the frame as a surface grid around the touch (``surfaces``), its horizontal planes (``support``)
   and the cells on concave folds (``segment.crease_cells``);
2. the support: of the planes below the touch, the highest the object *stands on*: grown above it,
   the object's lowest cells border the plane (or the fold where it meets it), not more of its own
   surface running on below the plane (the laptop next to a box is not standing on the box's top);
3. the object: the cells linked to the touch (``segment.grow``) above the support, not across a
   fold or a depth edge; what rises above its own top is another thing standing on it (a lamp on a
   night stand) and left out, unless it has the object's colour (a toolbox's handle);
4. refusals: a surface that runs on further than any object (a wall, the floor), an object cut by
   the image border, too few points;
5. the box (``boxfit``), its unseen sides bounded by the free space seen past it;
6. the mask at full resolution, the 2D box, the confidence.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.boxfit import BoxFit, BoxFitSettings, fit_upright_box
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.extent import (
    ExtentSettings,
    bound_hidden_sides,
    evidence_roi,
    fit_sides_to_image,
    gather_evidence,
    hidden_sides,
    max_grow,
)
from labelbot.service.geometry.lens import pixel_rays, project_points
from labelbot.service.geometry.projection import project_box
from labelbot.service.geometry.support import (
    Plane,
    SupportSettings,
    estimate_up,
    horizontal_planes,
    planes_on,
    unit_up,
)
from labelbot.service.geometry.surfaces import GridSettings, build_grid
from labelbot.service.geometry.touched import (
    NO_DEPTH,
    FindSettings,
    TouchScene,
    attached_on_top,
    cell_m,
    cells_full,
    dilate,
    drop_things_on_top,
    find_object,
    make_scene,
    reclaim_folds,
    split_by_colour,
    too_big_or_cut,
)
from labelbot.wire.types import CameraIntrinsics

METHOD = "touch"


@dataclass(frozen=True)
class ProposalSettings:
    grid: GridSettings = GridSettings()
    support: SupportSettings = SupportSettings()
    find: FindSettings = FindSettings()
    boxfit: BoxFitSettings = BoxFitSettings()
    extent: ExtentSettings = ExtentSettings()
    min_confidence: float = 0.35
    fine_below_cells: int = 400        # an object of fewer cells is found again on a grid of every pixel
    fine_roi_m: float = 0.4            # ... this far around the touch


@dataclass
class Proposal:
    """The proposal: ``ok`` with the box, or not with the reason."""

    ok: bool
    reason: str
    cuboid: Cuboid | None = None
    mask: np.ndarray | None = None                 # (H, W) bool
    box_2d_px: list[float] | None = None           # [x0, y0, x1, y1]
    confidence: float = 0.0
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def mask_pixels(self) -> int:
        return 0 if self.mask is None else int(np.count_nonzero(self.mask))


def _refuse(reason: str, **details: Any) -> Proposal:
    return Proposal(False, reason, details=dict(details))


def touch_from_pixel(depth_mm: np.ndarray, uv: npt.ArrayLike, intr: CameraIntrinsics,
                     max_radius_px: int = 8) -> np.ndarray | None:
    """The 3D point (camera frame) of a touched pixel: the median depth of the nearest valid
    readings within ``max_radius_px`` (a touch on a hole or an edge still finds its surface)."""
    u, v = (float(x) for x in np.asarray(uv, float).reshape(2))
    if not (0 <= u < intr.width and 0 <= v < intr.height):
        return None
    d = np.asarray(depth_mm)
    for r in range(1, max_radius_px + 1):
        u0, u1 = max(0, int(u) - r), min(intr.width, int(u) + r + 1)
        v0, v1 = max(0, int(v) - r), min(intr.height, int(v) + r + 1)
        patch = d[v0:v1, u0:u1].astype(np.float64)
        ok = patch > 0
        if int(ok.sum()) >= 3:
            z = float(np.median(patch[ok])) * 0.001
            ray = pixel_rays(intr)[int(round(min(v, intr.height - 1))), int(round(min(u, intr.width - 1)))]
            return np.array([ray[0] * z, ray[1] * z, z])
    return None


def _check_inputs(color_rgb: np.ndarray, depth_mm: np.ndarray, intr: CameraIntrinsics,
                  touch_m: npt.ArrayLike) -> np.ndarray:
    H, W = intr.height, intr.width
    if np.asarray(depth_mm).shape != (H, W):
        raise ValueError(f"depth is {np.asarray(depth_mm).shape}, the intrinsics say {H}x{W}")
    if np.asarray(color_rgb).shape != (H, W, 3):
        raise ValueError(f"color must be ({H}, {W}, 3) RGB, got {np.asarray(color_rgb).shape}")
    t = np.asarray(touch_m, float).reshape(-1)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise ValueError(f"the touched point must be 3 finite numbers, got {t.tolist()}")
    return t


def propose_box(color_rgb: np.ndarray, depth_mm: np.ndarray, intr: CameraIntrinsics, touch_m: npt.ArrayLike,
                up: npt.ArrayLike | None = None, ignore: np.ndarray | None = None,
                settings: ProposalSettings | None = None) -> Proposal:
    """The box of the object under the touched point ``touch_m`` (camera frame, metres), or why not.

    ``up``: against gravity in the camera frame (None: the dominant upward normal of the frame).
    ``ignore`` (H, W) bool: pixels that are not the scene (the person's hand and arm).
    Raises ValueError for inputs of the wrong shape (not for a scene it cannot read).
    """
    s = settings or ProposalSettings()
    t = _check_inputs(color_rgb, depth_mm, intr, touch_m)
    if t[2] <= 0.1:
        return _refuse("the touched point is not in front of the camera")
    px = project_points(t[None, :], intr)[0]
    if not np.all(np.isfinite(px)) or not (0 <= px[0] < intr.width and 0 <= px[1] < intr.height):
        return _refuse("the touched point is outside the camera's view")
    touch_px = (float(px[0]), float(px[1]))
    grid = build_grid(np.asarray(depth_mm), intr, touch_px, float(t[2]), s.grid, ignore)
    up_v = unit_up(up) if up is not None else estimate_up(grid, s.support)
    if up_v is None:
        return _refuse("I cannot tell which way is up: no floor or table top in view")
    color, depth = np.asarray(color_rgb), np.asarray(depth_mm)
    planes = horizontal_planes(grid, up_v, s.support)
    scene = make_scene(grid, up_v, planes, t, touch_px, intr, s.find, color, depth)
    if scene is None:
        return _refuse(NO_DEPTH, up=up_v.tolist())
    found = find_object(scene, s.find)
    if not isinstance(found, str) and int(found[0].sum()) < s.fine_below_cells and grid.stride > 1:
        # a small object: again on a grid of every pixel around the touch
        fine_settings = GridSettings(**{**s.grid.__dict__, "cell_m": 1e-4, "roi_m": s.fine_roi_m})
        fine = build_grid(depth, intr, touch_px, float(t[2]), fine_settings, ignore)
        fine_scene = make_scene(fine, up_v, planes_on(fine, planes, s.support), t, touch_px, intr, s.find,
                                color, depth)
        fine_found = None if fine_scene is None else find_object(fine_scene, s.find)
        if fine_scene is not None and fine_found is not None and not isinstance(fine_found, str):
            scene, found = fine_scene, fine_found
    if isinstance(found, str):
        return _refuse(found, up=up_v.tolist())
    cells, support = found
    cells = drop_things_on_top(scene, cells, support, color, s.find)
    cells = reclaim_folds(scene, cells, support, color, s.find)
    cells = split_by_colour(scene, cells, color, s.find)
    why = too_big_or_cut(scene, cells, support, s.find)
    if why:
        return _refuse(why, up=up_v.tolist(), cells=int(cells.sum()))
    return _box_proposal(scene, cells, support, color, depth, s)


def _box_proposal(scene: TouchScene, cells: np.ndarray, support: Plane | None, color_rgb: np.ndarray,
                  depth_mm: np.ndarray, s: ProposalSettings) -> Proposal:
    g = scene.grid
    pts = g.points[cells].astype(np.float64)
    up = support.normal if support is not None else scene.up
    if support is not None:
        offset = support.offset
    else:
        offset = float(np.quantile(pts @ up, 0.01))
    fit = fit_upright_box(pts, g.normals[cells].astype(np.float64), g.has_normal[cells], up, offset, s.boxfit)
    fit = _bound_unseen(scene, cells, fit, color_rgb, depth_mm, s)
    more = attached_on_top(scene, cells, fit.T_camera_object, fit.dimensions_m, color_rgb, s.find)
    if int(more.sum()) > int(cells.sum()):
        fit = _raised_to(fit, g.points[more & ~cells].astype(np.float64))
        cells = more
    if float(fit.dimensions_m.max()) > s.find.max_size_m:
        return _refuse(f"the box would be {fit.dimensions_m.max():.1f} m long: larger than any object")
    cub = Cuboid(fit.dimensions_m, fit.T_camera_object, METHOD)
    proj = project_box(cub.corners(), scene.intr)
    if proj.box_2d_px is None:
        return _refuse("the box is outside the camera's view")
    mask, fill = _full_mask(scene, cells, fit, depth_mm, proj.corners_px)
    conf, weakest = _confidence(fill, support is not None, int(cells.sum()), fit)
    details = {"support_offset_m": offset, "support_found": support is not None, "up": up.tolist(),
               "cells": int(cells.sum()), "stride": g.stride, "shape": fit.shape, "yaw_from": fit.yaw_source,
               "guessed": list(fit.guessed), "fill": round(fill, 3), "weakest": weakest}
    if conf < s.min_confidence:
        return _refuse(f"I am not sure of the box ({weakest})", **details, confidence=conf)
    return Proposal(True, "", cub, mask, proj.box_2d_px, conf, details)


def _raised_to(fit: BoxFit, points: np.ndarray) -> BoxFit:
    """The box with its top raised to the highest of ``points`` (camera frame): a part on top of it."""
    T = fit.T_camera_object
    z = (points - T[:3, 3]) @ T[:3, 2]
    top = float(np.quantile(z, 0.98))
    half = fit.dimensions_m[2] / 2.0
    if top <= half:
        return fit
    dims = fit.dimensions_m.copy()
    dims[2] = half + top
    T2 = T.copy()
    T2[:3, 3] = T[:3, 3] + T[:3, 2] * (top - half) / 2.0
    return BoxFit(T2, dims, fit.shape, fit.yaw_source, fit.guessed, fit.faces)


def _full_mask(scene: TouchScene, cells: np.ndarray, fit: BoxFit, depth_mm: np.ndarray,
               corners_px: np.ndarray) -> tuple[np.ndarray, float]:
    """The object's pixels at full resolution and the share of the box's silhouette they fill:
    inside the box's silhouette, near the object's cells, a reading inside the box (grown by
    1.5 cm) or no reading at all (a hole in the object)."""
    intr, g = scene.intr, scene.grid
    H, W = intr.height, intr.width
    ok = np.all(np.isfinite(corners_px), axis=1)
    hull = np.round(corners_px[ok]).astype(np.int32)
    u0, v0 = np.clip(hull.min(axis=0), 0, [W, H])
    u1, v1 = np.clip(hull.max(axis=0) + 1, 0, [W, H])
    mask = np.zeros((H, W), bool)
    if u1 <= u0 or v1 <= v0:
        return mask, 0.0
    sil = np.zeros((v1 - v0, u1 - u0), np.uint8)
    cv2.fillConvexPoly(sil, cv2.convexHull(hull - [u0, v0]), 1)
    sil_b = sil.astype(bool)
    reach = max(1, int(math.ceil(0.02 / (cell_m(scene) / g.stride))))
    near = dilate(cells_full(scene, cells)[v0:v1, u0:u1], reach)
    z = np.asarray(depth_mm)[v0:v1, u0:u1].astype(np.float64) * 0.001
    at = sil_b & near & (z > 0)
    rays = pixel_rays(intr)[v0:v1, u0:u1][at]
    p = np.column_stack([rays * z[at, None], z[at]])
    T_oc = np.linalg.inv(fit.T_camera_object)
    q = p @ T_oc[:3, :3].T + T_oc[:3, 3]
    half = fit.dimensions_m / 2.0
    inside = np.all(np.abs(q[:, :2]) <= half[:2] + 0.015, axis=1) & (q[:, 2] <= half[2] + 0.015) \
        & (q[:, 2] >= -half[2] + 0.006)
    crop = np.zeros(sil_b.shape, bool)
    crop[np.nonzero(at)[0][inside], np.nonzero(at)[1][inside]] = True
    crop |= sil_b & near & (z <= 0)
    crop = cv2.morphologyEx(crop.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((5, 5), np.uint8)).astype(bool) & sil_b
    mask[v0:v1, u0:u1] = crop
    area = int(sil_b.sum())
    return mask, (float(crop.sum()) / area if area else 0.0)


def _confidence(fill: float, has_support: bool, n_cells: int, fit: BoxFit) -> tuple[float, str]:
    """A confidence in [0, 1] from what makes a box trustworthy, and the weakest of them, said."""
    parts = {
        "the object does not fill the box": float(np.clip((fill - 0.3) / 0.45, 0.0, 1.0)),
        "I see no floor or table under it": 1.0 if has_support else 0.7,
        "few depth readings on it": float(np.clip(n_cells / 150.0, 0.3, 1.0)),
        "its back is not seen": 0.8 ** len(fit.guessed),
    }
    conf = float(np.prod(list(parts.values())))
    weakest = min(parts, key=lambda k: parts[k])
    return conf, weakest


def _unobserved_sides(scene: TouchScene, cells: np.ndarray, fit: BoxFit, s: ProposalSettings) -> list[tuple[int, float]]:
    """The hidden sides whose place the object's points do not show: no top and no side face
    across that axis (a box seen face-on with its top at the camera's height, or without depth)."""
    g = scene.grid
    n = g.normals[cells].astype(np.float64)[g.has_normal[cells]]
    T = fit.T_camera_object
    top = int(np.count_nonzero(n @ T[:3, 2] > s.boxfit.up_cos))
    out = []
    for axis, sign in hidden_sides(fit):
        across = int(np.count_nonzero(np.abs(n @ T[:3, 1 - axis]) > 0.8))
        if top + across < s.boxfit.min_side_cells:
            out.append((axis, sign))
    return out


def _bound_unseen(scene: TouchScene, cells: np.ndarray, fit: BoxFit, color_rgb: np.ndarray, depth_mm: np.ndarray,
                  s: ProposalSettings) -> BoxFit:
    """The fit with its sides moved to what the image shows (extent.py): the unobserved hidden ones out
    (where the camera looks down on the object's top: the top's pixels without depth, by their colour,
    and the free space past it; where it cannot, guessed), then every side to the object's outline."""
    sides = _unobserved_sides(scene, cells, fit, s)
    camera_height = -fit.T_camera_object[:3, 3] @ fit.T_camera_object[:3, 2]   # above the box centre
    sees_top = camera_height > fit.dimensions_m[2] / 2.0 + 0.02
    if sides and not sees_top:
        fit = bound_hidden_sides(fit, None, sides, s.extent)
        sides = []
    roi = evidence_roi(fit, scene.intr, max_grow(fit, s.extent) if sides else 0.05)
    if roi is None:
        return bound_hidden_sides(fit, None, sides, s.extent) if sides else fit
    u0, v0, u1, v1 = roi
    step = max(1, int(math.ceil(math.sqrt((u1 - u0) * (v1 - v0) / 40_000.0))))
    ext = ExtentSettings(**{**s.extent.__dict__, "pixel_step": step})
    ev = gather_evidence(color_rgb, depth_mm, scene.intr, cells_full(scene, cells), roi, ext)
    if sides:
        fit = bound_hidden_sides(fit, ev, sides, ext)
    return fit_sides_to_image(fit, ev, ext) if fit.shape != "round" else fit
