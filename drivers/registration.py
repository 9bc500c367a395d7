"""Depth registered to the colour camera on the CPU: each depth pixel's surface patch drawn into the colour
image, the nearest one winning (a z-buffer).

An RGB-D sensor whose depth camera is not its colour camera (the Azure Kinect: a ToF camera 32 mm beside
the colour camera, each with its own lens) needs its depth redrawn as the colour camera sees it. The
Kinect's SDK does it on the GPU (its depth engine, OpenGL); a machine without one gets no transformed
depth from it at all, and this does the same on the CPU from the sensor's own calibration:

1. every depth pixel's ray, ``(x/z, y/z)`` in the depth camera, undistorted once per calibration
   (:func:`labelbot.wire.lens.undistort_normalized`); times its depth it is the surface point;
2. the point in the colour camera, ``p_color = T_color_depth · p_depth``, projected through the colour
   lens (:func:`labelbot.wire.types.distort_normalized`, the colour camera's rational distortion);
3. the patch a depth pixel covers, drawn into the colour image: every colour pixel whose centre lies in
   a box around the point reaching half-way to its neighbours' points where they lie on the same surface
   (depths within 5 %), and at least half its neighbours' spacing on a surface 1 m away (precomputed once;
   a depth pixel's size in the colour image changes with depth only through the 32 mm baseline). So a
   surface seen by both cameras leaves no holes although the colour image is the finer one, and a slanted
   one (whose neighbours the baseline's parallax pulls apart) none either;
4. where patches overlap (an edge, seen from the colour camera's side) the nearest depth wins; colour
   pixels no depth pixel reaches (what only the colour camera sees behind an edge) stay 0.

The value is the point's z in the colour camera, uint16 millimetres, as the SDK's transformed depth is.
Vectorised numpy: 640×576 NFOV depth into 1280×720 colour, 59 ms of CPU a frame on our 2-core test machine
(the set-up 0.5 s once; benchmarks/k4a_registration.py, 40x the SDK's own per-point calibration in a loop).
"""
from __future__ import annotations

import numpy as np

from labelbot.wire.lens import undistort_normalized
from labelbot.wire.types import CameraIntrinsics, distort_normalized

_FOOTPRINT_DEPTH_MM = 1000.0
_FAR = np.iinfo(np.int32).max
_CONTINUOUS = 0.05           # neighbours whose depths differ by less than this fraction are one surface
_MAX_REACH_PX = 2.0          # no patch reaches further than this from its centre


def _pixel_normalized(u: np.ndarray, v: np.ndarray, intr: CameraIntrinsics) -> np.ndarray:
    """Distorted normalised coordinates ``(N, 2)`` of pixel positions (pinhole part of the lens only)."""
    K = intr.K
    yd = (v - K[1, 2]) / K[1, 1]
    xd = (u - K[0, 2] - K[0, 1] * yd) / K[0, 0]
    return np.stack([xd, yd], axis=1)


