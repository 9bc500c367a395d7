"""Gravity and the horizontal planes of a frame (floor, table tops, shelves), found, not assumed.

Works on a :class:`~labelbot.service.geometry.surfaces.SurfaceGrid`. ``up`` is the unit vector
against gravity in the camera optical frame (the robot's camera tilt gives it; ``-y`` for a level
camera). When it is not known, :func:`estimate_up` takes the dominant normal of the surfaces that
face roughly up (within 50 deg of ``-y``): the floor or a table top fill most frames a robot sees.

A horizontal plane is a height (along ``up``) at which many cells with an upward normal lie: the
peaks of a histogram of their heights, each refined by a least-squares plane through its inliers
(its own normal may differ from ``up`` by a degree or two: a tilted robot, a sloping floor).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.surfaces import SurfaceGrid, depth_noise_m, noise_at


@dataclass(frozen=True)
class Plane:
    """A horizontal plane: ``normal · p = offset`` (``normal`` unit, up), its inlier cells."""

    normal: np.ndarray
    offset: float
    inliers: np.ndarray       # (h, w) bool grid cells on the plane
    count: int

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height of points ``(..., 3)`` above the plane."""
        return np.asarray(points) @ self.normal - self.offset


@dataclass(frozen=True)
class SupportSettings:
    horizontal_deg: float = 15.0     # a cell whose normal is within this of up faces up
    bin_m: float = 0.01              # the height histogram's bin
    min_cells: int = 150             # a plane needs this many cells
    max_planes: int = 8
    up_cap_deg: float = 50.0         # estimate_up looks at normals within this of -y


def unit_up(v: npt.ArrayLike) -> np.ndarray:
    """``v`` as a unit vector (an up direction); ValueError for a zero or non-finite one."""
    a = np.asarray(v, float).reshape(3)
    n = float(np.linalg.norm(a))
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"up must be a non-zero finite vector, got {a.tolist()}")
    return a / n


def estimate_up(grid: SurfaceGrid, settings: SupportSettings | None = None) -> np.ndarray | None:
    """The dominant upward-facing normal (camera frame), or None when too few cells face up."""
    s = settings or SupportSettings()
    n = grid.normals[grid.has_normal].astype(np.float64)
    cap = n[n @ np.array([0.0, -1.0, 0.0]) > math.cos(math.radians(s.up_cap_deg))]
    if len(cap) < s.min_cells:
        return None
    # the mode of the normals: a 2D histogram of their (x, z) components (a disc around -y)
    r = math.sin(math.radians(s.up_cap_deg))
    hist, xe, ze = np.histogram2d(cap[:, 0], cap[:, 2], bins=24, range=((-r, r), (-r, r)))
    ix, iz = np.unravel_index(int(np.argmax(hist)), hist.shape)
    guess = np.array([0.5 * (xe[ix] + xe[ix + 1]), 0.0, 0.5 * (ze[iz] + ze[iz + 1])])
    guess[1] = -math.sqrt(max(0.0, 1.0 - guess[0] ** 2 - guess[2] ** 2))
    mode = unit_up(guess)
    for cos_tol in (math.cos(math.radians(10.0)), math.cos(math.radians(5.0))):
        near = cap[cap @ mode > cos_tol]
        if len(near) < s.min_cells:
            break
        mode = unit_up(near.mean(axis=0))
    return mode


def _fit_plane(points: np.ndarray, up: np.ndarray, max_tilt_deg: float) -> tuple[np.ndarray, float]:
    """Least-squares plane (normal near ``up``, offset) through points ``(N, 3)``."""
    c = points.mean(axis=0)
    q = points - c
    _, vec = np.linalg.eigh(q.T @ q)
    n = vec[:, 0]
    if n @ up < 0:
        n = -n
    if n @ up < math.cos(math.radians(max_tilt_deg)):
        n = up
    return n, float(n @ c)


def horizontal_planes(grid: SurfaceGrid, up: npt.ArrayLike, settings: SupportSettings | None = None) -> list[Plane]:
    """The horizontal planes of the grid, highest first."""
    s = settings or SupportSettings()
    u = unit_up(up)
    facing = grid.has_normal & (grid.normals @ u.astype(np.float32) > math.cos(math.radians(s.horizontal_deg)))
    if int(facing.sum()) < s.min_cells:
        return []
    h_all = grid.points.astype(np.float64) @ u
    h = h_all[facing]
    lo, hi = float(h.min()), float(h.max())
    nb = max(1, int(math.ceil((hi - lo) / s.bin_m)) + 1)
    hist, edges = np.histogram(h, bins=nb, range=(lo, lo + nb * s.bin_m))
    # smooth over three bins so that a plane split across two bins is one peak
    sm = np.convolve(hist, np.ones(3), mode="same")
    planes: list[Plane] = []
    taken = np.zeros(grid.shape, bool)
    tol_all = 2.5 * depth_noise_m(grid.z.astype(np.float64)) + 0.004
    for k in np.argsort(-sm):
        if len(planes) >= s.max_planes or sm[k] < s.min_cells:
            break
        centre = 0.5 * (edges[k] + edges[k + 1])
        band = np.abs(h_all - centre) <= np.maximum(tol_all, 1.5 * s.bin_m)
        cand = facing & ~taken & band
        if int(cand.sum()) < s.min_cells:
            continue
        n, off = _fit_plane(grid.points[cand].astype(np.float64), u, 8.0)
        # on the fitted plane and, along up, within a bin of the candidates' band: the fit's tilt (a few
        # degrees from a small top's noise) must not take in another surface at another height farther away
        # (a small box's top 1.5 m from the one fitted, 6 cm higher)
        near_band = np.abs(h_all - centre) <= np.maximum(tol_all, 1.5 * s.bin_m) + s.bin_m
        inl = grid.valid & (np.abs(grid.points.astype(np.float64) @ n - off) <= tol_all) & facing & near_band
        if int(inl.sum()) < s.min_cells:
            continue
        taken |= inl
        # one plane split in two by the far range's noise (a floor 4 m away): joined
        z_med = float(np.median(grid.z[inl]))
        same = [i for i, p in enumerate(planes)
                if abs(p.offset - off) <= max(2.0 * noise_at(z_med), 1.5 * s.bin_m)]
        if same:
            old = planes[same[0]]
            both = old.inliers | inl
            n, off = _fit_plane(grid.points[both].astype(np.float64), u, 8.0)
            planes[same[0]] = Plane(n, off, both, int(both.sum()))
            continue
        planes.append(Plane(n, off, inl, int(inl.sum())))
    planes.sort(key=lambda p: -p.offset)
    return planes


