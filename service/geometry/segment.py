"""The surface connected to a touched point: region growing over a surface grid with geometric cuts.

Two neighbouring cells of a :class:`~labelbot.service.geometry.surfaces.SurfaceGrid` are linked when
both may belong to the object (``allowed``: a reading, above the support, not the person) and

* their depths are continuous: the jump is within the depth noise plus what a surface seen at up to
  75 deg from its normal steps per cell (a larger jump is a depth edge: an object in front of a wall,
  flying pixels between them), and
* the surface between them is not concave: the normals either side of the link, ``m`` cells apart
  (``m`` = the normals' smoothing window, so the turn of a crease is seen whole, not spread thinly
  over many links), turn towards each other by less than ``concave`` (``(n_b - n_a) · d̂``).
  A convex object's faces meet at convex edges; where it meets its support, a wall or a neighbour
  the surface folds inwards (a valley seen from the camera). Where a side has no normal (the band
  along a depth edge, a hole) the link needs a tighter depth continuity instead.

The object is the connected set of linked cells containing the seed (breadth-first search on the
sparse link graph).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order

from labelbot.service.geometry.surfaces import SurfaceGrid, depth_noise_m


@dataclass(frozen=True)
class SegmentSettings:
    jump_sigma: float = 3.0          # depth continuity: this many noise sigmas ...
    grazing_deg: float = 75.0        # ... plus the step of a surface seen this far from its normal
    tight_grazing_deg: float = 50.0  # without normals on both sides
    concave: float = 0.12            # (n_b - n_a) · d̂ below -this is a fold inwards: cut
    seed_radius_m: float = 0.04      # a seed cell lies within this of the touched point


def _shift(a: np.ndarray, di: int, dj: int, fill: float | bool = 0) -> np.ndarray:
    """``out[i, j] = a[i + di, j + dj]`` (``fill`` outside)."""
    out = np.full_like(a, fill)
    h, w = a.shape[:2]
    si0, si1 = max(0, -di), min(h, h - di)
    sj0, sj1 = max(0, -dj), min(w, w - dj)
    if si1 > si0 and sj1 > sj0:
        out[si0:si1, sj0:sj1] = a[si0 + di:si1 + di, sj0 + dj:sj1 + dj]
    return out


def crease_cells(grid: SurfaceGrid, settings: SegmentSettings | None = None) -> np.ndarray:
    """(h, w) bool: cells on a concave fold, seen across them in any of four directions.

    Across a cell c along a direction e, the normals ``m`` cells either side (``m`` = the normals'
    smoothing window) turn towards each other by ``(n(c + m e) - n(c - m e)) · d̂``; below
    ``-concave`` the surface folds inwards there. The cells of a fold make a band about ``2 m`` wide,
    closed in every direction, so one missed link cannot join what the fold parts.
    """
    s = settings or SegmentSettings()
    m = grid.smooth_px
    out = np.zeros(grid.shape, bool)
    for di, dj in ((0, 1), (1, 0), (1, 1), (1, -1)):
        pa, pb = _shift(grid.points, -m * di, -m * dj), _shift(grid.points, m * di, m * dj)
        na, nb = _shift(grid.normals, -m * di, -m * dj), _shift(grid.normals, m * di, m * dj)
        ok = _shift(grid.has_normal, -m * di, -m * dj, False) & _shift(grid.has_normal, m * di, m * dj, False)
        d = pb - pa
        dn = np.linalg.norm(d, axis=2)
        fold = np.einsum("ijk,ijk->ij", nb - na, d) / np.maximum(dn, 1e-6)
        out |= ok & (dn > 1e-6) & (fold < -s.concave)
    return out


def link_masks(grid: SurfaceGrid, allowed: np.ndarray, f_px: float,
               settings: SegmentSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(right, down)``: (h, w) bool, cell (i, j) linked to (i, j+1) / (i+1, j). ``allowed`` should
    already leave out the :func:`crease_cells`."""
    s = settings or SegmentSettings()
    z = grid.z.astype(np.float32)
    cell = grid.stride * z / np.float32(f_px)
    sigma = depth_noise_m(z).astype(np.float32)
    loose = s.jump_sigma * sigma + cell * np.float32(math.tan(math.radians(s.grazing_deg)))
    tight = s.jump_sigma * sigma + cell * np.float32(math.tan(math.radians(s.tight_grazing_deg)))
    out = []
    for di, dj in ((0, 1), (1, 0)):
        nb_allowed = _shift(allowed, di, dj, False)
        dz = np.abs(_shift(z, di, dj) - z)
        both_normals = grid.has_normal & _shift(grid.has_normal, di, dj, False)
        link = allowed & nb_allowed & np.where(both_normals, dz <= loose, dz <= tight)
        out.append(link)
    return out[0], out[1]