def _rays(u: np.ndarray, v: np.ndarray, intr: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Undistorted rays ``(N, 2)`` of pixel positions and whether each is a true preimage (the Newton
    solve converged: outside the lens' field of view the rational polynomial folds over)."""
    xyd = _pixel_normalized(u.ravel().astype(np.float64), v.ravel().astype(np.float64), intr)
    xy = undistort_normalized(xyd, intr.distortion)
    ok = np.all(np.isfinite(xy), axis=1)
    ok[ok] = np.max(np.abs(distort_normalized(xy[ok], intr.distortion) - xyd[ok]), axis=1) < 1e-6
    return xy, ok


def _max_radius(intr: CameraIntrinsics) -> float:
    """The largest undistorted radius (x/z, y/z) at which the lens still maps into the image (its corners'),
    with a margin: beyond it a point is outside the image and is not projected (the polynomial would fold
    it back in)."""
    w, h = intr.width - 0.5, intr.height - 0.5
    u = np.array([-0.5, w, w, -0.5, w / 2, w / 2, -0.5, w])
    v = np.array([-0.5, -0.5, h, h, -0.5, h, h / 2, h / 2])
    xy, ok = _rays(u, v, intr)
    if not np.all(ok):
        raise ValueError("the colour lens' distortion does not invert at the image's corners")
    return 1.05 * float(np.max(np.linalg.norm(xy, axis=1)))


class DepthRegistration:
    """Registers depth images of one depth camera to one colour camera (precomputed per calibration).

    ``T_color_depth``: 4×4, metres, maps depth-camera points into the colour camera's optical frame."""

    def __init__(self, depth: CameraIntrinsics, color: CameraIntrinsics, T_color_depth: np.ndarray) -> None:
        T = np.asarray(T_color_depth, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_color_depth must be 4x4, got {T.shape}")
        self.depth, self.color = depth, color
        self._R, self._t_mm = T[:3, :3], T[:3, 3] * 1000.0
        self._r2_max = _max_radius(color) ** 2
        v, u = np.mgrid[0:depth.height, 0:depth.width]
        rays, ok = _rays(u, v, depth)
        self._ray_ok = ok.reshape(depth.height, depth.width)
        self._ray_x = np.where(self._ray_ok, rays[:, 0].reshape(self._ray_ok.shape), 0.0)
        self._ray_y = np.where(self._ray_ok, rays[:, 1].reshape(self._ray_ok.shape), 0.0)
        self._half_u, self._half_v = self._footprints()

    def _footprints(self) -> tuple[np.ndarray, np.ndarray]:
        """Half the spacing, in colour pixels, of each depth pixel's neighbours as the colour camera sees them
        on a surface 1 m away, per colour axis (the larger side); at least half a pixel (a depth pixel smaller
        than a colour pixel writes the one its centre falls in), and that where a neighbour does not project."""
        u, v, _ = self._project(np.where(self._ray_ok, _FOOTPRINT_DEPTH_MM, 0.0))
        halves = []
        for c, axis in ((u, 1), (v, 0)):
            gap = 0.5 * np.abs(np.diff(c, axis=axis))
            pad_before, pad_after = [(0, 0), (0, 0)], [(0, 0), (0, 0)]
            pad_before[axis], pad_after[axis] = (1, 0), (0, 1)
            half = np.fmax(np.pad(gap, pad_before, constant_values=np.nan), np.pad(gap, pad_after, constant_values=np.nan))
            halves.append(np.maximum(np.nan_to_num(half, nan=0.5), 0.5))
        return halves[0], halves[1]

    def _project(self, z_depth_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every depth pixel at its depth (mm; 0 = none) in the colour camera: its pixel ``u, v`` (NaN where there
        is no depth, behind the camera or outside the lens' trusted radius) and z (mm), each of the depth
        image's shape."""
        z = z_depth_mm
        x, y = self._ray_x * z, self._ray_y * z
        R, t = self._R, self._t_mm
        qz = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where((z > 0) & (qz > 1e-6), 1.0 / qz, np.nan)
        xn = (R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]) * inv
        yn = (R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]) * inv
        with np.errstate(invalid="ignore"):
            outside = ~(xn * xn + yn * yn <= self._r2_max)
        xn[outside] = np.nan
        xyd = distort_normalized(np.stack([xn.ravel(), yn.ravel()], axis=1), self.color.distortion)
        K = self.color.K
        u = (K[0, 0] * xyd[:, 0] + K[0, 1] * xyd[:, 1] + K[0, 2]).reshape(z.shape)
        v = (K[1, 1] * xyd[:, 1] + K[1, 2]).reshape(z.shape)
        return u, v, qz

    def register(self, depth_mm: np.ndarray) -> np.ndarray:
        """Depth ``(H_d, W_d)`` uint16 mm of the depth camera -> ``(H_c, W_c)`` uint16 mm in the colour camera."""
        depth = np.asarray(depth_mm)
        if depth.shape != (self.depth.height, self.depth.width):
            raise ValueError(f"depth is {depth.shape}, the calibration's depth camera {self.depth.height}x"
                             f"{self.depth.width}")
        u, v, z_c = self._project(np.where(self._ray_ok, depth, 0).astype(np.float64))
        lo_u, hi_u = self._extents(u, z_c, self._half_u, axis=1)
        lo_v, hi_v = self._extents(v, z_c, self._half_v, axis=0)
        seen = np.isfinite(u)
        return self._splat(u[seen], v[seen], np.rint(z_c[seen]).astype(np.int32),
                           (lo_u[seen], hi_u[seen], lo_v[seen], hi_v[seen]))

    @staticmethod
    def _extents(coord: np.ndarray, z: np.ndarray, half: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
        """How far each depth pixel's patch reaches before and after its centre along one colour axis: half
        the way to its neighbour along the same depth axis where the surface is continuous (so a slanted
        surface, whose neighbours the baseline's parallax pulls apart, leaves no gaps), at least the patch's
        own half size, at most 2 px."""
        gap = np.abs(np.diff(coord, axis=axis))
        zs = [np.take(z, np.arange(z.shape[axis] - 1), axis=axis), np.take(z, np.arange(1, z.shape[axis]), axis=axis)]
        continuous = np.abs(zs[0] - zs[1]) <= _CONTINUOUS * np.maximum(zs[0], zs[1])
        reach = np.where(continuous & np.isfinite(gap), np.minimum(0.5 * gap, _MAX_REACH_PX), 0.0)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (1, 0)
        before = np.maximum(half, np.pad(reach, pad))
        pad[axis] = (0, 1)
        after = np.maximum(half, np.pad(reach, pad))
        return before, after

    @staticmethod
    def _candidates(c: np.ndarray, before: np.ndarray, after: np.ndarray, size: int) -> list[tuple[np.ndarray, np.ndarray]]:
        """Along one axis: the k-th pixel centre of each point's box and whether the box (and the image) holds
        it, for k = 0, 1, ... as far as the widest box reaches."""
        first = np.ceil(c - before).astype(np.int32)
        end = c + after
        out = []
        for k in range(int(np.floor(np.max(before + after, initial=0.0))) + 1):
            ck = first + k
            out.append((ck, (ck < end) & (ck >= 0) & (ck < size)))
        return out

    def _splat(self, u: np.ndarray, v: np.ndarray, z: np.ndarray,
               extents: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """Each point's box of colour pixel centres ``[u - before, u + after)`` (and v; never empty, each
        reach is at least 0.5), nearest z wins."""
        W, H = self.color.width, self.color.height
        lo_u, hi_u, lo_v, hi_v = extents
        cols = self._candidates(u, lo_u, hi_u, W)
        rows = [(c * W, ok) for c, ok in self._candidates(v, lo_v, hi_v, H)]
        index_parts, z_parts = [], []
        for cu, ok_u in cols:
            for cv_w, ok_v in rows:
                keep = ok_u & ok_v
                index_parts.append(cv_w[keep] + cu[keep])
                z_parts.append(z[keep])
        out = np.full(H * W, _FAR, dtype=np.int32)
        np.minimum.at(out, np.concatenate(index_parts), np.concatenate(z_parts))
        out[(out == _FAR) | (out > np.iinfo(np.uint16).max) | (out < 0)] = 0
        return out.astype(np.uint16).reshape(H, W)
