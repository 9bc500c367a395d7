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
with the box pose it was labeled with), so :func:`final_box` refits once from all sides; then
:func:`align_views` reads each view's points again against the refit box: the faces and edges a
view sees give its own offset (what the per-view refinement left of its pose error), fitted for all
views at once, and each view is labeled with the box moved by it.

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
    box_resultant: float = 0.3        # side normals at least this aligned (4θ resultant) make a box
    extent_quantile: float = 0.01     # the bounding cuboid's robust extent (not round, not a box)
    circle_tolerance_m: float = 0.008  # a round shape's side points within this of its circle
    edge_quantile: float = 0.02       # the neighbouring faces' edge where a side is not seen
    edge_band_m: float = 0.04         # ... taken again over the points this near it (see _edge)
    max_edge_grow_m: float = 0.02     # ... which lies at most this far outside the taught face
    max_edge_shrink_m: float = 0.05   # ... or this far inside it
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
    import open3d as o3d  # lazy: start-up cost (open3d, only where it is used)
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


def _edge(outward_m: np.ndarray, s: SnapSettings) -> float:
    """Where the points of a face stop along one of its directions (``outward_m``: their positions
    along it, m). A quantile over the whole face lies ``edge_quantile`` of the face's width inside
    its edge (1.2 cm on a 60 cm table top); taken again over the points within ``edge_band_m`` of
    that first estimate, it lies the same fraction of the band inside (under a millimetre), and the
    few stray points beyond the edge still do not decide it."""
    first = float(np.quantile(outward_m, 1 - s.edge_quantile))
    band = outward_m[outward_m >= first - s.edge_band_m]
    if len(band) < s.min_face_points:
        return first
    return float(np.quantile(band, 1 - s.edge_quantile))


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
        from scipy.spatial import cKDTree  # lazy: start-up cost (scipy, only where it is used)
        face_ok_pts = cand_ok[cKDTree(cand).query(pts)[1]]
    side = np.abs(n[:, 2]) < 0.3
    # 1. the yaw: side normals modulo 90 deg
    shape, yaw = _yaw(n[side], s)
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
    body = (q[:, 2] > bottom + s.support_cut_m) & (q[:, 2] <= top + s.max_shift_m)
    # a round shape: the circle through its side points (their normals radial), whose bounding
    # square is the box; points of a neighbour (a flat face against it) do not fit and are left out
    circle = _circle(q[body & side], m[body & side], half, s) if shape == "bounding" else None
    # the top face out to the taught footprint grown by max_shift_m (at the top's height: not a neighbour's)
    top_wide = (m[:, 2] > s.normal_cos) & (np.abs(q[:, 2] - top) <= s.support_cut_m) \
        & (np.abs(q[:, 0]) <= half[0] + s.max_shift_m) & (np.abs(q[:, 1]) <= half[1] + s.max_shift_m)
    lo_hi = _sides(_YawedPoints(q, m, face_ok_pts, body, top_wide), half, shape, circle, s, faces)
    dims = np.array([lo_hi[0, 1] - lo_hi[0, 0], lo_hi[1, 1] - lo_hi[1, 0], top - bottom])
    centre = np.array([lo_hi[0].mean(), lo_hi[1].mean(), (top + bottom) / 2.0])
    if np.any(dims <= 0.005):
        prior.reason = f"degenerate fit {dims.round(4).tolist()}"
        return prior
    Rz = rot_z(yaw)
    return SnapResult(dims, make_T(Rz, Rz @ centre), shape, faces, math.degrees(yaw), int(len(pts)), "")


def _yaw(side_normals: np.ndarray, s: SnapSettings) -> tuple[Literal["box", "bounding"], float]:
    """``("box", yaw)`` when the side normals agree modulo 90 deg, else ``("bounding", 0)``."""
    shape: Literal["box", "bounding"] = "bounding"
    yaw = 0.0
    if len(side_normals) >= s.min_face_points:
        theta = np.arctan2(side_normals[:, 1], side_normals[:, 0])
        c, sn = np.cos(4 * theta).mean(), np.sin(4 * theta).mean()
        resultant = float(np.hypot(c, sn))
        if resultant >= s.box_resultant:
            shape = "box"
            yaw = math.atan2(sn, c) / 4.0
            if abs(math.degrees(yaw)) > s.max_yaw_deg:
                yaw = 0.0
    return shape, yaw


