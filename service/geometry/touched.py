"""The object under a touch, found in a surface grid: its cells and the support it stands on.

Steps of :func:`~labelbot.service.geometry.proposal.propose_box` (docs/geometry.md, "One touch"):
the support the object *stands on* (of the horizontal planes below the touch, the highest one its
lowest cells rest on with nothing of it running on below the plane), the cells linked to the touch
above it (``segment.grow``), what stands on its top and is another colour left out, parts on its
top of its own colour taken in (a handle), and the refusals (a wall, the floor, the image border).
A touch on a surface without depth readings (a dark face, a top seen at a grazing angle) is carried
through the pixels of its colour to the nearest readings.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from labelbot.service.geometry.boxfit import horizontal_frame
from labelbot.service.geometry.colour import ColourModel, chromaticity
from labelbot.service.geometry.lens import pixel_rays
from labelbot.service.geometry.segment import SegmentSettings, crease_cells, find_seed, grow
from labelbot.service.geometry.support import Plane, walls
from labelbot.service.geometry.surfaces import SurfaceGrid, depth_noise_m
from labelbot.wire.types import CameraIntrinsics


@dataclass(frozen=True)
class FindSettings:
    segment: SegmentSettings = SegmentSettings()
    support_cut_m: float = 0.012       # cells this close above the support (+ 2 sigma) are the support
    min_height_m: float = 0.015        # a support lies at least this far below the touch
    max_gap_m: float = 0.04            # an object's lowest seen cells lie at most this far above its support
    max_size_m: float = 2.0            # no object is larger than this (a wall, the floor)
    min_cells: int = 25                # an object needs this many grid cells
    border_px: int = 2                 # an object touching the image border this near is cut off
    max_border_share: float = 0.04     # ... when more than this share of its outline lies there
    anchor_reach_m: float = 0.6        # a touch without depth is carried this far through its colour
    on_top_m: float = 0.3              # parts of the object's colour this far above its top are its own
    support_reach_m: float = 0.5       # a support has cells this near the object, across (not a far plane)
    split_chroma: float = 0.08         # two colour clusters this far apart in chromaticity may be two objects


@dataclass(frozen=True)
class TouchScene:
    """What every step reads: the grid, gravity, the planes, the folds, the touch."""

    grid: SurfaceGrid
    up: np.ndarray
    planes: list[Plane]
    creases: np.ndarray
    f_px: float
    touch_m: np.ndarray
    touch_cell: tuple[int, int]
    intr: CameraIntrinsics
    walls: np.ndarray                  # (h, w) bool cells on a wall (support.walls)

    def heights(self, plane: Plane) -> np.ndarray:
        return plane.height(self.grid.points.astype(np.float64))

    def cut(self, s: FindSettings) -> np.ndarray:
        """Per cell: how far above the support a cell must be to be the object's."""
        return s.support_cut_m + 2.0 * depth_noise_m(self.grid.z.astype(np.float64))


def dilate(mask: np.ndarray, r: int) -> np.ndarray:
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(mask.astype(np.uint8), k).astype(bool)


def cell_m(scene: TouchScene) -> float:
    return scene.grid.stride * float(scene.touch_m[2]) / scene.f_px


def bottom_hidden(scene: TouchScene, cells: np.ndarray, h: np.ndarray) -> bool:
    """Is the object's lowest part hidden behind something nearer the camera (so that its bottom
    may reach down to a support the camera cannot see it touch)?"""
    g = scene.grid
    low = cells & (h <= float(np.quantile(h[cells], 0.02)) + 0.02)
    ring = dilate(low, max(2, g.smooth_px)) & ~cells & g.valid
    if not ring.any():
        return False
    z_obj = float(np.median(g.z[low]))
    return float(np.mean(g.z[ring] < z_obj - 0.05)) >= 0.4


