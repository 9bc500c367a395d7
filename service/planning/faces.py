"""An object's faces and what a camera pose sees of them.

Each box (docs/conventions.md: origin at its centre, x length, y width, z up) has four side faces, named by
their outward normal in the object frame (``+x``, ``-x``, ``+y``, ``-y``), and a top (``+z``); the bottom
stands on its support. A face is sampled on a regular lattice (:func:`face_samples`), each sample carrying
its share of the face's area. A sample is *seen* from a camera pose (:func:`visible`) when it is in the
camera's image and depth range, faces the camera within ``max_incidence_deg`` of its normal, and the line
from the camera to it passes through no other box and over every obstacle cell of the floor grid (each
obstacle as high as the grid says: a table occludes what lies below its top, not what is seen over it).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.cuboid import CORNER_SIGNS, FACE_NAMES
from labelbot.service.planning.grid import OCCUPIED, FloorGrid

_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)


@dataclass(frozen=True)
class Box:
    """A box of the world: its id, size ``[length, width, height]`` and pose ``T_world_object``."""

    id: str
    dimensions_m: np.ndarray
    T_world_object: np.ndarray

    def corners(self) -> np.ndarray:
        """The 8 corners in the map frame (8, 3), in the order of docs/conventions.md."""
        T = np.asarray(self.T_world_object, float)
        return (CORNER_SIGNS * np.asarray(self.dimensions_m, float) / 2.0) @ T[:3, :3].T + T[:3, 3]

    @property
    def centre(self) -> np.ndarray:
        return np.asarray(self.T_world_object, float)[:3, 3]


class Boxed(Protocol):
    """What a box is made from: a labeled or known object."""

    @property
    def id(self) -> str: ...

    @property
    def dimensions_m(self) -> np.ndarray: ...

    @property
    def T_world_object(self) -> np.ndarray: ...


def as_box(obj: Boxed) -> Box:
    """A labeled or known object (its ``id``, ``dimensions_m`` and ``T_world_object``) as a Box."""
    return Box(str(obj.id), np.asarray(obj.dimensions_m, float), np.asarray(obj.T_world_object, float))


@dataclass(frozen=True)
class FaceSamples:
    """Samples of the faces of some boxes: map points and outward normals (N, 3), the box each belongs to
    (index into ``boxes``), its face (index into :data:`FACE_NAMES`) and its share of the face's area (m²)."""

    boxes: tuple[Box, ...]
    points: np.ndarray
    normals: np.ndarray
    box: np.ndarray
    face: np.ndarray
    area_m2: np.ndarray

    def fractions(self, seen: np.ndarray, gone: np.ndarray | None = None) -> dict[str, dict[str, float]]:
        """Per box id and face name: the share of the face's area among the ``seen`` samples; of the face's area
        less the ``gone`` samples (:meth:`not_there`) where given."""
        out: dict[str, dict[str, float]] = {}
        there = np.ones(len(self.area_m2), bool) if gone is None else ~np.asarray(gone, bool)
        for b, box in enumerate(self.boxes):
            faces: dict[str, float] = {}
            for f, name in enumerate(FACE_NAMES):
                mine = (self.box == b) & (self.face == f) & there
                total = float(self.area_m2[mine].sum())
                if total > 0:
                    faces[name] = float(self.area_m2[mine & seen].sum()) / total
            out[box.id] = faces
        return out

    def not_there(self, absent: np.ndarray, seen: np.ndarray, keep: float = 0.5) -> np.ndarray:
        """The samples no view saw and some view's depth showed are not there (it read beyond them: the box
        taught a few centimetres larger or off than the object), on the faces where at least ``keep`` of the
        area is left (where more is gone, the box is off by more than that: nothing is taken away)."""
        gone = np.asarray(absent, bool) & ~np.asarray(seen, bool)
        for _, _, mine in self.face_masks():
            if self.area_m2[mine & ~gone].sum() < keep * self.area_m2[mine].sum():
                gone[mine] = False
        return gone

    def face_masks(self) -> list[tuple[int, int, np.ndarray]]:
        """``(box index, face index, mask of its samples)`` for every sampled face."""
        out = []
        for b in range(len(self.boxes)):
            for f in range(len(FACE_NAMES)):
                mine = (self.box == b) & (self.face == f)
                if mine.any():
                    out.append((b, f, mine))
        return out


def _lattice(length: float, n: int) -> np.ndarray:
    return (np.arange(n) + 0.5) / n * length - length / 2.0


