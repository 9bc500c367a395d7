"""Where the sides the camera cannot see end: the box pushed out to what the image shows of it.

A box fitted to an object's visible points stops where the points stop. The sides facing away from
the camera are not seen, so the box may end short of them (a bottle seen from the front is as deep
as its front face; a table seen edge-on has no depth readings on its top). Each hidden side is moved
outwards, at most ``max_grow_m``, to where its silhouette in the image covers most of what is the
object and little of what is not:

* the object's pixels: its depth readings, and the pixels with *no* reading that have its colour
  and touch it (a top seen at a grazing angle, a dark face the camera reads no depth from);
* what the box cannot hold: a pixel whose reading lies *beyond* the box along its ray (the ray
  passed through where the box would be and hit the floor or a wall behind: free space);
* neither: a reading in front of the box (an occluder hides what is there).

The score of a position is (object pixels inside) - ``see_weight`` x (see-through pixels inside);
the side goes to the best one. When moving it changes nothing the camera sees (the back is hidden
by the object itself or by something in front), it is guessed: the box is made as deep as it is
wide, capped, and the side is listed in ``BoxFit.guessed``.

Frames: the camera optical frame (the camera at the origin), metres; pixels at full resolution.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

from labelbot.service.geometry.boxfit import BoxFit
from labelbot.service.geometry.colour import ColourModel
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.lens import pixel_rays, project_points
from labelbot.wire.types import CameraIntrinsics


@dataclass(frozen=True)
class ExtentSettings:
    max_grow_m: float = 0.8           # a hidden side moves out at most this far
    step_m: float = 0.01
    see_weight: float = 2.0           # a see-through pixel costs this many object pixels
    see_margin_m: float = 0.03        # a reading this far beyond the box's surface is see-through
    pixel_step: int = 2               # evidence read at every other pixel
    min_gain: int = 6                 # fewer object pixels gained than this: the side is unseen
    guess_max_m: float = 0.5


@dataclass(frozen=True)
class Evidence:
    """The image around the object: per pixel (a ROI, every ``step``-th pixel) its ray, its reading
    and whether it is the object's."""

    u0: int
    v0: int
    step: int
    rays: np.ndarray          # (n, 3) unit-z rays (x/z, y/z, 1)
    z: np.ndarray             # (n,) depth m, 0 = none
    obj: np.ndarray           # (n,) bool: the object's pixel
    shape: tuple[int, int]    # the ROI's (rows, cols) at the step