def planes_on(grid: SurfaceGrid, planes: list[Plane], settings: SupportSettings | None = None) -> list[Plane]:
    """The same planes with their inlier cells on another grid of the frame (a finer one)."""
    s = settings or SupportSettings()
    tol = 2.5 * depth_noise_m(grid.z.astype(np.float64)) + 0.004
    out = []
    for p in planes:
        facing = grid.has_normal & (grid.normals @ p.normal.astype(np.float32)
                                    > math.cos(math.radians(s.horizontal_deg)))
        inl = grid.valid & facing & (np.abs(grid.points.astype(np.float64) @ p.normal - p.offset) <= tol)
        out.append(Plane(p.normal, p.offset, inl, int(inl.sum())))
    return out


@dataclass(frozen=True)
class WallSettings:
    vertical_cos: float = 0.15        # |n · up| below this: a cell faces sideways
    bin_deg: float = 4.0              # the (azimuth, offset) histogram's bins
    bin_m: float = 0.04
    min_cells: int = 300
    max_planes: int = 6
    min_width_m: float = 1.6          # a vertical plane this wide ...
    min_height_m: float = 2.0         # ... or this tall is a wall, not an object's face


def walls(grid: SurfaceGrid, up: npt.ArrayLike, settings: WallSettings | None = None) -> np.ndarray:
    """(h, w) bool: the cells on a wall, a vertical plane that runs on wider (or taller) than any
    object's face. An object standing against it is then apart from it even where the fold between
    them is too thin to see (a box's top seen at a grazing angle, its far edge on the wall)."""
    s = settings or WallSettings()
    u = unit_up(up)
    R = _frame(u)
    n = grid.normals.astype(np.float64)
    side = grid.has_normal & (np.abs(n @ u) < s.vertical_cos)
    out = np.zeros(grid.shape, bool)
    if int(side.sum()) < s.min_cells:
        return out
    p = grid.points.astype(np.float64)
    az = np.degrees(np.arctan2(n[side] @ R[1], n[side] @ R[0]))
    off = np.einsum("ij,ij->i", n[side], p[side])
    hist, ae, oe = np.histogram2d(az, off, bins=(int(360 / s.bin_deg), max(1, int(np.ptp(off) / s.bin_m) + 1)))
    tol = 2.5 * depth_noise_m(grid.z.astype(np.float64)) + 0.01
    for k in np.argsort(-hist, axis=None)[: 3 * s.max_planes]:
        ia, io = np.unravel_index(int(k), hist.shape)
        if hist[ia, io] < s.min_cells:
            break
        a = math.radians(0.5 * (ae[ia] + ae[ia + 1]))
        normal = math.cos(a) * R[0] + math.sin(a) * R[1]
        d = 0.5 * (oe[io] + oe[io + 1])
        dist = np.abs(p @ normal - d)
        # a cell without a normal (an edge's band) is the wall's only right on it
        on = grid.valid & ~out & (((dist <= tol) & grid.has_normal & (n @ normal > 0.85))
                                  | (~grid.has_normal & (dist <= 0.5 * tol)))
        if int(on.sum()) < s.min_cells:
            continue
        out |= _wide_parts(grid, on, R, s)
    return out


def _frame(up: np.ndarray) -> np.ndarray:
    x = np.array([1.0, 0.0, 0.0]) - up[0] * up
    if np.linalg.norm(x) < 1e-6:
        x = np.array([0.0, 0.0, 1.0]) - up[2] * up
    x /= np.linalg.norm(x)
    return np.vstack([x, np.cross(up, x), up])


def _wide_parts(grid: SurfaceGrid, on: np.ndarray, R: np.ndarray, s: WallSettings) -> np.ndarray:
    """The connected parts of ``on`` wider than ``min_width_m`` or taller than ``min_height_m``."""

    n, lbl, stats, _ = cv2.connectedComponentsWithStats(on.astype(np.uint8), connectivity=8)
    out = np.zeros(grid.shape, bool)
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < s.min_cells:
            continue
        part = lbl == k
        q = grid.points[part].astype(np.float64) @ R.T
        ext = np.quantile(q, 0.98, axis=0) - np.quantile(q, 0.02, axis=0)
        if max(float(ext[0]), float(ext[1])) >= s.min_width_m or float(ext[2]) >= s.min_height_m:
            out |= part
    return out