def stands_on(scene: TouchScene, cells: np.ndarray, plane: Plane, h: np.ndarray, s: FindSettings) -> bool:
    """Does the object (``cells``, grown above ``plane``) stand on it?

    No when none of the plane's cells lies within ``support_reach_m`` of the object across (a
    plane at about that height elsewhere in the room: another object's top, on which a scrap of the
    object grown above it, too small to show where it ends, would otherwise "stand"), no when its
    lowest cells float well above the plane (unless something nearer hides its bottom), and no when
    its surface runs on below the plane right under its lowest cells (the laptop beside a box is not
    standing on the box's top; a table's front face runs on past the top of a small box in front of it).
    """
    g = scene.grid
    if not plane_near(scene, cells, plane, s.support_reach_m):
        return False
    noise = 2.0 * depth_noise_m(g.z.astype(np.float64))
    cut = scene.cut(s)
    lowest = float(np.quantile(h[cells], 0.02))
    # the fold where it meets the support is left out of it: about two smoothing windows
    fold_m = 2.0 * g.smooth_px * g.stride * float(np.median(g.z[cells])) / scene.f_px
    if lowest > float(np.median(cut[cells])) + fold_m + s.max_gap_m and not bottom_hidden(scene, cells, h):
        return False
    band = cells & (h < cut + 0.03)
    if int(band.sum()) < 5:
        return True
    under = g.valid & ~plane.inliers & (h < -np.maximum(0.01, noise)) & (h > -0.10)
    if not under.any():
        return True
    R = horizontal_frame(plane.normal)[:2]
    tree = cKDTree(g.points[band].astype(np.float64) @ R.T)
    d, _ = tree.query(g.points[under].astype(np.float64) @ R.T, distance_upper_bound=0.02)
    running_on = int(np.count_nonzero(np.isfinite(d)))
    return running_on <= max(10, int(0.2 * band.sum()))


def plane_near(scene: TouchScene, cells: np.ndarray, plane: Plane, reach_m: float) -> bool:
    """Does the plane have a cell within ``reach_m`` of the object's cells' footprint, across (the
    object's bounding rectangle in the plane's horizontal frame, grown by ``reach_m``)?"""
    R = horizontal_frame(plane.normal)[:2]
    obj = scene.grid.points[cells].astype(np.float64) @ R.T
    if len(obj) == 0 or not plane.inliers.any():
        return False
    lo, hi = obj.min(axis=0) - reach_m, obj.max(axis=0) + reach_m
    on = scene.grid.points[plane.inliers].astype(np.float64) @ R.T
    return bool(np.any(np.all((on >= lo) & (on <= hi), axis=1)))


NO_DEPTH = "there is no depth reading at or near the touched point (a dark or shiny surface, or too far)"


def make_scene(grid: SurfaceGrid, up: np.ndarray, planes: list[Plane], touch_m: np.ndarray,
               touch_px: tuple[float, float], intr: CameraIntrinsics, s: FindSettings,
               color_rgb: np.ndarray, depth_mm: np.ndarray) -> TouchScene | None:
    """The scene of a touch; a touch without readings around it is carried through the pixels of
    its colour to the nearest surface with readings (None: there is none within ``anchor_reach_m``)."""
    f = 0.5 * (intr.fx + intr.fy)
    scene = TouchScene(grid, up, planes, crease_cells(grid, s.segment), f, touch_m, grid.to_grid(*touch_px), intr,
                       walls(grid, up))
    if find_seed(grid, grid.valid, touch_m, scene.touch_cell, f, s.segment) is not None:
        return scene
    anchor = anchor_through_colour(color_rgb, depth_mm, intr, touch_px, touch_m, s)
    if anchor is None:
        return None
    a_px, a_m = anchor
    cell = grid.to_grid(*a_px)
    # the reading the colour led to lies on the surface's outline (a fold's or an edge's band, where the
    # growth cannot start): the nearest cell off it, within 8 cm, is where the object is taken from
    wide = SegmentSettings(**{**s.segment.__dict__, "seed_radius_m": 0.08})
    inner = find_seed(grid, grid.valid & ~scene.creases & ~scene.walls, a_m, cell, f, wide)
    if inner is not None:
        cell = inner
        a_m = grid.points[inner].astype(np.float64)
    return TouchScene(grid, up, planes, scene.creases, f, a_m, cell, intr, scene.walls)