def face_samples(boxes: Sequence[Box], spacing_m: float = 0.1, per_side: tuple[int, int] = (4, 8)) -> FaceSamples:
    """Each face of each box on a lattice about ``spacing_m`` apart, with ``per_side`` (at least, at most)
    samples along each of its edges."""
    pts, nrm, box_i, face_i, area = [], [], [], [], []
    lo, hi = per_side
    for b, box in enumerate(boxes):
        T = np.asarray(box.T_world_object, float)
        half = np.asarray(box.dimensions_m, float) / 2.0
        for f, normal in enumerate(_NORMALS):
            axis = int(np.argmax(np.abs(normal)))
            u_ax, v_ax = [a for a in range(3) if a != axis]
            nu = int(np.clip(round(2 * half[u_ax] / spacing_m), lo, hi))
            nv = int(np.clip(round(2 * half[v_ax] / spacing_m), lo, hi))
            uu, vv = np.meshgrid(_lattice(2 * half[u_ax], nu), _lattice(2 * half[v_ax], nv), indexing="ij")
            local = np.zeros((uu.size, 3))
            local[:, axis] = normal[axis] * half[axis]
            local[:, u_ax], local[:, v_ax] = uu.ravel(), vv.ravel()
            pts.append(local @ T[:3, :3].T + T[:3, 3])
            nrm.append(np.repeat((T[:3, :3] @ normal)[None], uu.size, axis=0))
            box_i.append(np.full(uu.size, b))
            face_i.append(np.full(uu.size, f))
            area.append(np.full(uu.size, 4.0 * half[u_ax] * half[v_ax] / uu.size))
    if not pts:
        empty = np.zeros((0, 3))
        return FaceSamples(tuple(boxes), empty, empty, np.zeros(0, int), np.zeros(0, int), np.zeros(0))
    return FaceSamples(tuple(boxes), np.concatenate(pts), np.concatenate(nrm), np.concatenate(box_i),
                       np.concatenate(face_i), np.concatenate(area))


