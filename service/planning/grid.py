"""The floor grid the scan plans on: free, occupied and unknown cells, inflated by the robot's radius.

A :class:`FloorGrid` is axis-aligned in the map frame (REP-103, z up). Each cell is UNKNOWN, FREE (floor seen,
nothing between the floor and the robot's height) or OCCUPIED, and an occupied cell knows how high what occupies
it reaches (``top_m``; infinite where nobody measured it, e.g. a cell a published 2D map marks). A published
``nav_msgs/OccupancyGrid`` (any resolution, origin or yaw) is merged into it cell by cell
(:func:`merge_published`): an obstacle in either is an obstacle; a cell free in either and an obstacle in none is
free. The robot's footprint is a disk of ``radius_m``: :func:`traversable` is the free space its centre may be in,
and :func:`path_lengths` the metres it drives to each cell on it (8-connected, Dijkstra; :func:`path_fields`
from many cells over one :func:`path_graph`).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy import ndimage
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from labelbot.wire.navigation import OccupancyGrid

UNKNOWN, FREE, OCCUPIED = 0, 1, 2


@dataclass(frozen=True)
class FloorGrid:
    """``state[row, col]`` (uint8 UNKNOWN / FREE / OCCUPIED) and ``top_m[row, col]`` (float32, the top of what
    occupies the cell, inf when its height is unknown, 0 elsewhere); rows along y, columns along x; the
    outer corner of cell (0, 0) at ``origin_xy`` in the map frame."""

    resolution_m: float
    origin_xy: tuple[float, float]
    state: np.ndarray
    top_m: np.ndarray

    @classmethod
    def empty(cls, lo_xy: npt.ArrayLike, hi_xy: npt.ArrayLike, resolution_m: float) -> "FloorGrid":
        """An all-unknown grid covering the map rectangle ``lo_xy`` .. ``hi_xy``."""
        lo, hi = np.asarray(lo_xy, float), np.asarray(hi_xy, float)
        w, h = (int(math.ceil(v)) for v in np.maximum((hi - lo) / resolution_m, 1.0))
        return cls(float(resolution_m), (float(lo[0]), float(lo[1])), np.zeros((h, w), np.uint8),
                   np.zeros((h, w), np.float32))

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.state.shape[0]), int(self.state.shape[1]))

    def cells_of(self, xy: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` of map points ``xy`` (N, 2); may lie outside the grid."""
        p = np.asarray(xy, float).reshape(-1, 2)
        return (np.floor((p[:, 1] - self.origin_xy[1]) / self.resolution_m).astype(np.int64),
                np.floor((p[:, 0] - self.origin_xy[0]) / self.resolution_m).astype(np.int64))

    def inside(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return (rows >= 0) & (rows < self.shape[0]) & (cols >= 0) & (cols < self.shape[1])

    def centres(self, rows: npt.ArrayLike, cols: npt.ArrayLike) -> np.ndarray:
        """Map ``(x, y)`` of the centres of cells ``(rows, cols)``, (N, 2)."""
        r, c = np.asarray(rows, float).ravel(), np.asarray(cols, float).ravel()
        return np.stack([self.origin_xy[0] + (c + 0.5) * self.resolution_m,
                         self.origin_xy[1] + (r + 0.5) * self.resolution_m], axis=1)

    def state_at(self, xy: npt.ArrayLike) -> np.ndarray:
        """The state of the cell under each map point (UNKNOWN outside the grid)."""
        rows, cols = self.cells_of(xy)
        ok = self.inside(rows, cols)
        out = np.full(rows.shape, UNKNOWN, np.uint8)
        out[ok] = self.state[rows[ok], cols[ok]]
        return out

    def window(self, lo_xy: npt.ArrayLike, hi_xy: npt.ArrayLike) -> "FloorGrid":
        """The part of the grid over the map rectangle ``lo_xy`` .. ``hi_xy`` (unknown where the grid ends)."""
        out = FloorGrid.empty(lo_xy, hi_xy, self.resolution_m)
        off_c = int(round((out.origin_xy[0] - self.origin_xy[0]) / self.resolution_m))
        off_r = int(round((out.origin_xy[1] - self.origin_xy[1]) / self.resolution_m))
        h, w = out.shape
        r0, r1 = max(off_r, 0), min(off_r + h, self.shape[0])
        c0, c1 = max(off_c, 0), min(off_c + w, self.shape[1])
        origin = (self.origin_xy[0] + off_c * self.resolution_m, self.origin_xy[1] + off_r * self.resolution_m)
        out = replace(out, origin_xy=origin)
        if r0 < r1 and c0 < c1:
            out.state[r0 - off_r:r1 - off_r, c0 - off_c:c1 - off_c] = self.state[r0:r1, c0:c1]
            out.top_m[r0 - off_r:r1 - off_r, c0 - off_c:c1 - off_c] = self.top_m[r0:r1, c0:c1]
        return out

    def to_occupancy(self, stamp_ns: int, frame_id: str = "map") -> OccupancyGrid:
        """As ``nav_msgs/OccupancyGrid`` values: -1 unknown, 0 free, 100 occupied."""
        cells = np.full(self.shape, -1, np.int8)
        cells[self.state == FREE] = 0
        cells[self.state == OCCUPIED] = 100
        return OccupancyGrid(int(stamp_ns), self.resolution_m, (self.origin_xy[0], self.origin_xy[1], 0.0), cells,
                             frame_id)


def merge_published(grid: FloorGrid, published: OccupancyGrid, free_max: int = 25, occupied_min: int = 65,
                    snap_m: float = 0.1) -> FloorGrid:
    """``grid`` with a published map merged in, sampled at each cell's centre: a published value
    ``>= occupied_min`` (a map server's occupied, a costmap's inscribed and lethal) makes the cell occupied
    (of unknown height where the camera did not measure one); ``0 .. free_max`` makes an unknown cell free; -1
    (unknown) and values between leave it as it is. An obstacle of the camera's stays an obstacle, except where
    the map says free within ``snap_m`` of one of its own obstacles: that is the map's wall or furniture seen by
    the camera a few centimetres off (the SLAM error smears it into the room), and the map's cells stand for it."""
    h, w = grid.shape
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    values = published.values_at(grid.centres(rows, cols)).reshape(h, w)
    state, top = grid.state.copy(), grid.top_m.copy()
    occupied = values >= occupied_min
    free = (values >= 0) & (values <= free_max)
    if occupied.any() and snap_m > 0:
        near = ndimage.distance_transform_edt(~occupied) * grid.resolution_m <= snap_m + 1e-9
        smeared = near & free & (state == OCCUPIED)
        state[smeared], top[smeared] = FREE, 0.0
    newly = occupied & (state != OCCUPIED)
    state[newly] = OCCUPIED
    top[newly] = np.inf
    state[free & (state == UNKNOWN)] = FREE
    return replace(grid, state=state, top_m=top)


def clearance_m(grid: FloorGrid) -> np.ndarray:
    """Per cell: the distance from its centre to the nearest occupied cell's edge (inf without obstacles)."""
    occupied = grid.state == OCCUPIED
    if not occupied.any():
        return np.full(grid.shape, np.inf)
    d = ndimage.distance_transform_edt(~occupied) * grid.resolution_m
    return np.asarray(np.maximum(d - grid.resolution_m / 2.0, 0.0), float)


def traversable(grid: FloorGrid, radius_m: float, clear: np.ndarray | None = None) -> np.ndarray:
    """Cells the robot's centre may be in: free (seen floor) and at least ``radius_m`` from every obstacle."""
    clear = clearance_m(grid) if clear is None else clear
    return np.asarray((grid.state == FREE) & (clear >= radius_m), bool)


def footprint(grid: FloorGrid, xy: npt.ArrayLike, radius_m: float) -> np.ndarray:
    """The cells whose centre lies within ``radius_m`` of ``xy`` (the robot's own footprint)."""
    h, w = grid.shape
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    c = grid.centres(rows, cols).reshape(h, w, 2)
    return np.asarray(np.linalg.norm(c - np.asarray(xy, float)[:2], axis=2) <= radius_m, bool)


_STEPS = ((0, 1), (1, 0), (1, 1), (1, -1))       # half of the 8 neighbours: each edge once, both ways


def _span(n: int, d: int, shift: int) -> slice:
    """The cells ``i`` (shifted by ``shift``) for which ``i`` and ``i + d`` both lie in ``0 .. n - 1``."""
    return slice(max(0, -d) + shift, n - max(0, d) + shift)


def path_graph(passable: np.ndarray, resolution_m: float) -> csr_matrix:
    """The 8-connected graph of the ``passable`` cells (node ``row * width + col``, edge weights in metres);
    a diagonal step may not cut the corner of an impassable cell. Built once, searched from many cells."""
    h, w = passable.shape
    index = np.arange(h * w).reshape(h, w)
    src, dst, cost = [], [], []
    for dr, dc in _STEPS:
        here = (_span(h, dr, 0), _span(w, dc, 0))
        there = (_span(h, dr, dr), _span(w, dc, dc))
        ok = passable[here] & passable[there]
        if dr and dc:        # both cells beside a diagonal step must be passable too
            ok &= passable[_span(h, dr, dr), _span(w, dc, 0)] & passable[_span(h, dr, 0), _span(w, dc, dc)]
        src.append(index[here][ok])
        dst.append(index[there][ok])
        cost.append(np.full(int(ok.sum()), math.hypot(dr, dc) * resolution_m))
    s, d, c = np.concatenate(src), np.concatenate(dst), np.concatenate(cost)
    return coo_matrix((c, (s, d)), shape=(h * w, h * w)).tocsr()


def path_fields(passable: np.ndarray, graph: csr_matrix, start_cells: Sequence[tuple[int, int]]) -> np.ndarray:
    """``(len(start_cells), h, w)``: :func:`path_lengths` from each start cell, over one ``graph`` of
    :func:`path_graph` (a start outside the grid or on an impassable cell reaches nothing)."""
    h, w = passable.shape
    out = np.full((len(start_cells), h, w), np.inf)
    ok = [k for k, (r, c) in enumerate(start_cells) if 0 <= r < h and 0 <= c < w and passable[r, c]]
    if ok:
        idx = [int(start_cells[k][0]) * w + int(start_cells[k][1]) for k in ok]
        out[ok] = np.asarray(dijkstra(graph, directed=False, indices=idx), float).reshape(len(ok), h, w)
    return out


def path_lengths(passable: np.ndarray, start_cell: tuple[int, int], resolution_m: float) -> np.ndarray:
    """Metres of the shortest 8-connected path from ``start_cell`` to every cell over ``passable`` cells (inf:
    not reachable). A diagonal step may not cut the corner of an impassable cell."""
    return path_fields(passable, path_graph(passable, resolution_m), [start_cell])[0]