def anchor_through_colour(color_rgb: np.ndarray, depth_mm: np.ndarray, intr: CameraIntrinsics,
                          touch_px: tuple[float, float], touch_m: np.ndarray,
                          s: FindSettings) -> tuple[tuple[float, float], np.ndarray] | None:
    """The pixel and 3D point of the reading nearest the touch that the touched pixel's colour
    leads to through pixels without readings (a dark face, a top seen at a grazing angle)."""
    H, W = intr.height, intr.width
    reach = int(math.ceil(s.anchor_reach_m * 0.5 * (intr.fx + intr.fy) / max(float(touch_m[2]), 0.1)))
    u, v = int(round(touch_px[0])), int(round(touch_px[1]))
    u0, u1, v0, v1 = max(0, u - reach), min(W, u + reach + 1), max(0, v - reach), min(H, v + reach + 1)
    color = np.asarray(color_rgb)[v0:v1, u0:u1]
    z = np.asarray(depth_mm)[v0:v1, u0:u1]
    r = max(2, min(6, reach // 20))
    window = (slice(max(0, v - v0 - r), v - v0 + r + 1), slice(max(0, u - u0 - r), u - u0 + r + 1))
    patch, dark = color[window].reshape(-1, 3), (z[window] == 0).reshape(-1)
    # the touched surface is the one without readings: its colours, not those of a surface with readings
    # that the patch reaches too (a wall behind a table top's far edge)
    if int(dark.sum()) >= 9:
        patch = patch[dark]
    model = ColourModel.fit(np.repeat(patch, 1 + 20 // max(1, len(patch)), axis=0))
    if model is None:
        return None
    region = (z == 0) & model.matches(color)
    n, lbl = cv2.connectedComponents(region.astype(np.uint8), connectivity=8)
    k = lbl[v - v0, u - u0]
    if k == 0:
        return None
    # readings of its colour at the region's border, on a surface (most pixels around them outside the
    # region read depth, at about its depth), not a scrap or a flying pixel at an edge; the region itself
    # is left out of those shares, else no reading along a straight border would pass (half of its
    # window is the region)
    inside = lbl == k
    box = (9, 9)
    read = (z > 0) & ~inside
    outside = cv2.boxFilter((~inside).astype(np.float32), -1, box, normalize=False)
    reads = cv2.boxFilter(read.astype(np.float32), -1, box, normalize=False)
    z_m = z.astype(np.float32) * 0.001
    mean_z = cv2.boxFilter(np.where(read, z_m, 0.0).astype(np.float32), -1, box, normalize=False) \
        / np.maximum(reads, 1.0)
    dense = (reads >= 0.7 * np.maximum(outside, 1.0)) & (np.abs(z_m - mean_z) <= np.maximum(0.03, 0.02 * z_m))
    border = dilate(inside, 2) & (z > 0) & model.matches(color) & dense
    bv, bu = np.nonzero(border)
    if len(bv) == 0:
        return None
    zz = z[bv, bu].astype(np.float64) * 0.001
    rays = pixel_rays(intr)[bv + v0, bu + u0]
    pts = np.column_stack([rays * zz[:, None], zz])
    d = np.linalg.norm(pts - touch_m, axis=1)
    best = int(np.argmin(d))
    if d[best] > s.anchor_reach_m:
        return None
    return (float(bu[best] + u0), float(bv[best] + v0)), pts[best]


def find_object(scene: TouchScene, s: FindSettings) -> tuple[np.ndarray, Plane | None] | str:
    """The object's cells and the plane it stands on (None: none seen), or why there is none."""
    g = scene.grid
    base = g.valid & ~scene.creases & ~scene.walls
    wall = on_wall(scene, s)
    if wall:
        return wall
    cut = scene.cut(s)
    for plane in scene.planes:             # highest first
        if plane.height(scene.touch_m) <= s.min_height_m:
            continue
        h = scene.heights(plane)
        allowed = base & (h > cut)
        grown = grow_near(scene, allowed, s)
        if grown is None:
            continue
        cells = grown[1]
        if stands_on(scene, cells, plane, h, s):
            return cells, plane
    seed = find_seed(g, base, scene.touch_m, scene.touch_cell, scene.f_px, s.segment)
    if seed is None:
        return ("I cannot follow the surface at the touched point (an edge, a fold or noisy depth): "
                "touch the middle of a face")
    on_plane = [p for p in scene.planes if p.inliers[seed] and abs(p.height(scene.touch_m)) <= s.min_height_m]
    if on_plane:
        return "that is the floor or a table top, not an object standing on it: touch the object itself"
    grown = grow_near(scene, base, s)
    assert grown is not None, "a seed exists"
    return _without_flat_bottom(scene, grown[1], grown[0], s)


def grow_near(scene: TouchScene, allowed: np.ndarray, s: FindSettings,
              tries: int = 6) -> tuple[tuple[int, int], np.ndarray] | None:
    """(seed, cells) of the object at the touch: grown from the allowed cell nearest the touched point,
    or, when that is a scrap (fewer than ``min_cells``: a sliver between an edge's band and a fold, next
    to a touch near an edge), from the next nearest cells within the seed radius not in a scrap already;
    None when no allowed cell is near."""
    g = scene.grid
    seed = find_seed(g, allowed, scene.touch_m, scene.touch_cell, scene.f_px, s.segment)
    if seed is None:
        return None
    best = (seed, grow(g, allowed, seed, scene.f_px, s.segment))
    left = allowed & ~best[1]
    for _ in range(tries - 1):
        if int(best[1].sum()) >= s.min_cells:
            break
        nxt = find_seed(g, left, scene.touch_m, scene.touch_cell, scene.f_px, s.segment)
        if nxt is None:
            break
        cells = grow(g, allowed, nxt, scene.f_px, s.segment)
        left &= ~cells
        if int(cells.sum()) > int(best[1].sum()):
            best = (nxt, cells)
    return best


def _without_flat_bottom(scene: TouchScene, cells: np.ndarray, seed: tuple[int, int],
                         s: FindSettings) -> tuple[np.ndarray, Plane | None]:
    """The object when no plane was found under it: a table seen at a grazing angle (too few of its cells
    face up to make a plane) joins the object as a flat layer at its bottom. When a fifth of the cells lie
    within 2 cm of the lowest ones, that layer is the support (its median height, along ``up``) and the
    cells near it are left out. When the layer is not flat (fewer than twice the cells of the 2 cm above
    it: the lower part of a small box's front face, whose heights run on evenly, with the table under it
    unseen) the cells near it are left out as well (the fold where it meets the table), but the support
    is at the lowest cells: the median of that band put a tea pack's bottom a centimetre high."""
    g = scene.grid
    if int(cells.sum()) < 4 * s.min_cells:
        return cells, None
    h = g.points.astype(np.float64) @ scene.up
    low = float(np.quantile(h[cells], 0.02))
    layer = cells & (h <= low + 0.02)
    above_layer = cells & (h > low + 0.02) & (h <= low + 0.04)
    if int(layer.sum()) < 0.2 * int(cells.sum()):
        return cells, None
    level = float(np.median(h[layer]))
    above = cells & (h > level + s.support_cut_m + 2.0 * depth_noise_m(g.z.astype(np.float64)))
    if int(layer.sum()) < 2 * int(above_layer.sum()):     # not a flat layer: the object's own bottom
        level = low
    if not above[seed]:
        return cells, None                 # the touch is on the flat part: it is what was touched
    return grow(g, above, seed, scene.f_px, s.segment), Plane(np.asarray(scene.up, float), level, layer,
                                                               int(layer.sum()))


def on_wall(scene: TouchScene, s: FindSettings) -> str:
    """Why the touch is on a wall (support.walls: a vertical plane wider or taller than any object's
    face), or ""."""
    g = scene.grid
    seed = find_seed(g, g.valid, scene.touch_m, scene.touch_cell, scene.f_px, s.segment)
    if seed is None or not scene.walls[seed]:
        return ""
    near = find_seed(g, g.valid & ~scene.walls, scene.touch_m, scene.touch_cell, scene.f_px,
                     SegmentSettings(**{**s.segment.__dict__, "seed_radius_m": 0.015}))
    if near is not None:
        return ""                          # an object's face right at the wall: the object is meant
    return "that is a wall, not an object in front of it: touch the object itself"


def _colours(color_rgb: np.ndarray, grid: SurfaceGrid, cells: np.ndarray) -> ColourModel | None:
    i, j = np.nonzero(cells)
    u, v = grid.to_full(i, j)
    return ColourModel.fit(np.asarray(color_rgb)[v, u])


def _same_colour(color_rgb: np.ndarray, grid: SurfaceGrid, a: np.ndarray, b: np.ndarray) -> bool:
    """Do most of the pixels of cells ``a`` have one of the colours of cells ``b``?"""
    model = _colours(color_rgb, grid, b)
    if model is None:
        return False
    i, j = np.nonzero(a)
    u, v = grid.to_full(i, j)
    return float(np.mean(model.matches(np.asarray(color_rgb)[v, u]))) >= 0.6


def drop_things_on_top(scene: TouchScene, cells: np.ndarray, support: Plane | None, color_rgb: np.ndarray,
                        s: FindSettings) -> np.ndarray:
    """The object without what stands on its top (a lamp on a night stand, bottles on a table) when
    the touch is below that top and the thing on it has another colour than the object."""
    if support is None:
        return cells
    g = scene.grid
    h = scene.heights(support)
    up_facing = cells & g.has_normal & (g.normals.astype(np.float64) @ scene.up > math.cos(math.radians(15.0)))
    if int(up_facing.sum()) < s.min_cells:
        return cells
    # the object's top: the highest height at which a large share of its up-facing cells lie
    hist, edges = np.histogram(h[up_facing], bins=max(1, int(math.ceil(float(np.ptp(h[up_facing])) / 0.01)) + 1))
    big = np.nonzero(hist >= max(s.min_cells, 0.25 * hist.max()))[0]
    if len(big) == 0:
        return cells
    top = float(edges[big[-1] + 1])
    cut = scene.cut(s)
    if support.height(scene.touch_m) > top + 0.5 * float(np.median(cut[cells])):
        return cells                       # the touch is on the thing on top: it is the object
    allowed = cells & (h <= top + cut)
    seed = find_seed(g, allowed, scene.touch_m, scene.touch_cell, scene.f_px, s.segment)
    if seed is None:
        return cells
    lower = grow(g, allowed, seed, scene.f_px, s.segment)
    above = cells & ~lower
    if int(above.sum()) < s.min_cells:
        return cells
    return cells if _same_colour(color_rgb, g, above, lower) else lower


def too_big_or_cut(scene: TouchScene, cells: np.ndarray, support: Plane | None, s: FindSettings) -> str:
    """Why the cells are not one object (a wall, the floor, cut by the image border), or ""."""
    g = scene.grid
    n = int(cells.sum())
    if n < s.min_cells:
        return f"I see only {n} depth readings on it: it is too small or too far for one touch"
    p = g.points[cells].astype(np.float64)
    q = p @ horizontal_frame(scene.up).T
    ext = np.quantile(q, 0.99, axis=0) - np.quantile(q, 0.01, axis=0)
    wide = float(max(ext[0], ext[1]))
    if wide > s.max_size_m or ext[2] > s.max_size_m:
        nq = g.normals[cells].astype(np.float64) @ scene.up
        vertical = float(np.mean(np.abs(nq) < 0.3))
        what = ("it merges with the wall" if vertical > 0.5 else
                "it runs on into the floor or a large surface")
        return f"{what}: the surface under the touch spans {max(wide, float(ext[2])):.1f} m, more than any object"
    h, w = g.shape
    full_h, full_w = scene.intr.height, scene.intr.width
    i, j = np.nonzero(cells)
    u, v = g.to_full(i, j)
    edge = (u <= s.border_px + g.stride) | (v <= s.border_px + g.stride) \
        | (u >= full_w - 1 - s.border_px - g.stride) | (v >= full_h - 1 - s.border_px - g.stride)
    outline = cells & ~cv2.erode(cells.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    if int(edge.sum()) > s.max_border_share * max(1, int(outline.sum())):
        return "it runs out of the camera's view: move the robot back so that all of it is seen"
    roi_edge = (i == 0) | (j == 0) | (i == h - 1) | (j == w - 1)
    if roi_edge.any() and not edge[roi_edge].all():
        return "it runs on further than the region I look at around the touch: larger than any object"
    return ""


def attached_on_top(scene: TouchScene, cells: np.ndarray, T_camera_object: np.ndarray, dimensions_m: np.ndarray,
                    color_rgb: np.ndarray, s: FindSettings) -> np.ndarray:
    """The object with the parts on top of its box (``T_camera_object``, ``dimensions_m``) that have its
    colour and touch it in the image, up to ``on_top_m`` above it: a toolbox's handle, whose posts are
    narrower than the band a fold leaves out where they meet the lid."""
    g = scene.grid
    model = _colours(color_rgb, g, cells)
    if model is None:
        return cells
    T_oc = np.linalg.inv(T_camera_object)
    p = g.points.astype(np.float64) @ T_oc[:3, :3].T + T_oc[:3, 3]
    half = np.asarray(dimensions_m, float) / 2.0
    over = g.valid & ~cells & np.all(np.abs(p[..., :2]) <= half[:2] + 0.01, axis=2) \
        & (p[..., 2] > half[2] - 0.01) & (p[..., 2] <= half[2] + s.on_top_m)
    if int(over.sum()) < 5:
        return cells
    i, j = np.nonzero(over)
    u, v = g.to_full(i, j)
    keep = model.matches(np.asarray(color_rgb)[v, u])
    over[i[~keep], j[~keep]] = False
    # only what touches the object in the image (8-connected through such cells)
    n, lbl = cv2.connectedComponents((over | cells).astype(np.uint8), connectivity=8)
    joined = np.isin(lbl, np.unique(lbl[cells])) & over
    return cells | joined if int(joined.sum()) >= 5 else cells


def cells_full(scene: TouchScene, cells: np.ndarray) -> np.ndarray:
    """The cells as full-resolution pixels (each cell's stride x stride block)."""
    g, intr = scene.grid, scene.intr
    out = np.zeros((intr.height, intr.width), bool)
    i, j = np.nonzero(cells)
    u, v = g.to_full(i, j)
    for du in range(g.stride):
        for dv in range(g.stride):
            out[np.minimum(v + dv, intr.height - 1), np.minimum(u + du, intr.width - 1)] = True
    return out


def split_by_colour(scene: TouchScene, cells: np.ndarray, color_rgb: np.ndarray, s: FindSettings) -> np.ndarray:
    """The touched one of two objects that the geometry does not part (two boxes side by side, their
    fronts flush): when the cells' colours fall in two clusters of clearly different chromaticity
    (shading does not split an object) that each lie in one piece, the touched piece. A printed box
    is many small pieces of its colours, not two, and stays whole."""
    g = scene.grid
    i, j = np.nonzero(cells)
    if len(i) < 4 * s.min_cells:
        return cells
    u, v = g.to_full(i, j)
    chroma, bright = chromaticity(np.asarray(color_rgb)[v, u])
    lit = bright >= 60
    if int(lit.sum()) < 2 * s.min_cells:
        return cells
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1e-4)
    _, labels, centres = cv2.kmeans(chroma.astype(np.float32), 2, None, crit, 2, cv2.KMEANS_PP_CENTERS)
    if float(np.linalg.norm(centres[0] - centres[1])) < s.split_chroma:
        return cells
    parts = []
    for k in (0, 1):
        part = np.zeros(g.shape, bool)
        part[i[labels.ravel() == k], j[labels.ravel() == k]] = True
        n, lbl, stats, _ = cv2.connectedComponentsWithStats(part.astype(np.uint8), connectivity=4)
        if n < 2:
            return cells
        big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        if stats[big, cv2.CC_STAT_AREA] < 0.9 * part.sum() or part.sum() < 0.15 * len(i):
            return cells
        parts.append(lbl == big)
    ti, tj = scene.touch_cell
    for part in parts:
        if dilate(part, 2)[ti, tj]:
            return part
    return cells


def reclaim_folds(scene: TouchScene, cells: np.ndarray, support: Plane | None, color_rgb: np.ndarray,
                  s: FindSettings) -> np.ndarray:
    """The object with its side of the folds where it meets a wall or a neighbour: the fold's band is
    left out of the growth, which cuts a narrow face seen at a grazing angle (a box's top against a
    wall) short by the band's width. Taken back: fold cells next to the object, not on a wall, above
    the support, not above the object's own top (the wall's side of the band lies above it) and of the
    object's colours (not the side of a neighbour or of a thing standing on it)."""
    g = scene.grid
    if support is None or not cells.any():
        return cells
    h = scene.heights(support)
    top = float(np.quantile(h[cells], 0.98))
    band = scene.creases & g.valid & ~scene.walls & ~cells & dilate(cells, g.smooth_px + 1) \
        & (h > scene.cut(s)) & (h <= top + 0.01) & ~support.inliers
    model = _colours(color_rgb, g, cells)
    if model is None or not band.any():
        return cells
    i, j = np.nonzero(band)
    u, v = g.to_full(i, j)
    mine = model.matches(np.asarray(color_rgb)[v, u])       # not the neighbour's or the lamp's side
    out = cells.copy()
    out[i[mine], j[mine]] = True
    return out