def _colour_holes(color_rgb: np.ndarray, depth_ok: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """Pixels without a reading, of one of the object's colours up to its shading
    (:class:`~labelbot.service.geometry.colour.ColourModel`), connected to the object (ROI arrays)."""
    if int(obj.sum()) < 20 or depth_ok.all():
        return np.zeros_like(obj)
    model = ColourModel.fit(color_rgb[obj])
    if model is None:
        return np.zeros_like(obj)
    holes = ~depth_ok
    cand = obj.copy()
    cand[holes] = model.matches(color_rgb[holes])
    n, lbl = cv2.connectedComponents(cand.astype(np.uint8), connectivity=8)
    keep = np.zeros(n, bool)
    keep[np.unique(lbl[obj])] = True
    keep[0] = False
    return keep[lbl] & ~obj


def gather_evidence(color_rgb: np.ndarray, depth_mm: np.ndarray, intr: CameraIntrinsics, obj_full: np.ndarray,
                    roi: tuple[int, int, int, int], settings: ExtentSettings | None = None) -> Evidence:
    """The evidence in ``roi`` = (u0, v0, u1, v1) for the object's pixels ``obj_full`` (H, W)."""
    s = settings or ExtentSettings()
    u0, v0, u1, v1 = roi
    k = s.pixel_step
    sl = (slice(v0, v1, k), slice(u0, u1, k))
    z = np.asarray(depth_mm)[sl].astype(np.float64) * 0.001
    obj = np.asarray(obj_full)[sl] & (z > 0)
    holes = _colour_holes(np.asarray(color_rgb)[sl], z > 0, obj)
    r = pixel_rays(intr)[sl]
    rays = np.concatenate([r, np.ones(r.shape[:2] + (1,))], axis=2).reshape(-1, 3)
    return Evidence(u0, v0, k, rays, z.reshape(-1), (obj | holes).reshape(-1), (int(r.shape[0]), int(r.shape[1])))


def _entry_t(rays: np.ndarray, T_camera_object: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Per ray (camera at the origin, direction with z = 1): the depth z where it enters the box, inf if never."""
    R, t = T_camera_object[:3, :3], T_camera_object[:3, 3]
    o = -R.T @ t                               # the camera in the object frame
    d = rays @ R                               # the rays in the object frame
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    lo = np.nanmax(np.minimum(t1, t2), axis=1)
    hi = np.nanmin(np.maximum(t1, t2), axis=1)
    lo = np.maximum(lo, 0.0)
    return np.where(hi >= lo, lo, np.inf)


def _score(ev: Evidence, T: np.ndarray, dims: np.ndarray, s: ExtentSettings) -> tuple[int, int]:
    """(object pixels, see-through pixels) inside the box's silhouette."""
    t = _entry_t(ev.rays, T, dims / 2.0)
    inside = np.isfinite(t)
    obj = int(np.count_nonzero(inside & ev.obj))
    see = int(np.count_nonzero(inside & ~ev.obj & (ev.z > 0) & (ev.z > t + s.see_margin_m)))
    return obj, see


def _moved(fit: BoxFit, axis: int, sign: float, grow: float) -> tuple[np.ndarray, np.ndarray]:
    """The box with its side (axis, sign) moved out by ``grow``: (T, dims)."""
    dims = fit.dimensions_m.copy()
    dims[axis] += grow
    T = fit.T_camera_object.copy()
    T[:3, 3] = T[:3, 3] + T[:3, axis] * (sign * grow / 2.0)
    return T, dims


def hidden_sides(fit: BoxFit) -> list[tuple[int, float]]:
    """The horizontal sides (axis, sign) whose outward normal points away from the camera."""
    out = []
    T = fit.T_camera_object
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            n = sign * T[:3, axis]
            face = T[:3, 3] + n * fit.dimensions_m[axis] / 2.0
            if n @ (-face) < 0:                  # the camera (origin) is behind the face
                out.append((axis, sign))
    return out


def _subset(ev: Evidence, keep: np.ndarray) -> Evidence:
    return Evidence(ev.u0, ev.v0, ev.step, ev.rays[keep], ev.z[keep], ev.obj[keep], ev.shape)


def max_grow(fit: BoxFit, s: ExtentSettings) -> float:
    """How far a hidden side may move: up to twice the box's largest visible size (20 cm at least)."""
    return float(min(s.max_grow_m, 2.0 * max(float(fit.dimensions_m.max()), 0.2)))


def _search(fit: BoxFit, ev: Evidence, axis: int, sign: float, s: ExtentSettings) -> float | None:
    """The best outward move of side (axis, sign), coarse to fine; None when nothing the camera sees
    changes with it."""
    top = max_grow(fit, s)
    T_max, dims_max = _moved(fit, axis, sign, top)
    sub = _subset(ev, np.isfinite(_entry_t(ev.rays, T_max, dims_max / 2.0)))

    def score(g: float) -> tuple[float, int, int]:
        T, dims = _moved(fit, axis, sign, g)
        obj, see = _score(sub, T, dims, s)
        return obj - s.see_weight * see, obj, see

    coarse = np.arange(0.0, top + 1e-9, 4 * s.step_m)
    scores = [score(float(g)) for g in coarse]
    k = int(np.argmax([x[0] for x in scores]))
    fine = np.arange(max(0.0, coarse[k] - 3 * s.step_m), min(top, coarse[k] + 3 * s.step_m) + 1e-9, s.step_m)
    fine_scores = [score(float(g)) for g in fine]
    j = int(np.argmax([x[0] for x in fine_scores]))
    gained = fine_scores[j][1] - scores[0][1]
    seen = max(x[2] for x in scores) > scores[0][2] + s.min_gain
    if gained < s.min_gain and not seen:
        return None
    return float(fine[j])


def bound_hidden_sides(fit: BoxFit, ev: Evidence | None, sides: list[tuple[int, float]],
                       settings: ExtentSettings | None = None) -> BoxFit:
    """The box with each of ``sides`` (hidden, its extent not seen) moved to where the image says it
    ends, or guessed (``ev`` None: the camera cannot see past it)."""
    s = settings or ExtentSettings()
    for axis, sign in sides:
        grow = None if ev is None else _search(fit, ev, axis, sign, s)
        if grow is None:
            other = fit.dimensions_m[1 - axis]
            target = min(max(other, fit.dimensions_m[axis]), s.guess_max_m)
            grow = max(0.0, float(target - fit.dimensions_m[axis]))
            fit.guessed.append(f"{'+' if sign > 0 else '-'}{'xy'[axis]}")
        T, dims = _moved(fit, axis, sign, grow)
        fit = BoxFit(T, dims, fit.shape, fit.yaw_source, fit.guessed, fit.faces)
    return fit


def evidence_roi(fit: BoxFit, intr: CameraIntrinsics, grow_m: float) -> tuple[int, int, int, int] | None:
    """The image rectangle of the box grown by ``grow_m`` on every side (clipped), or None."""
    corners = box_corners(fit.T_camera_object, fit.dimensions_m + 2.0 * grow_m)
    if np.any(corners[:, 2] <= 0.1):
        corners = corners[corners[:, 2] > 0.1]
        if len(corners) == 0:
            return None
    uv = project_points(corners, intr)
    uv = uv[np.all(np.isfinite(uv), axis=1)]
    if len(uv) == 0:
        return None
    u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [intr.width, intr.height])
    u1, v1 = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 1, 0, [intr.width, intr.height])
    if u1 - u0 < 2 or v1 - v0 < 2:
        return None
    return int(u0), int(v0), int(u1), int(v1)