@dataclass(frozen=True)
class CameraModel:
    """The robot's camera as the planner sees it: a pinhole image (distortion left out: ``margin_px`` keeps
    the box off the image border), the depth range, and ``T_base_camera``: the optical frame in a frame on the
    floor below the camera whose x points where the robot faces (so a stop's pose is a yaw and a position)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    T_base_camera: np.ndarray
    min_range_m: float = 0.5
    max_range_m: float = 3.5
    margin_px: float = 0.0

    @classmethod
    def from_pose(cls, T_world_camera: np.ndarray, K: np.ndarray, width: int, height: int,
                  min_range_m: float, max_range_m: float, margin_frac: float = 0.03) -> "CameraModel":
        """The camera's mount read off one of its poses in the map (its height and pitch as they are now)."""
        T = np.asarray(T_world_camera, float)
        yaw = math.atan2(T[1, 2], T[0, 2])           # the optical axis, on the floor
        base = np.eye(4)
        base[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
        base[:2, 3] = T[:2, 3]
        Kf = np.asarray(K, float)
        return cls(int(width), int(height), float(Kf[0, 0]), float(Kf[1, 1]), float(Kf[0, 2]), float(Kf[1, 2]),
                   np.linalg.inv(base) @ T, min_range_m, max_range_m, margin_frac * min(width, height))

    def poses(self, xy_yaw: np.ndarray) -> np.ndarray:
        """``T_world_camera`` (M, 4, 4) of the robot at each ``[x, y, yaw]`` (M, 3)."""
        p = np.asarray(xy_yaw, float).reshape(-1, 3)
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        base = np.tile(np.eye(4), (len(p), 1, 1))
        base[:, 0, 0], base[:, 0, 1], base[:, 1, 0], base[:, 1, 1] = c, -s, s, c
        base[:, 0, 3], base[:, 1, 3] = p[:, 0], p[:, 1]
        return np.asarray(base @ self.T_base_camera, float)

    def project(self, T_world_camera: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(u, v, z)`` each (M, N): pixels and optical depth of map ``points`` (N, 3) from each pose."""
        T = np.asarray(T_world_camera, float).reshape(-1, 4, 4)
        R_cw = np.transpose(T[:, :3, :3], (0, 2, 1))
        t_cw = -np.einsum("mij,mj->mi", R_cw, T[:, :3, 3])
        pc = np.einsum("mij,nj->mni", R_cw, np.asarray(points, float)) + t_cw[:, None, :]
        z = pc[..., 2]
        safe = np.where(z > 1e-6, z, 1e-6)
        return self.fx * pc[..., 0] / safe + self.cx, self.fy * pc[..., 1] / safe + self.cy, z

    def in_image(self, u: np.ndarray, v: np.ndarray, z: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        m = margin_px
        return np.asarray((z >= self.min_range_m) & (z <= self.max_range_m) & (u >= m - 0.5)
                          & (u <= self.width - 0.5 - m) & (v >= m - 0.5) & (v <= self.height - 0.5 - m), bool)

    def fits(self, T_world_camera: np.ndarray, box: Box) -> np.ndarray:
        """(M,) whether the whole box (its 8 corners) lies in the image, ``margin_px`` off its border."""
        u, v, z = self.project(T_world_camera, box.corners())
        return np.asarray(self.in_image(u, v, z, self.margin_px).all(axis=1), bool)


def _segment_hits_box(origins: np.ndarray, points: np.ndarray, box: Box, grow_m: float = 0.0) -> np.ndarray:
    """(P,): whether the segment from each camera ``origins[p]`` to its point ``points[p]`` (both (P, 3)) passes
    through the box (slab test in the box's frame), not counting its last 2 cm (a point on the box itself is not
    hidden by it)."""
    T = np.asarray(box.T_world_object, float)
    R, t = T[:3, :3], T[:3, 3]
    half = np.asarray(box.dimensions_m, float) / 2.0 + grow_m
    o = (origins - t) @ R                      # (P, 3) in the box frame
    d = (points - t) @ R - o
    length = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    t1 = np.where(np.isnan(t1), -np.inf, t1)
    t2 = np.where(np.isnan(t2), np.inf, t2)
    near = np.max(np.minimum(t1, t2), axis=1)
    far = np.min(np.maximum(t1, t2), axis=1)
    end = 1.0 - 0.02 / np.maximum(length, 1e-6)
    return np.asarray((near <= far) & (far > 0.0) & (near < end), bool)


def _grid_occludes(grid: FloorGrid, origins: np.ndarray, points: np.ndarray, ignore: np.ndarray) -> np.ndarray:
    """(P,): whether the line from each camera ``origins[p]`` to its point ``points[p]`` (both (P, 3)) passes
    below the top of an obstacle cell of the grid (cells in ``ignore`` left out: the target's own footprint),
    marched one cell at a time."""
    out = np.zeros(len(origins), bool)
    blocking = (grid.state == OCCUPIED) & ~ignore
    if not len(origins) or not blocking.any():
        return out
    d = points - origins
    steps = int(np.ceil(np.linalg.norm(d[:, :2], axis=1).max() / grid.resolution_m)) + 1
    top = np.where(blocking, grid.top_m, -np.inf)
    for k in range(1, steps):
        p = origins + (k / steps) * d
        rows, cols = grid.cells_of(p[:, :2])
        ok = grid.inside(rows, cols) & ~out
        out[ok] |= top[rows[ok], cols[ok]] > p[ok, 2]
    return out


def visible(camera: CameraModel, T_world_camera: np.ndarray, samples: FaceSamples, occluders: Sequence[Box] = (),
            grid: FloorGrid | None = None, ignore_cells: np.ndarray | None = None,
            max_incidence_deg: float = 60.0) -> np.ndarray:
    """(M, N): which samples each camera pose sees (module docstring). ``occluders`` are the other boxes (a
    sample's own box never hides it: it is convex, and a face turned away fails the incidence test);
    ``ignore_cells`` (the grid's shape) are cells that hide nothing (the targets' own footprints)."""
    T = np.asarray(T_world_camera, float).reshape(-1, 4, 4)
    u, v, z = camera.project(T, samples.points)
    ok = camera.in_image(u, v, z)
    origins = T[:, :3, 3]
    to_cam = origins[:, None, :] - samples.points[None, :, :]
    cos = np.einsum("mnk,nk->mn", to_cam, samples.normals) / np.maximum(np.linalg.norm(to_cam, axis=2), 1e-9)
    ok &= cos >= math.cos(math.radians(max_incidence_deg))
    sample_ids = np.array([b.id for b in samples.boxes], dtype=object)[samples.box]
    for box in occluders:
        m, n = np.nonzero(ok)
        hidden = _segment_hits_box(origins[m], samples.points[n], box) & (sample_ids[n] != box.id)
        ok[m[hidden], n[hidden]] = False
    if grid is not None and ok.any():
        ignore = np.zeros(grid.shape, bool) if ignore_cells is None else ignore_cells
        m, n = np.nonzero(ok)
        hidden = _grid_occludes(grid, origins[m], samples.points[n], ignore)
        ok[m[hidden], n[hidden]] = False
    return ok


def seen_in_depth(samples: FaceSamples, depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray,
                  max_incidence_deg: float = 60.0, tolerance_m: float = 0.1, pose_error_m: float = 0.04,
                  max_range_m: float = 1e3) -> np.ndarray:
    """(N,): the samples a saved view really shows: in its image, facing the camera within
    ``max_incidence_deg``, and its depth image reads the sample's own depth (within ``tolerance_m``; nearer means
    something stands in front, farther or no reading that it is not there) at a pixel within ``pose_error_m`` of
    where the pose puts it (the SLAM pose is a few centimetres off), and no farther than ``max_range_m``."""
    return depth_verdicts(samples, depth_m, K, T_world_camera, max_incidence_deg, tolerance_m, pose_error_m,
                          max_range_m)[0]


def depth_verdicts(samples: FaceSamples, depth_m: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray,
                   max_incidence_deg: float = 60.0, tolerance_m: float = 0.1, pose_error_m: float = 0.04,
                   max_range_m: float = 1e3) -> tuple[np.ndarray, np.ndarray]:
    """``(seen, absent)``, each (N,): the samples :func:`seen_in_depth` sees, and those the view looks at (in
    the image, facing it, in range) where every depth reading within ``pose_error_m`` lies beyond the sample
    by more than ``tolerance_m`` (the camera sees past the place: the object does not reach there)."""
    h, w = depth_m.shape
    Kf = np.asarray(K, float)
    cam = CameraModel(w, h, Kf[0, 0], Kf[1, 1], Kf[0, 2], Kf[1, 2], np.eye(4), 0.05, max_range_m)
    u, v, z = (a[0] for a in cam.project(T_world_camera, samples.points))
    origin = np.asarray(T_world_camera, float)[:3, 3]
    to_cam = origin - samples.points
    cos = np.einsum("nk,nk->n", to_cam, samples.normals) / np.maximum(np.linalg.norm(to_cam, axis=1), 1e-9)
    ok = cam.in_image(u[None], v[None], z[None])[0] & (cos >= math.cos(math.radians(max_incidence_deg)))
    seen, absent = np.zeros(len(z), bool), np.zeros(len(z), bool)
    for n in np.flatnonzero(ok):
        k = int(min(np.ceil(Kf[0, 0] * pose_error_m / max(z[n], 0.1)), 15))
        r0, r1 = max(int(round(v[n])) - k, 0), min(int(round(v[n])) + k + 1, h)
        c0, c1 = max(int(round(u[n])) - k, 0), min(int(round(u[n])) + k + 1, w)
        patch = depth_m[r0:r1, c0:c1]
        valid = patch[patch > 0]
        seen[n] = bool((np.abs(valid - z[n]) <= tolerance_m).any())
        absent[n] = bool(valid.size) and bool((valid > z[n] + tolerance_m).all())
    return seen, absent


def footprint_cells(grid: FloorGrid, boxes: Sequence[Box], grow_m: float) -> np.ndarray:
    """(grid shape) the cells whose centre lies in any box's footprint grown by ``grow_m``."""
    h, w = grid.shape
    rows, cols = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    centres = grid.centres(rows, cols)
    out = np.zeros(h * w, bool)
    for box in boxes:
        T = np.asarray(box.T_world_object, float)
        x_axis = T[:2, 0] / max(float(np.linalg.norm(T[:2, 0])), 1e-9)
        y_axis = np.array([-x_axis[1], x_axis[0]])
        d = centres - T[:2, 3]
        half = np.asarray(box.dimensions_m, float)[:2] / 2.0 + grow_m
        out |= (np.abs(d @ x_axis) <= half[0]) & (np.abs(d @ y_axis) <= half[1])
    return out.reshape(h, w)


def distance_to_footprint(xy: npt.ArrayLike, box: Box) -> np.ndarray:
    """Distance on the floor from points ``xy`` (N, 2) to the box's footprint (0 inside it)."""
    T = np.asarray(box.T_world_object, float)
    x_axis = T[:2, 0] / max(float(np.linalg.norm(T[:2, 0])), 1e-9)
    y_axis = np.array([-x_axis[1], x_axis[0]])
    d = np.asarray(xy, float).reshape(-1, 2) - T[:2, 3]
    local = np.stack([d @ x_axis, d @ y_axis], axis=1)
    return np.asarray(np.linalg.norm(np.maximum(np.abs(local) - np.asarray(box.dimensions_m, float)[:2] / 2.0, 0.0),
                                     axis=1), float)
