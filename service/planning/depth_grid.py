"""The floor grid the camera builds: depth frames, placed by their SLAM poses, binned into cells of the floor.

Each frame's points (every ``stride``-th pixel, within ``max_range_m``) are put into the map frame (z up, the
floor at z = 0): a point within ``floor_tolerance_m`` of the floor is floor, one between that and
``robot_height_m`` is an obstacle, one above is ignored (what the robot passes under). Per cell and frame, two or
more obstacle points are a hit, two or more floor points and no obstacle point a miss; the cell keeps a log-odds
of being occupied (+0.85 a hit, -0.4 a miss, clamped to -2 .. 3.5), so a cell the camera once saw occupied turns
free after about four frames that see floor there (a person who walked away), and one obstacle frame marks
it at once. A cell is OCCUPIED from log-odds 0.5, FREE from -0.4, UNKNOWN between (and where nothing was
seen). Occupied cells keep the highest point seen in them (``top_m``), for the planner's occlusion test. The
robot's own footprint is free wherever it stands (:meth:`DepthGrid.stand`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.lens import pixel_rays
from labelbot.service.planning.grid import FREE, OCCUPIED, FloorGrid
from labelbot.wire.types import CameraIntrinsics

HIT, MISS, LOW, HIGH = 0.85, -0.4, -2.0, 3.5
OCCUPIED_FROM, FREE_FROM = 0.5, -0.4
MIN_POINTS = 2


@dataclass(frozen=True)
class DepthGridSettings:
    resolution_m: float = 0.05
    size_m: float = 30.0
    robot_height_m: float = 1.2
    floor_tolerance_m: float = 0.06
    max_range_m: float = 3.0
    min_range_m: float = 0.3


class DepthGrid:
    """A square grid of ``size_m`` centred on ``centre_xy``, filled from depth frames."""

    def __init__(self, centre_xy: npt.ArrayLike, settings: DepthGridSettings = DepthGridSettings()) -> None:
        self.s = settings
        n = int(math.ceil(settings.size_m / settings.resolution_m))
        c = np.asarray(centre_xy, float)[:2]
        self.origin_xy = (float(c[0] - n * settings.resolution_m / 2), float(c[1] - n * settings.resolution_m / 2))
        self.logodds = np.zeros((n, n), np.float32)
        self.top_m = np.zeros((n, n), np.float32)
        self.frames = 0
        self.version = 0          # counts changes (publishing only a grid that changed)

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.logodds.shape[0]
        rows = np.floor((xy[:, 1] - self.origin_xy[1]) / self.s.resolution_m).astype(np.int64)
        cols = np.floor((xy[:, 0] - self.origin_xy[0]) / self.s.resolution_m).astype(np.int64)
        ok = (rows >= 0) & (rows < n) & (cols >= 0) & (cols < n)
        return rows, cols, ok

    def integrate(self, depth_mm: np.ndarray, intr: CameraIntrinsics, T_world_camera: np.ndarray,
                  stride: int = 4) -> int:
        """Puts one depth frame (registered to ``intr``) seen from ``T_world_camera`` into the grid; returns
        the number of cells it changed."""
        rays = pixel_rays(intr)[::stride, ::stride]
        z = np.asarray(depth_mm)[::stride, ::stride].astype(np.float64) * 0.001
        ok = (z >= self.s.min_range_m) & (z <= self.s.max_range_m)
        if not ok.any():
            return 0
        pc = np.column_stack([rays[ok][:, 0] * z[ok], rays[ok][:, 1] * z[ok], z[ok]])
        T = np.asarray(T_world_camera, float)
        pw = pc @ T[:3, :3].T + T[:3, 3]
        floor = np.abs(pw[:, 2]) <= self.s.floor_tolerance_m
        obstacle = (pw[:, 2] > self.s.floor_tolerance_m) & (pw[:, 2] <= self.s.robot_height_m)
        return self._update(pw, floor, obstacle)

    def _update(self, pw: np.ndarray, floor: np.ndarray, obstacle: np.ndarray) -> int:
        n = self.logodds.shape[0]
        rows, cols, inside = self._cells(pw[:, :2])
        flat = rows * n + cols
        obs_sel = obstacle & inside
        flo_sel = floor & inside
        hits = np.bincount(flat[obs_sel], minlength=n * n)
        misses = np.bincount(flat[flo_sel], minlength=n * n)
        hit_cells = np.flatnonzero(hits >= MIN_POINTS)
        miss_cells = np.flatnonzero((misses >= MIN_POINTS) & (hits == 0))
        L = self.logodds.reshape(-1)
        top = self.top_m.reshape(-1)
        was_free = L[hit_cells] < OCCUPIED_FROM
        top[hit_cells[was_free]] = 0.0                      # a cell that turns occupied again starts afresh
        zmax = np.zeros(n * n, np.float32)
        np.maximum.at(zmax, flat[obs_sel], pw[obs_sel, 2].astype(np.float32))
        top[hit_cells] = np.maximum(top[hit_cells], zmax[hit_cells])
        before = self.state_codes().reshape(-1)[np.concatenate([hit_cells, miss_cells])]
        L[hit_cells] = np.minimum(L[hit_cells] + HIT, HIGH)
        L[miss_cells] = np.maximum(L[miss_cells] + MISS, LOW)
        after = self.state_codes().reshape(-1)[np.concatenate([hit_cells, miss_cells])]
        self.frames += 1
        changed = int((before != after).sum())
        if changed:
            self.version += 1
        return changed

    def stand(self, xy: npt.ArrayLike, radius_m: float) -> None:
        """The robot stands at ``xy``: its footprint is free floor (the camera never sees under itself)."""
        n = self.logodds.shape[0]
        r = int(math.ceil(radius_m / self.s.resolution_m))
        rows, cols, ok = self._cells(np.asarray(xy, float).reshape(1, 2))
        if not ok[0]:
            return
        r0, c0 = int(rows[0]), int(cols[0])
        rr, cc = np.mgrid[max(0, r0 - r):min(n, r0 + r + 1), max(0, c0 - r):min(n, c0 + r + 1)]
        centres = np.stack([self.origin_xy[0] + (cc + 0.5) * self.s.resolution_m,
                            self.origin_xy[1] + (rr + 0.5) * self.s.resolution_m], axis=-1)
        inside = np.linalg.norm(centres - np.asarray(xy, float)[:2], axis=-1) <= radius_m
        block = self.logodds[rr[inside], cc[inside]]
        if (block > LOW).any():
            self.logodds[rr[inside], cc[inside]] = LOW
            self.top_m[rr[inside], cc[inside]] = 0.0
            self.version += 1

    def state_codes(self) -> np.ndarray:
        out = np.zeros(self.logodds.shape, np.uint8)
        out[self.logodds >= OCCUPIED_FROM] = OCCUPIED
        out[self.logodds <= FREE_FROM] = FREE
        return out

    def grid(self) -> FloorGrid:
        """The grid as the planner takes it."""
        state = self.state_codes()
        top = np.where(state == OCCUPIED, self.top_m, 0.0).astype(np.float32)
        return FloorGrid(self.s.resolution_m, self.origin_xy, state, top)
