"""An RGB-D frame as a grid of surface points with normals, for finding an object around a touch.

The grid is the depth image taken every ``stride``-th pixel inside a region of interest (ROI), so
that one grid cell covers a few millimetres at the touched depth: a 640x480 Kinect at 1 m keeps
every other pixel, a 1280x720 Azure Kinect at 2 m every pixel. Per cell: the 3D point (camera
optical frame, metres), the raw depth, and a normal from the depth smoothed over ~1.5 cm (a box
filter weighted by the valid readings, so holes do not pull it to zero). Normals point towards
the camera. Cells whose smoothed depth differs from their own reading by more than the depth noise
(the band along a depth edge, where the filter mixes foreground and background, and flying
pixels) have no normal.

Frames and units as everywhere (docs/conventions.md): camera optical frame, metres; depth uint16
millimetres, 0 = no reading; pixel (u, v) = (column, row).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from labelbot.service.geometry.lens import pixel_rays
from labelbot.wire.types import CameraIntrinsics

MIN_DEPTH_M = 0.2
MAX_DEPTH_M = 8.0


@dataclass(frozen=True)
class GridSettings:
    cell_m: float = 0.004          # a grid cell covers about this much at the touched depth
    max_cells: int = 160_000       # ... unless the ROI then holds more cells than this
    smooth_m: float = 0.024        # the normals' smoothing window (at least) at the touched depth
    normal_noise_rad: float = 0.03  # ... widened until the depth noise tilts a normal about this much
    roi_m: float = 1.6             # the ROI spans this much on either side of the touch (at its depth)


@dataclass(frozen=True)
class SurfaceGrid:
    """Grid cell (i, j) is the full-resolution pixel ``(u0 + j * stride, v0 + i * stride)``."""

    stride: int
    u0: int
    v0: int
    points: np.ndarray        # (h, w, 3) float32, camera frame, from the raw depth; 0 where invalid
    z: np.ndarray             # (h, w) float32 raw depth, metres; 0 = no reading
    valid: np.ndarray         # (h, w) bool
    normals: np.ndarray       # (h, w, 3) float32 unit, towards the camera; 0 where unreliable
    has_normal: np.ndarray    # (h, w) bool
    smooth_px: int            # the smoothing half-window in cells

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.z.shape[0]), int(self.z.shape[1]))

    def to_full(self, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Full-resolution pixel (u, v) of grid cells (i, j)."""
        return self.u0 + np.asarray(j) * self.stride, self.v0 + np.asarray(i) * self.stride

    def to_grid(self, u: float, v: float) -> tuple[int, int]:
        """The grid cell (i, j) nearest a full-resolution pixel (u, v), clipped to the grid."""
        h, w = self.shape
        i = int(round((v - self.v0) / self.stride))
        j = int(round((u - self.u0) / self.stride))
        return min(max(i, 0), h - 1), min(max(j, 0), w - 1)


def depth_noise_m(z_m: np.ndarray) -> np.ndarray:
    """A structured-light / ToF camera's depth noise (1 sigma) at range ``z_m`` (array, metres):
    1.5 mm + 2.5 mm/m² z² (the simulator's Azure Kinect is 1.5 + 1.5 z²; a Kinect v1 is ~2.5 mm at
    1 m and ~1 cm at 2 m with its quantisation steps, which the thresholds built on this allow)."""
    return 0.0015 + 0.0025 * np.square(np.asarray(z_m, dtype=np.float64))


def noise_at(z_m: float) -> float:
    """:func:`depth_noise_m` at one range."""
    return 0.0015 + 0.0025 * float(z_m) ** 2


def choose_stride(intr: CameraIntrinsics, touch_z_m: float, s: GridSettings) -> int:
    """The stride that makes one cell about ``cell_m`` wide at the touched depth."""
    f = 0.5 * (intr.fx + intr.fy)
    return max(1, int(math.floor(s.cell_m * f / max(touch_z_m, 0.1) + 0.5)))


def smoothing_cells(intr: CameraIntrinsics, touch_z_m: float, stride: int, s: GridSettings) -> int:
    """The normals' smoothing half-window r (cells) at the touched depth: at least ``smooth_m`` wide,
    and wide enough that the depth noise tilts a normal by about ``normal_noise_rad`` only.

    The window's mean depth has the noise sigma / (2r + 1); its slope over 2r cells of width c is off
    by about sqrt(2) sigma / ((2r + 1) 2r c), so (2r + 1) 2r >= sqrt(2) sigma / (theta c).
    """
    f = 0.5 * (intr.fx + intr.fy)
    z = max(touch_z_m, 0.1)
    cell = stride * z / f
    r_min = max(1, int(round(s.smooth_m / (2.0 * cell))))
    need = math.sqrt(2.0) * noise_at(z) / (s.normal_noise_rad * cell)
    r_noise = int(math.ceil(0.5 * math.sqrt(need)))
    return max(r_min, r_noise)


def _roi(intr: CameraIntrinsics, touch_px: tuple[float, float], touch_z_m: float, stride: int,
         s: GridSettings) -> tuple[int, int, int, int]:
    f = 0.5 * (intr.fx + intr.fy)
    half = int(math.ceil(s.roi_m * f / max(touch_z_m, 0.1)))
    u, v = touch_px
    u0, u1 = max(0, int(u) - half), min(intr.width, int(u) + half + 1)
    v0, v1 = max(0, int(v) - half), min(intr.height, int(v) + half + 1)
    return u0, v0, u1, v1