def hole_links(grid: SurfaceGrid, allowed: np.ndarray, f_px: float, settings: SegmentSettings | None = None,
               max_gap: int = 3) -> dict[tuple[int, int], np.ndarray]:
    """Links over a thin line of cells without a reading (a mug's dark print, a seam): (di, dj) -> (h, w)
    bool, cell (i, j) linked to (i + di, j + dj) across 1 to ``max_gap - 1`` cells that all have no
    reading (never across a fold or an edge, whose cells have readings), when the depths at both ends
    are continuous over the gap."""
    s = settings or SegmentSettings()
    z = grid.z.astype(np.float32)
    cell = grid.stride * z / np.float32(f_px)
    loose = s.jump_sigma * depth_noise_m(z).astype(np.float32) + cell * np.float32(math.tan(math.radians(s.grazing_deg)))
    out: dict[tuple[int, int], np.ndarray] = {}
    for gap in range(2, max_gap + 1):
        for di, dj in ((0, gap), (gap, 0)):
            between = np.ones(grid.shape, bool)
            for k in range(1, gap):
                between &= ~_shift(grid.valid, k * di // gap, k * dj // gap, True)
            far = _shift(allowed, di, dj, False)
            dz = np.abs(_shift(z, di, dj) - z)
            out[(di, dj)] = allowed & far & between & (dz <= gap * loose)
    return out


def grow(grid: SurfaceGrid, allowed: np.ndarray, seed: tuple[int, int], f_px: float,
         settings: SegmentSettings | None = None) -> np.ndarray:
    """The cells (h, w) bool linked to ``seed`` (i, j)."""
    h, w = grid.shape
    right, down = link_masks(grid, allowed, f_px, settings)
    idx = np.arange(h * w).reshape(h, w)
    ri = idx[right]
    di = idx[down]
    rows, cols = [ri, di], [ri + 1, di + w]
    for (di_, dj_), link in hole_links(grid, allowed, f_px, settings).items():
        a = idx[link]
        rows.append(a)
        cols.append(a + di_ * w + dj_)
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    g = coo_matrix((np.ones(len(rows_a), np.int8), (rows_a, cols_a)), shape=(h * w, h * w)).tocsr()
    order = breadth_first_order(g, seed[0] * w + seed[1], directed=False, return_predecessors=False)
    out = np.zeros(h * w, bool)
    out[order] = True
    return out.reshape(h, w)


def find_seed(grid: SurfaceGrid, allowed: np.ndarray, touch_m: np.ndarray, touch_cell: tuple[int, int],
              f_px: float, settings: SegmentSettings | None = None) -> tuple[int, int] | None:
    """The allowed cell nearest the touched point (camera frame), within ``seed_radius_m`` of it;
    ``touch_cell`` is the cell of the touched pixel (the search window's centre)."""
    s = settings or SegmentSettings()
    t = np.asarray(touch_m, np.float64)
    if t[2] <= 0:
        return None
    ci, cj = touch_cell
    r = int(math.ceil(s.seed_radius_m * f_px / (grid.stride * t[2]))) + 2
    h, w = grid.shape
    i0, i1, j0, j1 = max(0, ci - r), min(h, ci + r + 1), max(0, cj - r), min(w, cj + r + 1)
    if i1 <= i0 or j1 <= j0:
        return None
    win = grid.points[i0:i1, j0:j1].astype(np.float64) - t
    d = np.einsum("ijk,ijk->ij", win, win)
    d[~allowed[i0:i1, j0:j1]] = np.inf
    k = int(np.argmin(d))
    if not math.isfinite(float(d.flat[k])) or float(d.flat[k]) > s.seed_radius_m ** 2:
        return None
    di, dj = divmod(k, j1 - j0)
    return i0 + di, j0 + dj
