"""The simulated robot's own navigation: the room's map as a map server publishes it, and a Nav2-like planner.

:func:`room_map` is the scene's floor as ``nav_msgs/OccupancyGrid`` values (0 free, 100 occupied): the room's
walls (a band of cells around it) and the footprint of every object on the floor, at ``resolution_m``.
:class:`SimNavigator` is what the simulated base does with a goal, as Nav2 does: the map inflated by the robot's
radius; a goal whose footprint touches an obstacle or lies off the map is aborted at once, with the reason; else
the base drives the shortest 8-connected path on the inflated map (A*), straightened where the straight line stays
clear, turn and drive per leg, and turns to the goal's yaw at the end. No path: aborted.
"""
from __future__ import annotations

import heapq
import math

import numpy as np
from scipy import ndimage

from labelbot.drivers.sim.scene import Scene
from labelbot.wire.navigation import OccupancyGrid

WALL_M = 0.15          # the band of occupied cells around the room


def room_map(scene: Scene, resolution_m: float = 0.05, stamp_ns: int = 0) -> OccupancyGrid:
    """The scene's room and floor objects as an occupancy grid (origin at the outer corner of the walls)."""
    lx, ly = scene.room_size_m
    w, h = int(math.ceil((lx + 2 * WALL_M) / resolution_m)), int(math.ceil((ly + 2 * WALL_M) / resolution_m))
    rows, cols = np.mgrid[0:h, 0:w]
    x = -WALL_M + (cols + 0.5) * resolution_m
    y = -WALL_M + (rows + 0.5) * resolution_m
    occupied = (x < 0) | (x > lx) | (y < 0) | (y > ly)
    by_name = {o.name: o for o in scene.objects}
    for truth in scene.object_truths():
        if by_name[truth.name].on is not None:       # it stands on another object, inside its footprint
            continue
        T = truth.T_world_object
        dx, dy = x - T[0, 3], y - T[1, 3]
        u = dx * T[0, 0] + dy * T[1, 0]
        v = dx * T[0, 1] + dy * T[1, 1]
        half = truth.dimensions_m[:2] / 2.0 + resolution_m / 2.0
        occupied |= (np.abs(u) <= half[0]) & (np.abs(v) <= half[1])
    cells = np.where(occupied, 100, 0).astype(np.int8)
    return OccupancyGrid(int(stamp_ns), float(resolution_m), (-WALL_M, -WALL_M, 0.0), cells)


class SimNavigator:
    """Goals checked and paths planned on an occupancy grid inflated by the robot's radius."""

    def __init__(self, grid: OccupancyGrid, radius_m: float) -> None:
        self.grid, self.radius_m = grid, float(radius_m)
        occupied = grid.cells >= 65
        clear = ndimage.distance_transform_edt(~occupied) * grid.resolution_m - grid.resolution_m / 2.0
        self.blocked = np.asarray(clear < self.radius_m, bool)

    def _cell(self, x: float, y: float) -> tuple[int, int] | None:
        rows, cols = self.grid.cell_of(np.array([[x, y]]))
        r, c = int(rows[0]), int(cols[0])
        return (r, c) if 0 <= r < self.grid.height and 0 <= c < self.grid.width else None

    def refusal(self, x: float, y: float) -> str | None:
        """Why a goal at ``(x, y)`` is aborted before any drive, or None."""
        cell = self._cell(x, y)
        if cell is None:
            return f"the goal ({x:.2f}, {y:.2f}) is off the map"
        if self.blocked[cell]:
            return (f"the goal ({x:.2f}, {y:.2f}) lies in an obstacle or within the robot's radius "
                    f"({self.radius_m:g} m) of one")
        return None

    def path(self, start: tuple[float, float], goal: tuple[float, float]) -> list[tuple[float, float]] | None:
        """Waypoints from ``start`` (excluded) to ``goal`` (included) around the obstacles, or None."""
        a, b = self._cell(*start), self._cell(*goal)
        if a is None or b is None:
            return None
        passable = ~self.blocked
        rr, cc = np.mgrid[0:self.grid.height, 0:self.grid.width]
        near_start = np.hypot(rr - a[0], cc - a[1]) * self.grid.resolution_m <= self.radius_m
        passable |= near_start                     # the robot stands there: it may leave its own spot
        cells = _astar(passable, a, b)
        if cells is None:
            return None
        keep = _straighten(passable, cells)
        res = self.grid.resolution_m
        x0, y0, _ = self.grid.origin_xy_yaw
        pts = [(x0 + (c + 0.5) * res, y0 + (r + 0.5) * res) for r, c in keep[1:-1]]
        return [*pts, (float(goal[0]), float(goal[1]))]


def _astar(passable: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> list[tuple[int, int]] | None:
    h, w = passable.shape
    if not passable[b]:
        return None
    steps = [(dr, dc, math.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    best = {a: 0.0}
    came: dict[tuple[int, int], tuple[int, int]] = {}
    todo = [(math.dist(a, b), a)]
    while todo:
        _, cur = heapq.heappop(todo)
        if cur == b:
            out = [cur]
            while cur in came:
                cur = came[cur]
                out.append(cur)
            return out[::-1]
        for dr, dc, cost in steps:
            nxt = (cur[0] + dr, cur[1] + dc)
            if not (0 <= nxt[0] < h and 0 <= nxt[1] < w) or not passable[nxt]:
                continue
            if dr and dc and not (passable[cur[0] + dr, cur[1]] and passable[cur[0], cur[1] + dc]):
                continue
            g = best[cur] + cost
            if g < best.get(nxt, math.inf):
                best[nxt], came[nxt] = g, cur
                heapq.heappush(todo, (g + math.dist(nxt, b), nxt))
    return None


def _clear_line(passable: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    n = int(max(abs(b[0] - a[0]), abs(b[1] - a[1])) * 2) + 1
    t = np.linspace(0.0, 1.0, n + 1)
    r = np.round(a[0] + (b[0] - a[0]) * t).astype(int)
    c = np.round(a[1] + (b[1] - a[1]) * t).astype(int)
    return bool(passable[r, c].all())


def _straighten(passable: np.ndarray, cells: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The path's corners: from each kept cell, the farthest later cell in a clear straight line."""
    keep = [cells[0]]
    i = 0
    while i < len(cells) - 1:
        j = len(cells) - 1
        while j > i + 1 and not _clear_line(passable, cells[i], cells[j]):
            j -= 1
        keep.append(cells[j])
        i = j
    return keep