def build_grid(depth_mm: np.ndarray, intr: CameraIntrinsics, touch_px: tuple[float, float], touch_z_m: float,
               settings: GridSettings | None = None, ignore: np.ndarray | None = None) -> SurfaceGrid:
    """The surface grid of a frame around the touched pixel ``touch_px`` at depth ``touch_z_m``.

    ``ignore`` (H, W) bool marks pixels to treat as having no reading (the person's hand and arm).
    """
    s = settings or GridSettings()
    stride = choose_stride(intr, touch_z_m, s)
    u0, v0, u1, v1 = _roi(intr, touch_px, touch_z_m, stride, s)
    cells = ((u1 - u0) // stride + 1) * ((v1 - v0) // stride + 1)
    while cells > s.max_cells:
        stride += 1
        cells = ((u1 - u0) // stride + 1) * ((v1 - v0) // stride + 1)
    sl = (slice(v0, v1, stride), slice(u0, u1, stride))
    z = np.asarray(depth_mm)[sl].astype(np.float32) * np.float32(0.001)
    valid = (z >= MIN_DEPTH_M) & (z <= MAX_DEPTH_M)
    if ignore is not None:
        valid &= ~np.asarray(ignore, bool)[sl]
    z = np.where(valid, z, np.float32(0.0))
    if ignore is None:
        z, valid = fill_small_holes(z, valid)
    else:    # never into the person's hand
        z, filled = fill_small_holes(z, valid)
        keep = filled & ~np.asarray(ignore, bool)[sl]
        z, valid = np.where(keep, z, np.float32(0.0)), keep
    rays = pixel_rays(intr)[sl].astype(np.float32)
    points = np.dstack([rays[..., 0] * z, rays[..., 1] * z, z])
    smooth_px = smoothing_cells(intr, touch_z_m, stride, s)
    normals, has_normal = _normals(z, valid, rays, smooth_px)
    return SurfaceGrid(stride, u0, v0, points, z, valid, normals, has_normal, smooth_px)


def fill_small_holes(z: np.ndarray, valid: np.ndarray, radius: int = 2, rounds: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Cells without a reading inside a surface filled from their neighbours: a dark print on a mug,
    a thin shadow, a seam the sensor reads nothing from would otherwise cut the surface in two. A
    hole cell is filled with the mean of the readings in its (2 radius + 1)² window when most of them
    (60 %: a hole at a surface's outline has readings on one side only, half the window) are readings
    and they agree (their spread within 3 sigma + 5 mm); ``rounds`` times, so lines up to about
    2 radius cells wide close. Edges (readings that disagree) stay open."""
    k = (2 * radius + 1, 2 * radius + 1)
    z = z.astype(np.float32).copy()
    valid = valid.copy()
    for _ in range(rounds):
        holes = ~valid
        if not holes.any():
            break
        w = cv2.boxFilter(valid.astype(np.float32), -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
        m1 = cv2.boxFilter(z, -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
        m2 = cv2.boxFilter(z * z, -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = m1 / np.maximum(w, 1e-6)
            std = np.sqrt(np.maximum(m2 / np.maximum(w, 1e-6) - mean * mean, 0.0))
        fill = holes & (w >= 0.6) & (std <= 3.0 * depth_noise_m(mean).astype(np.float32) + 0.005)
        z[fill] = mean[fill]
        valid = valid | fill
    return z, valid


def _normals(z: np.ndarray, valid: np.ndarray, rays: np.ndarray, r: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals towards the camera from the depth smoothed over a (2r+1)² window of valid cells."""
    k = (2 * r + 1, 2 * r + 1)
    w = cv2.boxFilter(valid.astype(np.float32), -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
    zs = cv2.boxFilter(z, -1, k, normalize=True, borderType=cv2.BORDER_CONSTANT)
    ok = valid & (w > 0.5)
    zs = np.where(ok, zs / np.maximum(w, 1e-6), 0.0).astype(np.float32)
    # where the window mixes depths (an edge, a flying pixel) the smoothed depth is off the reading
    ok &= np.abs(zs - z) <= 3.0 * depth_noise_m(z) + 0.004
    p = np.dstack([rays[..., 0] * zs, rays[..., 1] * zs, zs])
    du = np.zeros_like(p)
    dv = np.zeros_like(p)
    du[:, r:-r] = p[:, 2 * r:] - p[:, :-2 * r]
    dv[r:-r, :] = p[2 * r:, :] - p[:-2 * r, :]
    both = np.zeros_like(ok)
    both[r:-r, r:-r] = (ok[r:-r, 2 * r:] & ok[r:-r, :-2 * r] & ok[2 * r:, r:-r] & ok[:-2 * r, r:-r])
    n = np.cross(dv, du)
    norm = np.linalg.norm(n, axis=2)
    good = both & ok & (norm > 1e-12)
    n = np.where(good[..., None], n / np.maximum(norm, 1e-12)[..., None], 0.0).astype(np.float32)
    # towards the camera: n · p < 0
    flip = np.einsum("ijk,ijk->ij", n, p) > 0
    n[flip] *= -1
    return n, good