def fit_sides_to_image(fit: BoxFit, ev: Evidence, settings: ExtentSettings | None = None,
                       moves_m: tuple[float, float] = (-0.01, 0.03), step_m: float = 0.002) -> BoxFit:
    """Each horizontal side moved (within ``moves_m``: in a little, out more) to where the box's
    silhouette best covers the object's pixels and least of what lies past it. The depth points stop
    short of an object's outline (its edge pixels have no reading or a flying one), so a box fitted to
    them alone is about a centimetre small on every side the camera sees the outline of."""
    # the outline's own pixels are mixed (no reading, flying ones): one see-through pixel weighs as one
    # of the object's, so the side settles on the outline, not a pixel inside it
    s = dataclasses.replace(settings or ExtentSettings(), see_weight=1.0)
    moves = np.arange(moves_m[0], moves_m[1] + 1e-9, step_m)
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            if f"{'+' if sign > 0 else '-'}{'xy'[axis]}" in fit.faces:
                continue                          # its own face's depth places it better than any outline
            T_max, dims_max = _moved(fit, axis, sign, float(moves[-1]))
            sub = _subset(ev, np.isfinite(_entry_t(ev.rays, T_max, dims_max / 2.0)))
            if len(sub.z) == 0:
                continue
            scores = []
            for g in moves:
                T, dims = _moved(fit, axis, sign, float(g))
                if dims[axis] <= 0.01:
                    scores.append(-np.inf)
                    continue
                obj, see = _score(sub, T, dims, s)
                scores.append(obj - s.see_weight * see)
            best = int(np.argmax(scores))
            at_zero = scores[int(np.argmin(np.abs(moves)))]
            if scores[best] - at_zero < 2:        # a side is a thin strip of the image: two pixels decide
                continue
            T, dims = _moved(fit, axis, sign, float(moves[best]))
            fit = BoxFit(T, dims, fit.shape, fit.yaw_source, fit.guessed, fit.faces)
    return fit