@dataclass(frozen=True)
class _YawedPoints:
    """The object's thinned points ``q`` and normals ``m`` in the yaw-corrected frame, whether each may
    place a side face on x / y (``face_ok``), and the masks the side faces are found in: the body
    (above the support, below the top) and the top face out to the grown footprint (``top_wide``)."""

    q: np.ndarray
    m: np.ndarray
    face_ok: np.ndarray
    body: np.ndarray
    top_wide: np.ndarray


def _sides(pts: _YawedPoints, half: np.ndarray, shape: Literal["box", "bounding"], circle: np.ndarray | None,
           s: SnapSettings, faces: dict[str, FaceSource]) -> np.ndarray:
    """The four side faces: ``[[x_lo, x_hi], [y_lo, y_hi]]``; where each came from goes into ``faces``."""
    lo_hi = np.array([[-half[0], half[0]], [-half[1], half[1]]])
    for axis, sign in SIDES:
        key = f"{'+' if sign > 0 else '-'}{'xy'[axis]}"
        if shape == "bounding" and circle is not None:
            lo_hi[axis, (sign + 1) // 2] = circle[axis] + sign * circle[2]
            faces[key] = "circle"
            continue
        found = _extent_face(pts, axis, sign, half, s) if shape == "bounding" else _box_face(pts, axis, sign, half, s)
        if found is None:
            faces[key] = "prior"
        else:
            lo_hi[axis, (sign + 1) // 2], faces[key] = found
    return lo_hi


def _extent_face(pts: _YawedPoints, axis: int, sign: int, half: np.ndarray,
                 s: SnapSettings) -> tuple[float, FaceSource] | None:
    """A shape that is no box: its extent along the axis (a quantile of the points near the face)."""
    q, other, taught = pts.q, 1 - axis, sign * half[axis]
    near = pts.body & (np.abs(q[:, other]) <= half[other] + s.max_shift_m) \
        & (sign * (q[:, axis] - taught) <= s.max_shift_m) & (sign * q[:, axis] > 0)
    if near.sum() >= s.min_face_points:
        return float(sign * np.quantile(sign * q[near, axis], 1 - s.extent_quantile)), "extent"
    return None


def _box_face(pts: _YawedPoints, axis: int, sign: int, half: np.ndarray,
              s: SnapSettings) -> tuple[float, FaceSource] | None:
    """A box's side face: its own points, else where the faces next to it end, else None (the prior)."""
    q, m, other, taught = pts.q, pts.m, 1 - axis, sign * half[axis]
    on_face = pts.body & (sign * m[:, axis] > s.normal_cos) & (np.abs(q[:, other]) <= half[other]) \
        & (np.abs(q[:, axis] - taught) <= s.max_shift_m) & pts.face_ok[:, axis]
    if on_face.sum() >= s.min_face_points:
        return float(np.median(q[on_face, axis])), "points"
    # not seen itself: where the faces next to it end (the top, the two sides across it; a
    # convex box's face is seen to its far edge), within max_shift_m of the taught face
    across = pts.body & (np.abs(m[:, other]) > s.normal_cos) & (np.abs(np.abs(q[:, other]) - half[other])
                                                                 <= s.max_shift_m)
    nxt = (pts.top_wide | across) & (sign * q[:, axis] > 0) & (sign * (q[:, axis] - taught) <= s.max_shift_m) \
        & pts.face_ok[:, axis]
    if nxt.sum() >= s.min_face_points:
        edge = sign * _edge(sign * q[nxt, axis], s)
        # an edge is where the points stop: on a dark or grazing face that can be well past
        # the face, so it may not grow the box by more than max_edge_grow_m; inside the taught
        # face it is where the object's own top and sides end (the taught face can be a few
        # centimetres out where the person's far point was), up to max_edge_shrink_m
        edge = sign * min(sign * edge, sign * taught + s.max_edge_grow_m)
        if sign * (edge - taught) >= -s.max_edge_shrink_m:
            return edge, "edge"
    return None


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
    # the box pose SLAM alone gave this view (the refinement record's ``T_world_object_slam``), if known
    T_world_object_slam: np.ndarray | None = None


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
class Alignment:
    """The views aligned to one box (:func:`align_views`): ``T_snapped_aligned`` is the aligned box
    frame in the snapped one; ``offsets_m[v]`` is where view v's points put that box (the snapped
    frame's axes, m): view v is labeled with the box moved by it. ``observations`` per view: the
    faces and edges it saw; ``reason`` is set when nothing was aligned (every offset zero)."""

    dimensions_m: np.ndarray
    T_snapped_aligned: np.ndarray
    offsets_m: list[np.ndarray]
    observations: list[int]
    reason: str = ""
    # a round shape: each view's turn about the box's axis back to the yaw SLAM gave it (deg)
    turns_deg: list[float] = field(default_factory=list)

    def to_json(self, view_ids: Sequence[str]) -> dict[str, Any]:
        return {"dimensions_m": np.round(self.dimensions_m, 5).tolist(),
                "T_snapped_aligned": np.round(self.T_snapped_aligned, 6).tolist(),
                "offsets_m": {v: np.round(o, 5).tolist() for v, o in zip(view_ids, self.offsets_m)},
                "observations": dict(zip(view_ids, self.observations)), "reason": self.reason,
                "turns_deg": dict(zip(view_ids, np.round(self.turns_deg, 3).tolist()))}


# how much a face seen in a view counts against an edge (where a neighbouring face ends) and
# against the gauge (the views' mean offset is zero: the views' poses are right on average) and the
# pull of each offset to zero (an offset no face fixes stays zero)
_FACE_W, _EDGE_W, _GAUGE_W, _OFFSET_W, _PRIOR_W = 1.0, 0.5, 10.0, 0.05, 0.05
_ALIGN_MIN_POINTS = 25
_ALIGN_FACE_COS = 0.9
_ALIGN_OUTLIER_M = 0.015
_ALIGN_HUBER_M = 0.004
_ALIGN_MAX_OFFSET_M = 0.03


def _view_observations(q: np.ndarray, ok: np.ndarray, half: np.ndarray, s: SnapSettings
                       ) -> list[tuple[int, int, float, float]]:
    """The side faces one view sees, in the snapped box frame (box centred at the origin, half
    sizes ``half``): ``(axis, end, position_m, weight)``, axis 0 / 1 (x / y), end 0 the low face,
    1 the high one."""
    out: list[tuple[int, int, float, float]] = []
    ax, ay = np.abs(q[:, 0]), np.abs(q[:, 1])
    cand = (ax <= half[0] + s.margin_m) & (ay <= half[1] + s.margin_m) \
        & (q[:, 2] > -half[2] + s.support_cut_m) & (q[:, 2] <= half[2] + s.margin_m)
    if cand.sum() < _ALIGN_MIN_POINTS:
        return out
    pts, n = _normals(q[cand], s)
    if len(pts) < _ALIGN_MIN_POINTS:
        return out
    okp = np.tile(ok[0] if len(ok) else np.ones(2, bool), (len(pts), 1))   # one view: one flag pair
    # side points below the top's rim: a rim seen at a grazing angle is a line of points whose
    # normals are any direction across it
    side = (np.abs(n[:, 2]) < 0.3) & (pts[:, 2] < half[2] - s.support_cut_m)
    top_wide = (n[:, 2] > s.normal_cos) & (np.abs(pts[:, 2] - half[2]) <= s.support_cut_m) \
        & (np.abs(pts[:, 0]) <= half[0] + s.max_shift_m) & (np.abs(pts[:, 1]) <= half[1] + s.max_shift_m)
    for axis, sign in SIDES:
        other = 1 - axis
        face = sign * half[axis]
        on = side & (sign * n[:, axis] > _ALIGN_FACE_COS) & (np.abs(pts[:, other]) <= half[other]) \
            & (np.abs(pts[:, axis] - face) <= s.max_shift_m) & okp[:, axis]
        # a face seen across at least half its width (not the blurred normals at a corner of
        # the face next to it, seen at a grazing angle)
        if on.sum() >= _ALIGN_MIN_POINTS and np.ptp(np.quantile(pts[on, other], [0.05, 0.95])) >= half[other]:
            out.append((axis, (sign + 1) // 2, float(np.median(pts[on, axis])), _FACE_W))
            continue
        across = side & (np.abs(n[:, other]) > s.normal_cos) \
            & (np.abs(np.abs(pts[:, other]) - half[other]) <= s.max_shift_m)
        nxt = (top_wide | across) & (sign * pts[:, axis] > 0) & (sign * (pts[:, axis] - face) <= s.max_shift_m) \
            & okp[:, axis]
        if nxt.sum() >= _ALIGN_MIN_POINTS:
            edge = sign * _edge(sign * pts[nxt, axis], s)
            if abs(edge - face) <= s.max_shift_m:
                out.append((axis, (sign + 1) // 2, edge, _EDGE_W))
    return out


def _solve_axis(obs: list[tuple[int, int, float, float]], n_views: int, prior: tuple[float, float]
                ) -> tuple[np.ndarray, np.ndarray]:
    """Faces (lo, hi) and view offsets along one axis from ``(view, end, position, weight)``: a
    view sees face ``end`` at its position plus its offset. Least squares with the views' offsets
    summing to zero, each pulled weakly to zero and the faces to ``prior``; reweighted (Huber,
    ``_ALIGN_HUBER_M``) so that a few stray observations do not pull it, and without those more
    than ``_ALIGN_OUTLIER_M`` off at the end."""
    n = 2 + n_views
    A = np.zeros((len(obs), n))
    b = np.array([pos for _, _, pos, _ in obs], float)
    w0 = np.array([w for _, _, _, w in obs], float)
    for i, (v, end, _, _) in enumerate(obs):
        A[i, end], A[i, 2 + v] = 1.0, 1.0
    fixed_A = [np.r_[np.zeros(2), np.full(n_views, _GAUGE_W)]]
    fixed_b = [0.0]
    for v in range(n_views):
        r = np.zeros(n)
        r[2 + v] = _OFFSET_W
        fixed_A.append(r)
        fixed_b.append(0.0)
    for end in range(2):
        r = np.zeros(n)
        r[end] = _PRIOR_W
        fixed_A.append(r)
        fixed_b.append(_PRIOR_W * prior[end])
    w = w0.copy()
    x = np.r_[np.asarray(prior, float), np.zeros(n_views)]
    for it in range(8):
        sw = np.sqrt(w)
        x = np.linalg.lstsq(np.vstack([A * sw[:, None], np.asarray(fixed_A)]),
                            np.r_[b * sw, np.asarray(fixed_b)], rcond=None)[0]
        r = np.abs(b - A @ x)
        if it == 7:
            break
        w = w0 * np.minimum(1.0, _ALIGN_HUBER_M / np.maximum(r, 1e-9))
        if it == 6:
            w = np.where(r <= _ALIGN_OUTLIER_M, w, 0.0)
    return x[:2], np.clip(x[2:], -_ALIGN_MAX_OFFSET_M, _ALIGN_MAX_OFFSET_M)


def align_views(views: Sequence[ObjectView], snap: SnapResult, settings: SnapSettings | None = None) -> Alignment:
    """Align the views to the snapped box and to each other: each view's own points say where
    the faces it sees are (in the frame of its own label); one least-squares fit per axis gives the
    box's faces and each view's offset (the rest of its pose error after the refinement), the
    views' offsets summing to zero. A view's offset along an axis is fixed by the faces it sees
    across that axis, or by where the faces along it end (the far edge of the top); an offset
    nothing fixes stays zero. The height is not aligned (the support under every view fixes it).
    Only an upright box is moved; a round shape is turned instead (:func:`_round_turns`); an
    irregular one (its bounding extents) is left as the snap gave it."""
    s = settings or SnapSettings()
    zero = [np.zeros(3) for _ in views]
    half = np.asarray(snap.dimensions_m, float) / 2.0
    if snap.shape == "bounding" and all(snap.faces.get(k) == "circle" for k in ("+x", "-x", "+y", "-y")):
        return _round_turns(views, snap)
    if snap.shape != "box" or len(views) < 2:
        why = "not an upright box" if snap.shape != "box" else "fewer than two views"
        return Alignment(np.asarray(snap.dimensions_m, float), np.eye(4), zero, [0] * len(views), why)
    T_snapped_prior = invert_T(snap.T_prior_snapped)
    per_axis: list[list[tuple[int, int, float, float]]] = [[], []]
    counts = []
    for i, v in enumerate(views):
        pts, ok = fuse_views([v], s.loose_cos)
        obs = _view_observations(apply_T(T_snapped_prior, pts), ok, half, s)
        counts.append(len(obs))
        for axis, end, pos, w in obs:
            per_axis[axis].append((i, end, pos, w))
    # the height is not aligned: the support under every view fixes it already, and the top of a
    # shape that is not a box (a handle) is seen by few views
    lo_hi = np.array([[-half[0], half[0]], [-half[1], half[1]], [-half[2], half[2]]])
    offsets = np.zeros((len(views), 3))
    for axis in range(2):
        lo_hi[axis], offsets[:, axis] = _solve_axis(per_axis[axis], len(views), (-half[axis], half[axis]))
    dims = lo_hi[:, 1] - lo_hi[:, 0]
    if np.any(dims <= 0.005) or np.any(np.abs(dims - 2.0 * half) > s.max_shift_m):
        return Alignment(2.0 * half, np.eye(4), zero, counts, f"implausible aligned size {dims.round(4).tolist()}")
    return Alignment(dims, make_T(np.eye(3), lo_hi.mean(axis=1)), [o for o in offsets], counts)


def _round_turns(views: Sequence[ObjectView], snap: SnapResult) -> Alignment:
    """A round shape (a cylinder): its own points fix where its axis is but not its yaw, so the
    yaw the refinement gave a view came from whatever else was near (a neighbour's face) and was
    measured worse than SLAM's (the helium container: 3.4-3.8 deg median against SLAM's ~1.5); its
    bounding cuboid turns back about its axis to the yaw SLAM gave the view (its position stays
    the refined one). A view with no SLAM pose keeps its own."""
    turns = []
    for v in views:
        if v.T_world_object_slam is None:
            turns.append(0.0)
            continue
        R = nearest_rotation(np.asarray(v.T_world_object, float)[:3, :3]).T \
            @ nearest_rotation(np.asarray(v.T_world_object_slam, float)[:3, :3])
        turns.append(math.degrees(math.atan2(R[1, 0], R[0, 0])))
    return Alignment(np.asarray(snap.dimensions_m, float), np.eye(4), [np.zeros(3) for _ in views],
                     [0] * len(views), "", turns)


@dataclass
class FinalBox:
    """The box refit from all views: its dimensions, its pose in the taught object frame, and
    the pose every input view should be labeled with (``T_world_object`` of the view times
    ``T_prior_final_per_view`` of it: the refit box moved by the view's offset from the alignment,
    or turned by its turn for a round shape)."""

    snap: SnapResult
    T_world_object_per_view: list[np.ndarray]
    alignment: Alignment | None = None
    T_prior_final_per_view: list[np.ndarray] = field(default_factory=list)

    @property
    def dimensions_m(self) -> np.ndarray:
        return self.snap.dimensions_m if self.alignment is None or self.alignment.reason \
            else self.alignment.dimensions_m

    @property
    def T_prior_final(self) -> np.ndarray:
        """The refit box in the taught object frame, for a view with no offset of its own."""
        if self.alignment is None or self.alignment.reason:
            return self.snap.T_prior_snapped
        return self.snap.T_prior_snapped @ self.alignment.T_snapped_aligned


def final_box(views: Sequence[ObjectView], dimensions_m: npt.ArrayLike,
              settings: SnapSettings | None = None) -> FinalBox:
    """Refit the taught box once from the points of every view (the far sides seen too); a side
    face takes no points from a view whose pose is not fixed along its normal; then align the
    views to the box and each other (:func:`align_views`)."""
    s = settings or SnapSettings()
    points, face_ok = fuse_views(views, s.loose_cos)
    snap = snap_box(points, dimensions_m, s, face_ok)
    alignment = align_views(views, snap, s) if snap.shape != "prior" else None
    if alignment is None or alignment.reason:
        per = [snap.T_prior_snapped for _ in views]
    else:
        turns = alignment.turns_deg or [0.0] * len(views)
        per = [snap.T_prior_snapped @ make_T(rot_z(math.radians(t)), alignment.T_snapped_aligned[:3, 3] + o)
               for o, t in zip(alignment.offsets_m, turns)]
    return FinalBox(snap, [np.asarray(v.T_world_object, float) @ T for v, T in zip(views, per)], alignment, per)
