"""Snap a taught upright box to the object's own depth points, and refit it from every saved view.

The six feature points give a box good to about a centimetre (the person's pointing). The depth
points of the object itself fix its faces better: :func:`snap_box` takes the points in and near
that box, in its object frame (origin at the box centre, z up), and fits an upright box to them:

1. the support plane (floor, table) from the points in a ring around the footprint near the box
   bottom: the bottom of the box;
2. the yaw from the horizontal normals of the side faces (their angle modulo 90°);
3. the top face height from the points whose normal is up, inside the footprint;
4. each side face from the points whose normal points out of that side and that lie within
   ``max_shift_m`` of the taught face (the prior decides which faces belong to the object: a
   neighbour's face further off is not taken); a side no point shows keeps the taught position,
   or the edge of the top face where the top reaches it.

A shape whose side normals do not gather about four directions (a cylinder) keeps its taught yaw
and gets its bounding cuboid: the square around the circle through its side points when they fit
one (a neighbour's flat face against it does not), else the robust extent of its points.

:func:`fuse_views` carries the object's points of several views into the object frame (each view
with the box pose it was labeled with), so :func:`final_box` refits once from all sides.

Frames: world = the SLAM map (z up), camera optical, object (box centre, z up); ``T_a_b`` maps
points of b into a (docs/conventions.md). Units: metres, degrees.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from labelbot.wire.spatial import apply_T, invert_T, make_T, nearest_rotation, rot_z

FaceSource = Literal["points", "edge", "circle", "extent", "prior"]
# the faces by (axis, sign): x = length, y = width (object frame)
SIDES: tuple[tuple[int, int], ...] = ((0, 1), (0, -1), (1, 1), (1, -1))


@dataclass(frozen=True)
class SnapSettings:
    margin_m: float = 0.03            # candidate points: the taught box grown by this (sides, top)
    max_shift_m: float = 0.03         # a face moves at most this far from the taught one
    max_yaw_deg: float = 8.0          # a yaw correction larger than this is not trusted
    support_ring_m: float = 0.10      # the support plane is sought this far around the footprint
    support_band_m: float = 0.03      # ... within this of the taught bottom
    support_cut_m: float = 0.012      # points this close above the support belong to it
    normal_cos: float = 0.8           # a point belongs to a face when its normal is this close to it
    min_face_points: int = 50
    min_points: int = 60
    box_resultant: float = 0.6        # side normals at least this aligned (4θ resultant) make a box
    extent_quantile: float = 0.01     # the bounding cuboid's robust extent (not round, not a box)
    circle_tolerance_m: float = 0.008  # a round shape's side points within this of its circle
    edge_quantile: float = 0.02       # the neighbouring faces' edge where a side is not seen
    max_edge_grow_m: float = 0.02     # ... which lies at most this far outside the taught face
    loose_cos: float = 0.7            # a view not fixed along u gives no face whose normal is this close to u
    voxel_m: float = 0.004
    normal_radius_m: float = 0.015


@dataclass
class SnapResult:
    """The snapped box: ``dimensions_m`` and ``T_prior_snapped`` (the snapped object frame in the
    taught one: a yaw about z and a shift). ``faces`` says where each face came from."""

    dimensions_m: np.ndarray
    T_prior_snapped: np.ndarray
    shape: Literal["box", "bounding", "prior"]
    faces: dict[str, FaceSource] = field(default_factory=dict)
    yaw_deg: float = 0.0
    points: int = 0
    reason: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"dimensions_m": np.round(self.dimensions_m, 5).tolist(),
                "T_prior_snapped": np.round(self.T_prior_snapped, 6).tolist(), "shape": self.shape,
                "faces": dict(self.faces), "yaw_deg": round(self.yaw_deg, 3), "points": self.points,
                "reason": self.reason}


def _normals(points: np.ndarray, s: SnapSettings) -> tuple[np.ndarray, np.ndarray]:
    """Voxel-thinned points and their unit normals, oriented away from the box centre (the origin)."""
    import open3d as o3d
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.asarray(points, np.float64).reshape(-1, 3))
    pc = pc.voxel_down_sample(s.voxel_m)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=s.normal_radius_m, max_nn=30))
    pts, n = np.asarray(pc.points), np.asarray(pc.normals).copy()
    # outward: horizontally from the vertical axis for side points, up for top points
    radial = pts.copy()
    radial[:, 2] = np.where(np.abs(n[:, 2]) > 0.7, 1.0, 0.0)
    flip = np.einsum("ij,ij->i", n, radial) < 0
    n[flip] *= -1
    return pts, n


def _support_height(points: np.ndarray, half: np.ndarray, s: SnapSettings) -> float | None:
    """Median height of the points in a ring around the footprint near the taught bottom."""
    ax, ay = np.abs(points[:, 0]), np.abs(points[:, 1])
    outside = (ax > half[0] + 0.01) | (ay > half[1] + 0.01)
    ring = (ax <= half[0] + s.support_ring_m) & (ay <= half[1] + s.support_ring_m)
    band = np.abs(points[:, 2] + half[2]) <= s.support_band_m
    z = points[outside & ring & band, 2]
    return float(np.median(z)) if len(z) >= s.min_face_points else None


def _circle(points: np.ndarray, normals: np.ndarray, half: np.ndarray, s: SnapSettings) -> np.ndarray | None:
    """``(cx, cy, r)`` of the vertical cylinder through the side points, or None when it does not
    fit them or lies further than ``max_shift_m`` from the taught box."""
    xy, n = points[:, :2], normals[:, :2]
    keep = np.ones(len(xy), bool)
    c = np.zeros(3)
    tolerances = (0.03, 0.02, 0.015, s.circle_tolerance_m, s.circle_tolerance_m, s.circle_tolerance_m)
    for tol in tolerances:
        if keep.sum() < s.min_face_points:
            return None
        A = np.column_stack([xy[keep], np.ones(keep.sum())])
        b = -(xy[keep] ** 2).sum(axis=1)
        D, E, F = np.linalg.lstsq(A, b, rcond=None)[0]
        cx, cy = -D / 2.0, -E / 2.0
        r2 = cx * cx + cy * cy - F
        if r2 <= 0:
            return None
        c = np.array([cx, cy, math.sqrt(r2)])
        rel = xy - c[:2]
        dist = np.linalg.norm(rel, axis=1)
        radial = np.einsum("ij,ij->i", n, rel) / np.maximum(dist, 1e-9) / np.maximum(np.linalg.norm(n, axis=1), 1e-9)
        keep = (np.abs(dist - c[2]) <= tol) & (radial > s.normal_cos)
    if keep.sum() < s.min_face_points:
        return None
    # the circle must be seen over an arc (at least 4 bins of 15 deg), not fitted to a flat patch
    ang = np.degrees(np.arctan2(xy[keep, 1] - c[1], xy[keep, 0] - c[0]))
    if len(np.unique(np.floor(ang / 15.0))) < 4:
        return None
    if np.any(np.abs(c[:2]) + c[2] > half[:2] + s.max_shift_m) or np.any(c[2] < half[:2] - s.max_shift_m):
        return None
    return c


def snap_box(points_object_m: npt.ArrayLike, dimensions_m: npt.ArrayLike,
             settings: SnapSettings | None = None, face_ok: npt.ArrayLike | None = None) -> SnapResult:
    """Fit the taught box (``dimensions_m``, centred at the origin, z up) to the points around it.

    ``points_object_m`` (N, 3) are in the taught object frame: the object, its support and whatever
    else is near. ``face_ok`` (N, 2) bool, optional: may point i place a side face on object axis x
    (column 0) or y (column 1)? False for the points of a view whose pose is not fixed along that
    axis (:func:`fuse_views`). Returns the taught box unchanged (``shape = "prior"``) when too few
    points are the object's.
    """
    s = settings or SnapSettings()
    half = np.asarray(dimensions_m, np.float64) / 2.0
    p = np.asarray(points_object_m, np.float64).reshape(-1, 3)
    ok_all = np.ones((len(p), 2), bool) if face_ok is None else np.asarray(face_ok, bool).reshape(-1, 2)
    finite = np.all(np.isfinite(p), axis=1)
    p, ok_all = p[finite], ok_all[finite]
    prior = SnapResult(2.0 * half, np.eye(4), "prior", {}, 0.0, 0, "")
    support = _support_height(p, half, s)
    bottom = -half[2] if support is None else support
    if support is not None and abs(support + half[2]) > s.support_band_m:
        bottom = -half[2]
    grow = s.margin_m
    in_cand = ((np.abs(p[:, 0]) <= half[0] + grow) & (np.abs(p[:, 1]) <= half[1] + grow)
               & (p[:, 2] > bottom + s.support_cut_m) & (p[:, 2] <= half[2] + grow))
    cand, cand_ok = p[in_cand], ok_all[in_cand]
    if len(cand) < s.min_points:
        prior.reason = f"only {len(cand)} points of the object near the taught box (need {s.min_points})"
        return prior
    pts, n = _normals(cand, s)
    if len(pts) < s.min_points:
        prior.reason = f"only {len(pts)} points after thinning (need {s.min_points})"
        return prior
    face_ok_pts = np.ones((len(pts), 2), bool)
    if not cand_ok.all():   # the thinned points take the flags of their nearest input point
        from scipy.spatial import cKDTree
        face_ok_pts = cand_ok[cKDTree(cand).query(pts)[1]]
    side = np.abs(n[:, 2]) < 0.3
    # 1. the yaw: side normals modulo 90 deg
    shape: Literal["box", "bounding"] = "bounding"
    yaw = 0.0
    if side.sum() >= s.min_face_points:
        theta = np.arctan2(n[side, 1], n[side, 0])
        c, sn = np.cos(4 * theta).mean(), np.sin(4 * theta).mean()
        resultant = float(np.hypot(c, sn))
        if resultant >= s.box_resultant:
            shape = "box"
            yaw = math.atan2(sn, c) / 4.0
            if abs(math.degrees(yaw)) > s.max_yaw_deg:
                yaw = 0.0
    R = rot_z(-yaw)
    q, m = pts @ R.T, n @ R.T                       # in the yaw-corrected frame
    faces: dict[str, FaceSource] = {}
    # 2. the top: points facing up inside the footprint
    inner = (np.abs(q[:, 0]) <= half[0]) & (np.abs(q[:, 1]) <= half[1])
    up = inner & (m[:, 2] > s.normal_cos) & (np.abs(q[:, 2] - half[2]) <= s.max_shift_m)
    if up.sum() >= s.min_face_points:
        top, faces["top"] = float(np.median(q[up, 2])), "points"
    else:
        top, faces["top"] = float(half[2]), "prior"
    faces["bottom"] = "prior" if support is None or bottom == -half[2] else "points"
    # 3. the sides
    lo_hi = np.array([[-half[0], half[0]], [-half[1], half[1]]])
    body = (q[:, 2] > bottom + s.support_cut_m) & (q[:, 2] <= top + s.max_shift_m)
    # a round shape: the circle through its side points (their normals radial), whose bounding
    # square is the box; points of a neighbour (a flat face against it) do not fit and are left out
    circle = _circle(q[body & side], m[body & side], half, s) if shape == "bounding" else None
    # the top face out to the taught footprint grown by max_shift_m (at the top's height: not a neighbour's)
    top_wide = (m[:, 2] > s.normal_cos) & (np.abs(q[:, 2] - top) <= s.support_cut_m) \
        & (np.abs(q[:, 0]) <= half[0] + s.max_shift_m) & (np.abs(q[:, 1]) <= half[1] + s.max_shift_m)
    for axis, sign in SIDES:
        other = 1 - axis
        key = f"{'+' if sign > 0 else '-'}{'xy'[axis]}"
        taught = sign * half[axis]
        if shape == "bounding" and circle is not None:
            lo_hi[axis, (sign + 1) // 2] = circle[axis] + sign * circle[2]
            faces[key] = "circle"
            continue
        if shape == "bounding":
            near = body & (np.abs(q[:, other]) <= half[other] + s.max_shift_m) \
                & (sign * (q[:, axis] - taught) <= s.max_shift_m) & (sign * q[:, axis] > 0)
            if near.sum() >= s.min_face_points:
                lo_hi[axis, (sign + 1) // 2] = float(sign * np.quantile(sign * q[near, axis], 1 - s.extent_quantile))
                faces[key] = "extent"
            else:
                faces[key] = "prior"
            continue
        on_face = body & (sign * m[:, axis] > s.normal_cos) & (np.abs(q[:, other]) <= half[other]) \
            & (np.abs(q[:, axis] - taught) <= s.max_shift_m) & face_ok_pts[:, axis]
        if on_face.sum() >= s.min_face_points:
            lo_hi[axis, (sign + 1) // 2], faces[key] = float(np.median(q[on_face, axis])), "points"
            continue
        # not seen itself: where the faces next to it end (the top, the two sides across it; a
        # convex box's face is seen to its far edge), within max_shift_m of the taught face
        across = body & (np.abs(m[:, other]) > s.normal_cos) & (np.abs(np.abs(q[:, other]) - half[other])
                                                                 <= s.max_shift_m)
        nxt = (top_wide | across) & (sign * q[:, axis] > 0) & (sign * (q[:, axis] - taught) <= s.max_shift_m) \
            & face_ok_pts[:, axis]
        if nxt.sum() >= s.min_face_points:
            edge = float(sign * np.quantile(sign * q[nxt, axis], 1 - s.edge_quantile))
            # an edge is where the points stop: on a dark or grazing face that can be well past
            # the face, so it may not grow the box by more than max_edge_grow_m
            edge = sign * min(sign * edge, sign * taught + s.max_edge_grow_m)
            if abs(edge - taught) <= s.max_shift_m:
                lo_hi[axis, (sign + 1) // 2], faces[key] = edge, "edge"
                continue
        faces[key] = "prior"
    dims = np.array([lo_hi[0, 1] - lo_hi[0, 0], lo_hi[1, 1] - lo_hi[1, 0], top - bottom])
    centre = np.array([lo_hi[0].mean(), lo_hi[1].mean(), (top + bottom) / 2.0])
    if np.any(dims <= 0.005):
        prior.reason = f"degenerate fit {dims.round(4).tolist()}"
        return prior
    Rz = rot_z(yaw)
    return SnapResult(dims, make_T(Rz, Rz @ centre), shape, faces, math.degrees(yaw), int(len(pts)), "")


@dataclass(frozen=True)
class ObjectView:
    """One saved view of the object: its points (camera frame), the camera's pose and the box pose
    the view was labeled with (both in the world frame of the session)."""

    points_camera_m: np.ndarray
    T_world_camera: np.ndarray
    T_world_object: np.ndarray
    # horizontal world directions the view's pose is not fixed along (the refinement's ``weak_xy``):
    # its points place no side face whose normal is close to one of them
    loose_xy: tuple[tuple[float, float], ...] = ()


def fuse_views(views: Sequence[ObjectView], loose_cos: float = SnapSettings.loose_cos) -> tuple[np.ndarray, np.ndarray]:
    """Every view's points in the object frame of its own label (N, 3), and (N, 2) whether each
    may place a side face on the object's x / y axis (not when its view is loose along that axis
    by more than ``loose_cos``)."""
    out, oks = [], []
    for v in views:
        T_wo = make_T(nearest_rotation(np.asarray(v.T_world_object, float)[:3, :3]),
                      np.asarray(v.T_world_object, float)[:3, 3])
        T_oc = invert_T(T_wo) @ np.asarray(v.T_world_camera, float)
        pts = apply_T(T_oc, np.asarray(v.points_camera_m, float).reshape(-1, 3))
        ok = np.ones(2, bool)
        for u in v.loose_xy:
            u_obj = T_wo[:3, :3].T @ np.array([u[0], u[1], 0.0])
            ok &= np.abs(u_obj[:2]) / max(float(np.linalg.norm(u_obj[:2])), 1e-12) < loose_cos
        out.append(pts)
        oks.append(np.tile(ok, (len(pts), 1)))
    if not out:
        return np.zeros((0, 3)), np.zeros((0, 2), bool)
    return np.vstack(out), np.vstack(oks)


@dataclass
class FinalBox:
    """The box refit from all views: its dimensions, its pose in the taught object frame, and
    the pose every input view should be labeled with (``T_world_object`` of the view times
    ``T_prior_snapped``)."""

    snap: SnapResult
    T_world_object_per_view: list[np.ndarray]

    @property
    def dimensions_m(self) -> np.ndarray:
        return self.snap.dimensions_m


def final_box(views: Sequence[ObjectView], dimensions_m: npt.ArrayLike,
              settings: SnapSettings | None = None) -> FinalBox:
    """Refit the taught box once from the points of every view (the far sides seen too); a side
    face takes no points from a view whose pose is not fixed along its normal."""
    s = settings or SnapSettings()
    points, face_ok = fuse_views(views, s.loose_cos)
    snap = snap_box(points, dimensions_m, s, face_ok)
    return FinalBox(snap, [np.asarray(v.T_world_object, float) @ snap.T_prior_snapped for v in views])
