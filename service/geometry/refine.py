"""Per-view refinement of a taught box against the object's own points.

SLAM is a few centimetres off at every stop, so the box re-placed from the SLAM pose drifts off
the object. At the labeling spot (stop 0) :class:`ObjectRefiner` keeps the object's own points:
the scene cloud inside the box (plus a margin), in the object frame, without the support plane
(points near the box bottom) and outliers. At every later stop those points, placed with the
SLAM-predicted pose, are aligned to the new view's cloud near the box with a point-to-plane ICP
that solves for the only motion a floor robot's pose error has: a yaw about world z and a
horizontal shift (:func:`planar_icp`, 3 unknowns, with a prior at the SLAM pose so directions the
points cannot fix stay put). It is used only when the fit is good and the correction plausible;
otherwise the SLAM pose stays and the record says why. Accepted views grow the model, so stops
that see other faces of the object still find overlap.

Frames: world = the SLAM map (REP-103, z up), camera optical, object (origin at the box centre,
z up); ``T_a_b`` maps points of b into a (docs/conventions.md). Units: metres, degrees.
"""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import Field, asdict, dataclass, field
from types import ModuleType
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, TypeVar

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.cuboid import Cuboid, box_corners
from labelbot.service.geometry.lens import pixel_rays, project_points
from labelbot.wire.spatial import apply_T, invert_T, make_T, nearest_rotation, rot_z
from labelbot.wire.types import CameraIntrinsics, RGBDFrame

if TYPE_CHECKING:
    import open3d as o3d


@dataclass(frozen=True)
class RefineSettings:
    neighbourhood_m: float = 0.12      # the view's points within this of the predicted box are searched
    support_cut_m: float = 0.015       # points this close above the box bottom are the floor/support
    margin_m: float = 0.03             # reference crop: box grown by this on each side
    voxel_m: float = 0.005             # model and target resolution
    max_correspondence_m: tuple[float, ...] = (0.06, 0.03, 0.015)
    min_fitness: float = 0.4           # share of visible model points matched at the finest distance
    max_rmse_m: float = 0.008
    min_points: int = 60               # model points visible and target points needed
    max_correction_deg: float = 10.0
    # the correction's Mahalanobis distance under the prior below (yaw, x, y): a larger one is not
    # a SLAM error but a wrong alignment (3.5 = a 0.35 m shift at no yaw, 0.29 m with a 6 deg yaw, 10.5 deg alone)
    max_mahalanobis: float = 3.5
    # the least information on the shift along any horizontal direction (the smallest eigenvalue of
    # the point-to-plane normal matrix, yaw marginalised: about the number of matched points whose
    # normals face that way); along a weaker direction the SLAM pose is kept. Off (0): measured on
    # the saved benchmark sessions, 15 kept the storage box's length at SLAM in views the points
    # did fix (seed 0: 1.1 / 1.8 / 1.4 -> 2.9 / 7.3 / 4.0 cm corner error), and 5 broke the 6 cm
    # tea pack (a handful of points: its yaw then ran off)
    min_information: float = 0.0
    # ... and along its best direction, absolute and per matched point: below both, the SLAM pose
    # is kept (the view shows a top or a floor-like patch, nothing that faces sideways)
    min_information_total: float = 60.0
    min_information_share: float = 0.03
    # the fit (fitness) along the weakest direction at these offsets (and their negatives): a shift
    # 3 cm or more away that fits better by more than max_rival_gain means the alignment stopped
    # short of its optimum (refused); a profile that falls by less than min_slide_drop from the
    # solution is a slide the points do not fix (kept as refined, but recorded as weak: the view
    # does not grow the model and the final refit takes no face along it from this view)
    slide_offsets_m: tuple[float, ...] = (0.01, 0.02, 0.03, 0.04, 0.06, 0.09, 0.12, 0.15)
    max_rival_gain: float = 0.025
    min_slide_drop: float = 0.01
    max_model_points: int = 20000
    # the solver's prior on the correction (a MAP estimate): directions the points do not pin down
    # (a cylinder's yaw, a wall-like face's slide) stay at the SLAM pose instead of drifting
    prior_yaw_deg: float = 3.0
    prior_shift_m: float = 0.10
    point_noise_m: float = 0.005
    iterations: int = 25


@dataclass
class ViewRefinement:
    """What was used in one view. ``used`` is "reference", "refined" or "slam" (with ``reason``)."""

    used: Literal["reference", "refined", "slam"]
    reason: str
    T_world_object: np.ndarray                     # the pose the view is labeled with
    T_world_object_slam: np.ndarray                # the SLAM-predicted pose
    correction_m: float = 0.0
    correction_deg: float = 0.0
    fitness: float | None = None
    rmse_m: float | None = None
    model_points: int = 0
    target_points: int = 0
    matched_points: int = 0                        # model points matched at the finest distance
    mahalanobis: float | None = None               # of the correction under the solver's prior
    # the shift's information (2x2, world x/y, yaw marginalised) at the solution: how well this
    # view's points fix the box along any horizontal direction u (uᵀ I u, about matched points)
    information_xy: list[list[float]] | None = None
    # horizontal world directions the view's points do not fix the box along: kept at the SLAM
    # pose (``weak_xy``; the final refit takes no face along them from this view), or refined but
    # with a flat fit along them (``flat_xy``); either way the view does not grow the model
    weak_xy: list[list[float]] = field(default_factory=list)
    flat_xy: list[list[float]] = field(default_factory=list)

    def constrained_along(self, direction_xy: npt.ArrayLike, min_information: float) -> bool:
        """Did this view's points fix the box along the horizontal world ``direction_xy``?"""
        return information_along(self.information_xy, direction_xy) >= min_information

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["T_world_object"] = np.round(self.T_world_object, 6).tolist()
        d["T_world_object_slam"] = np.round(self.T_world_object_slam, 6).tolist()
        for k in ("correction_m", "correction_deg", "fitness", "rmse_m", "mahalanobis"):
            if d[k] is not None:
                d[k] = round(float(d[k]), 5)
        if self.information_xy is not None:
            d["information_xy"] = np.round(np.asarray(self.information_xy, float), 2).tolist()
        for k in ("weak_xy", "flat_xy"):
            d[k] = np.round(np.asarray(d[k], float).reshape(-1, 2), 4).tolist()
        return d


def information_along(information_xy: Any, direction_xy: npt.ArrayLike) -> float:
    """``uᵀ I u`` for the unit horizontal ``direction_xy``; inf when there is no information matrix
    (a reference view, or a record written before it was kept: taken as constrained)."""
    if information_xy is None:
        return math.inf
    u = np.asarray(direction_xy, float).reshape(-1)[:2]
    u = u / max(float(np.linalg.norm(u)), 1e-12)
    return float(u @ np.asarray(information_xy, float).reshape(2, 2) @ u)


def _o3d() -> ModuleType:
    import open3d as o3d  # lazy: start-up cost (open3d, only where it is used)
    return o3d


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    o3d = _o3d()
    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    return pc


def _inside(points_object: np.ndarray, half_m: np.ndarray, grow_m: float, bottom_cut_m: float) -> np.ndarray:
    """Mask of object-frame points in the box grown by ``grow_m`` (sides, top), minus the support slab."""
    p = points_object
    return ((np.abs(p[:, 0]) <= half_m[0] + grow_m) & (np.abs(p[:, 1]) <= half_m[1] + grow_m)
            & (p[:, 2] >= -half_m[2] + bottom_cut_m) & (p[:, 2] <= half_m[2] + grow_m))


def _rigid(T: np.ndarray) -> np.ndarray:
    return make_T(nearest_rotation(T[:3, :3]), T[:3, 3])


def _planar_T(x: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """World correction for ``x = (yaw_rad, dx_m, dy_m)``: yaw about world z through ``pivot``, then a shift."""
    R = rot_z(float(x[0]))
    t = pivot - R @ pivot + np.array([x[1], x[2], 0.0])
    return make_T(R, t)


def _prior(settings: RefineSettings) -> np.ndarray:
    """The solver's prior on ``(yaw_rad, dx_m, dy_m)`` as a weight relative to one point's noise."""
    s = settings
    return np.diag([(s.point_noise_m / math.radians(s.prior_yaw_deg)) ** 2,
                    (s.point_noise_m / s.prior_shift_m) ** 2, (s.point_noise_m / s.prior_shift_m) ** 2])


def planar_icp(model_m: np.ndarray, target_m: np.ndarray, target_normals: np.ndarray, pivot_m: np.ndarray,
               distances_m: Sequence[float], settings: RefineSettings, lock_yaw: bool = False,
               keep_xy: Sequence[npt.ArrayLike] = (), x0: npt.ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Point-to-plane ICP restricted to a yaw about z through ``pivot_m`` and an x/y shift.

    Points are in one frame whose z is world up. Each step solves the linearised least squares
    ``(JᵀJ + W) δ = -(Jᵀr + W x)`` where ``W`` is a Gaussian prior at zero correction
    (``prior_yaw_deg``, ``prior_shift_m``, relative to ``point_noise_m`` per point). Correspondences:
    the nearest target point within each distance of ``distances_m`` in turn. Returns
    ``(x = [yaw_rad, dx_m, dy_m], T_correction)``. ``lock_yaw``: solve for the shift only;
    ``keep_xy``: horizontal unit directions along which the shift stays at zero (the SLAM pose);
    ``x0``: where to start (default: no correction).
    """
    s = settings
    tree = cKDTree(target_m)
    W = _prior(s)
    if lock_yaw:
        W[0, 0] = 1e12
    for u in keep_xy:
        uu = np.asarray(u, float).reshape(2)
        W[1:, 1:] += 1e12 * np.outer(uu, uu)
    x = np.zeros(3) if x0 is None else np.asarray(x0, float).copy()
    for dist in distances_m:
        for _ in range(s.iterations):
            p = apply_T(_planar_T(x, pivot_m), model_m)
            d, j = tree.query(p, distance_upper_bound=dist)
            ok = np.isfinite(d)
            if ok.sum() < 6:
                break
            p, q, n = p[ok], target_m[j[ok]], target_normals[j[ok]]
            a = p - pivot_m
            r = np.einsum("ij,ij->i", n, p - q)
            J = np.column_stack([n[:, 1] * a[:, 0] - n[:, 0] * a[:, 1], n[:, 0], n[:, 1]])
            step = -np.linalg.solve(J.T @ J + W, J.T @ r + W @ x)
            x = x + step
            if abs(step[0]) < 1e-6 and np.hypot(step[1], step[2]) < 1e-6:
                break
    return x, _planar_T(x, pivot_m)


def planar_information(model_m: np.ndarray, target_m: np.ndarray, target_normals: np.ndarray, pivot_m: np.ndarray,
                       x: np.ndarray, distance_m: float, lock_yaw: bool = False) -> tuple[np.ndarray, int]:
    """The shift's information at the solution ``x`` of :func:`planar_icp`: ``JᵀJ`` of the matches
    within ``distance_m`` with the yaw marginalised (its Schur complement; the shift block alone
    when the yaw is locked), 2x2 in the solving frame's x/y. Its eigenvalues count about how many
    matched points face each horizontal direction: near zero along a face's slide. Also returns how
    many model points were matched."""
    tree = cKDTree(target_m)
    p = apply_T(_planar_T(x, pivot_m), model_m)
    d, j = tree.query(p, distance_upper_bound=distance_m)
    ok = np.isfinite(d)
    if not ok.any():
        return np.zeros((2, 2)), 0
    n, a = target_normals[j[ok]], p[ok] - pivot_m
    J = np.column_stack([n[:, 1] * a[:, 0] - n[:, 0] * a[:, 1], n[:, 0], n[:, 1]])
    H = J.T @ J
    S = H[1:, 1:]
    if not lock_yaw and H[0, 0] > 1e-12:
        S = S - np.outer(H[1:, 0], H[0, 1:]) / H[0, 0]
    return 0.5 * (S + S.T), int(ok.sum())


def slide_profile(model_m: np.ndarray, target_m: np.ndarray, x: np.ndarray, u: npt.ArrayLike, distance_m: float,
                  offsets_m: npt.ArrayLike, max_points: int = 4000) -> np.ndarray:
    """The fitness (share of ``model_m`` points within ``distance_m`` of a target point) with the
    solution ``x`` of :func:`planar_icp` shifted by each of ``offsets_m`` along the horizontal unit
    ``u``: a well-fixed alignment peaks at 0 and falls off on both sides; a flat profile is a slide
    the points do not fix, a higher value away from 0 an alignment that stopped short of its
    optimum. Uses at most ``max_points`` evenly spaced model points."""
    if len(model_m) > max_points:
        model_m = model_m[np.linspace(0, len(model_m) - 1, max_points).astype(int)]
    tree = cKDTree(target_m)
    uu = np.asarray(u, float).reshape(2)
    out = []
    for o in np.asarray(offsets_m, float).reshape(-1):
        xo = np.asarray(x, float) + np.array([0.0, o * uu[0], o * uu[1]])
        d, _ = tree.query(apply_T(_planar_T(xo, np.zeros(3)), model_m), distance_upper_bound=distance_m)
        out.append(float(np.isfinite(d).mean()))
    return np.asarray(out)


@dataclass
class _Alignment:
    """One view's alignment: the model's points facing the camera, the view's points near the box and
    their normals, in a frame at the predicted box centre with world axes."""

    model_c: np.ndarray
    target_c: np.ndarray
    normals_c: np.ndarray
    model_o: np.ndarray         # the same model points in the object's frame
    T_wc: np.ndarray            # the camera's SLAM pose


class ObjectRefiner:
    """Keeps one object's points from the first view and aligns them in later views."""

    def __init__(self, dimensions_m: npt.ArrayLike, T_world_object: np.ndarray,
                 settings: RefineSettings | None = None) -> None:
        self.settings = settings or RefineSettings()
        self.dimensions_m = np.asarray(dimensions_m, dtype=np.float64)
        self.T_world_object = np.asarray(T_world_object, dtype=np.float64)
        # the paper's box pose may be non-orthonormal: the model lives in the nearest rigid frame
        self.T_world_model = _rigid(self.T_world_object)
        self.model_object_m: np.ndarray | None = None      # (N,3) object frame
        self.normals_object: np.ndarray | None = None      # (N,3) unit, pointing out of the object

    @property
    def half_m(self) -> np.ndarray:
        return self.dimensions_m / 2.0

    # --- the model -------------------------------------------------------------------------------
    def _add_to_model(self, points_object: np.ndarray, camera_object: np.ndarray) -> None:
        s = self.settings
        pts = points_object if self.model_object_m is None else np.vstack([self.model_object_m, points_object])
        pc = _cloud(pts).voxel_down_sample(s.voxel_m)
        if len(pc.points) >= 20:
            pc, _ = pc.remove_statistical_outlier(nb_neighbors=16, std_ratio=2.5)
        o3d = _o3d()
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * s.voxel_m + 0.01, max_nn=30))
        normals = np.asarray(pc.normals)
        pts = np.asarray(pc.points)
        # orient away from the object centre (outward), so visibility can be judged from a camera
        flip = np.einsum("ij,ij->i", normals, pts) < 0
        normals[flip] *= -1
        if len(pts) > s.max_model_points:
            keep = np.linspace(0, len(pts) - 1, s.max_model_points).astype(int)
            pts, normals = pts[keep], normals[keep]
        self.model_object_m, self.normals_object = pts, normals

    def set_reference(self, points_camera_m: np.ndarray, T_world_camera: np.ndarray) -> ViewRefinement:
        """Stop 0: keep the points inside the box (object frame), without support plane and outliers."""
        s = self.settings
        T_object_camera = invert_T(self.T_world_model) @ np.asarray(T_world_camera, float)
        p = apply_T(T_object_camera, np.asarray(points_camera_m, float).reshape(-1, 3))
        own = p[_inside(p, self.half_m, s.margin_m, s.support_cut_m)]
        rec = ViewRefinement("reference", "", self.T_world_object.copy(), self.T_world_object.copy())
        if len(own) < s.min_points:
            rec.reason = f"only {len(own)} points inside the box at the first view: no reference"
            return rec
        self._add_to_model(own, T_object_camera[:3, 3])
        rec.model_points = 0 if self.model_object_m is None else int(len(self.model_object_m))
        return rec

    def set_box_model(self) -> None:
        """A model from the box itself (its top and its four sides, with their outward normals), for
        an object taught in an earlier session: no view of this session has its points at a known
        pose, so every view is aligned to the box's own surface (grown by what the views see)."""
        s = self.settings
        h = self.half_m
        faces = [(2, 1.0)] + [(axis, sign) for axis in (0, 1) for sign in (1.0, -1.0)]
        area = 4 * h[0] * h[1] + 8 * h[2] * (h[0] + h[1])
        step = max(2 * s.voxel_m, float(np.sqrt(area / s.max_model_points)))
        pts, normals = [], []
        for axis, sign in faces:
            u, v = [a for a in range(3) if a != axis]
            lo = {u: -h[u], v: -h[v]}
            if v == 2:
                lo[v] = -h[2] + s.support_cut_m            # not the strip a support hides
            gu = np.arange(lo[u], h[u] + 1e-9, step)
            gv = np.arange(lo[v], h[v] + 1e-9, step)
            uu, vv = np.meshgrid(gu, gv, indexing="ij")
            face = np.zeros((uu.size, 3))
            face[:, u], face[:, v], face[:, axis] = uu.ravel(), vv.ravel(), sign * h[axis]
            n = np.zeros(3)
            n[axis] = sign
            pts.append(face)
            normals.append(np.tile(n, (len(face), 1)))
        self.model_object_m, self.normals_object = np.vstack(pts), np.vstack(normals)

    # --- a later view ----------------------------------------------------------------------------
    def refine(self, points_camera_m: np.ndarray, T_world_camera: np.ndarray,
               T_world_object_pred: np.ndarray | None = None,
               in_view: Callable[[np.ndarray], np.ndarray] | None = None) -> ViewRefinement:
        """The box pose for a view whose camera SLAM puts at ``T_world_camera``.

        ``in_view`` (camera-frame points (N, 3) -> (N,) bool): the fitness the acceptance is judged by counts
        only the model points the view can show at the aligned pose (:func:`view_mask`): a known object's box
        model has every side, and its part out of the image or behind something else would count against the
        fit. The alignment itself uses every model point facing the camera, as without it (a model cut at the
        image border would let the box slide along the cut). Returns the refined ``T_world_object`` when
        accepted, else the SLAM-predicted one.
        """
        T_wc = np.asarray(T_world_camera, float)
        T_wo = self.T_world_object if T_world_object_pred is None else np.asarray(T_world_object_pred, float)
        rec = ViewRefinement("slam", "", T_wo.copy(), T_wo.copy())
        T_wo_box = T_wo
        T_wo = _rigid(T_wo)
        problem = self._problem(points_camera_m, T_wc, T_wo, rec)
        if problem is None:
            return rec
        solution = self._align(problem, rec)
        if solution is None:
            return rec
        T_new = self._accept(problem, rec, *solution, T_wo, T_wo_box, in_view)
        if T_new is None or rec.weak_xy or rec.flat_xy:
            # rejected, or not fixed in every direction: its points would carry a slide into the model
            return rec
        # grow the model with what this view sees of the object (its own frame)
        s = self.settings
        own = apply_T(invert_T(T_new) @ T_wc, np.asarray(points_camera_m, float).reshape(-1, 3))
        own = own[_inside(own, self.half_m, s.margin_m, s.support_cut_m)]
        if len(own) >= s.min_points:
            self._add_to_model(own, (invert_T(T_new) @ T_wc)[:3, 3])
        return rec

    def _problem(self, points_camera_m: np.ndarray, T_wc: np.ndarray, T_wo: np.ndarray,
                 rec: ViewRefinement) -> _Alignment | None:
        """The model's points facing the predicted camera and the view's points near the predicted box,
        in a frame at the box centre with world axes (so the yaw is about world z); None (and the
        reason in ``rec``) with too few of either."""
        o3d = _o3d()
        s = self.settings
        if self.model_object_m is None or self.normals_object is None:
            rec.reason = "no reference points from the first view"
            return None
        # the model's points facing the predicted camera
        cam_object = (invert_T(T_wo) @ T_wc)[:3, 3]
        facing = np.einsum("ij,ij->i", self.normals_object, cam_object - self.model_object_m) > 0
        model = self.model_object_m[facing]
        rec.model_points = int(len(model))
        # the view's points near the predicted box, in the object frame of the prediction
        T_object_camera = invert_T(T_wo) @ T_wc
        p = apply_T(T_object_camera, np.asarray(points_camera_m, float).reshape(-1, 3))
        near = p[_inside(p, self.half_m, s.neighbourhood_m, s.support_cut_m)]
        target = _cloud(near).voxel_down_sample(s.voxel_m)
        rec.target_points = int(len(target.points))
        if len(model) < s.min_points or rec.target_points < s.min_points:
            rec.reason = (f"too few points to align (model {len(model)} facing the camera, "
                          f"view {rec.target_points} near the box; need {s.min_points})")
            return None
        target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * s.voxel_m + 0.01, max_nn=30))
        # solve in a frame at the box centre with world axes, so the yaw is about world z
        R_wo = T_wo[:3, :3]
        return _Alignment(model @ R_wo.T, np.asarray(target.points) @ R_wo.T, np.asarray(target.normals) @ R_wo.T,
                          model, T_wc)

    def _align(self, a: _Alignment, rec: ViewRefinement) -> tuple[np.ndarray, np.ndarray] | None:
        """The planar alignment ``(x, T_c)``, checked along its weakest direction (fixed by the points,
        peaked at the solution); None (the reason in ``rec``) when the points cannot fix it."""
        s = self.settings
        model_c, target_c, normals_c = a.model_c, a.target_c, a.normals_c
        x, T_c = planar_icp(model_c, target_c, normals_c, np.zeros(3), s.max_correspondence_m, s)
        lock = False
        offs = np.asarray(s.slide_offsets_m, float)
        offs = np.concatenate([-offs[::-1], [0.0], offs])
        near, far = np.abs(offs) <= 0.0101, np.abs(offs) >= 0.0299
        if abs(math.degrees(float(x[0]))) > s.max_correction_deg:
            # a symmetric shape (a cylinder, a square box turned by 90 deg) fools the yaw: keep the
            # SLAM yaw, which is good to ~1 deg, and correct the shift alone
            lock = True
            x, T_c = planar_icp(model_c, target_c, normals_c, np.zeros(3), s.max_correspondence_m, s, lock_yaw=True)
            rec.reason = "yaw kept: the points do not fix it"
        notes = [rec.reason] if rec.reason else []
        for attempt in range(2):
            info, matched = planar_information(model_c, target_c, normals_c, np.zeros(3), x,
                                               s.max_correspondence_m[-1], lock)
            lam, vec = np.linalg.eigh(info)
            rec.information_xy, rec.matched_points = info.tolist(), matched
            if lam[1] < s.min_information_total and lam[1] < s.min_information_share * matched:
                rec.reason = "; ".join(notes + [
                    f"the points fix no horizontal direction (information {lam[0]:.0f} / {lam[1]:.0f} < "
                    f"{s.min_information_total:g} and < {s.min_information_share:g} x {matched} matched points)"])
                return None
            u = vec[:, 0]
            if lam[0] < s.min_information:
                # a direction the points do not fix: keep the SLAM pose along it, solve the rest again
                x, T_c = planar_icp(model_c, target_c, normals_c, np.zeros(3), s.max_correspondence_m, s,
                                    lock_yaw=lock, keep_xy=[u])
                rec.weak_xy = [[float(u[0]), float(u[1])]]
                notes.append(f"shift along ({u[0]:+.2f}, {u[1]:+.2f}) kept at SLAM: the points do not fix it "
                             f"(information {lam[0]:.0f} < {s.min_information:g})")
                break
            # the fit along its weakest direction: peaked at the solution, flat, or better elsewhere
            prof = slide_profile(model_c, target_c, x, u, s.max_correspondence_m[-1], offs)
            f0 = float(prof[offs == 0.0][0])
            peak, rival = float(prof[near].max()), float(prof[far].max())
            k = int(np.argmax(np.where(far, prof, -1.0)))
            if rival - f0 > s.max_rival_gain:
                if attempt == 0:
                    # the alignment stopped short of its optimum (a slide along a face): start again there
                    notes.append(f"restarted {100 * offs[k]:+.0f} cm along ({u[0]:+.2f}, {u[1]:+.2f}) "
                                 f"(fitness {rival:.2f} there > {f0:.2f})")
                    x, T_c = planar_icp(model_c, target_c, normals_c, np.zeros(3), s.max_correspondence_m, s,
                                        lock_yaw=lock, x0=x + np.array([0.0, offs[k] * u[0], offs[k] * u[1]]))
                    continue
                rec.reason = "; ".join(notes + [
                    f"a shift of {100 * offs[k]:+.0f} cm along ({u[0]:+.2f}, {u[1]:+.2f}) fits better "
                    f"(fitness {rival:.2f} > {f0:.2f}): not the alignment's optimum"])
                rec.fitness = f0
                return None
            if peak - rival < s.min_slide_drop:
                rec.flat_xy = [[float(u[0]), float(u[1])]]
                notes.append(f"the fit is flat along ({u[0]:+.2f}, {u[1]:+.2f}) (fitness {peak:.3f} within "
                             f"{s.min_slide_drop:g} of {rival:.3f} 3 cm or more away): its points do not "
                             f"fix the box along it")
            break
        rec.reason = "; ".join(notes)
        return x, T_c

    def _accept(self, a: _Alignment, rec: ViewRefinement, x: np.ndarray, T_c: np.ndarray, T_wo: np.ndarray,
                T_wo_box: np.ndarray, in_view: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray | None:
        """Measures the aligned view (fitness, rmse, the correction under the SLAM prior) and takes it
        if every gate passes: ``rec`` then holds the refined box; returns the refined rigid pose."""
        s = self.settings
        rec.mahalanobis = float(math.sqrt(x @ _prior(s) @ x) / s.point_noise_m)
        T_planar_world = make_T(np.eye(3), T_wo[:3, 3]) @ T_c @ make_T(np.eye(3), -T_wo[:3, 3])
        d, _ = cKDTree(a.target_c).query(apply_T(T_c, a.model_c), distance_upper_bound=s.max_correspondence_m[-1])
        inl = np.isfinite(d)
        rec.rmse_m = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else 0.0
        T_new = T_planar_world @ T_wo
        shown = np.ones(len(inl), bool) if in_view is None else in_view(apply_T(invert_T(a.T_wc) @ T_new, a.model_o))
        whole = float(inl.mean())
        rec.fitness = float(inl[shown].mean()) if shown.sum() >= s.min_points else whole
        T_new_box = T_planar_world @ T_wo_box
        rec.correction_m = float(np.linalg.norm(T_new[:3, 3] - T_wo[:3, 3]))
        rec.correction_deg = abs(math.degrees(float(x[0])))
        why = _refusals(rec, whole, s)
        if why:
            rec.reason = "; ".join(([rec.reason] if rec.reason else []) + why)
            return None
        rec.used, rec.T_world_object = "refined", T_new_box
        return T_new


def _refusals(rec: ViewRefinement, whole: float, s: RefineSettings) -> list[str]:
    """Why an alignment is not accepted (none: it is): its fitness (of the model points the view shows) too low,
    or only the shown part fits and it leaves the box free along a direction (``whole``: the fitness of every
    model point facing the camera), its rmse, or a correction implausible under the SLAM prior."""
    why = []
    if rec.fitness is not None and rec.fitness < s.min_fitness:
        why.append(f"fitness {rec.fitness:.2f} < {s.min_fitness:g}")
    elif whole < s.min_fitness and rec.flat_xy:
        why.append(f"only the part of the box in view fits (fitness {rec.fitness:.2f}; {whole:.2f} of the whole "
                   f"box) and it does not fix the box along ({rec.flat_xy[0][0]:+.2f}, {rec.flat_xy[0][1]:+.2f})")
    if rec.fitness and rec.rmse_m is not None and rec.rmse_m > s.max_rmse_m:
        why.append(f"rmse {rec.rmse_m * 1000:.1f} mm > {s.max_rmse_m * 1000:g} mm")
    if rec.mahalanobis is not None and rec.mahalanobis > s.max_mahalanobis:
        why.append(f"correction {rec.correction_m:.3f} m, {rec.correction_deg:.1f} deg: "
                   f"{rec.mahalanobis:.1f} sigma > {s.max_mahalanobis:g} under the SLAM prior")
    if rec.correction_deg is not None and rec.correction_deg > s.max_correction_deg:
        why.append(f"correction {rec.correction_deg:.1f} deg > {s.max_correction_deg:g} deg")
    return why


def box_cloud(depth_mm: np.ndarray, intr: CameraIntrinsics, T_world_camera: np.ndarray, T_world_object: np.ndarray,
              dimensions_m: npt.ArrayLike, grow_m: float) -> np.ndarray | None:
    """Every pixel's point (camera frame, m) inside the image rectangle of the box grown by ``grow_m``.

    Full resolution where the object is (a 6 cm box 2 m away is only ~100 pixels), nothing
    elsewhere. None when the box is not in front of the camera.
    """

    corners = box_corners(invert_T(np.asarray(T_world_camera, float)) @ np.asarray(T_world_object, float),
                          np.asarray(dimensions_m, float) + 2.0 * grow_m)
    front = corners[corners[:, 2] > 0.1]
    if len(front) < len(corners):
        return None
    uv = project_points(front, intr)
    h, w = intr.height, intr.width
    u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [w, h])
    u1, v1 = np.clip(np.ceil(uv.max(axis=0)).astype(int) + 1, 0, [w, h])
    if u1 <= u0 or v1 <= v0:
        return np.zeros((0, 3))
    z = np.asarray(depth_mm)[v0:v1, u0:u1].astype(np.float64) * 0.001
    ok = np.isfinite(z) & (z > 0.1) & (z < 10.0)
    rays = pixel_rays(intr)[v0:v1, u0:u1][ok]
    return np.column_stack([rays * z[ok, None], z[ok]])


def view_mask(depth_mm: np.ndarray, intr: CameraIntrinsics, margin_px: float = 2.0,
              hidden_m: float = 0.1) -> Callable[[np.ndarray], np.ndarray]:
    """``points (N, 3) camera frame -> (N,) bool``: in front of the camera, inside the image (``margin_px`` off its
    border) and not behind what the depth shows there (a reading more than ``hidden_m`` nearer: something stands
    in front). A point without a reading is kept (it may be the object itself, unread)."""
    depth = np.asarray(depth_mm).astype(np.float64) * 0.001
    h, w = depth.shape

    def mask(points: np.ndarray) -> np.ndarray:
        uv = project_points(np.asarray(points, float).reshape(-1, 3), intr)
        ok = np.isfinite(uv).all(axis=1)
        ok[ok] = ((uv[ok, 0] >= margin_px) & (uv[ok, 0] <= w - 1 - margin_px) & (uv[ok, 1] >= margin_px)
                  & (uv[ok, 1] <= h - 1 - margin_px))
        u, v = np.round(uv[ok]).astype(int).T
        seen = depth[v, u]
        ok[ok] = ~((seen > 0) & (seen < points[ok, 2] - hidden_m))
        return ok
    return mask


def refine_known_for_view(refiner: ObjectRefiner | None, obj: _Obj, frame: RGBDFrame, T_world_camera: np.ndarray,
                          settings: RefineSettings | None = None) -> tuple[ObjectRefiner, _Obj, ViewRefinement]:
    """As :func:`refine_for_view` for an object known from an earlier session (the object map): its
    model is its box (:meth:`ObjectRefiner.set_box_model`), so every view is refined, the first too; only
    the part of the box the view can show counts (:func:`view_mask`: in the image, not behind another
    object), so a box partly out of the image or behind a table is aligned on what is seen of it."""


    if refiner is None:
        refiner = ObjectRefiner(obj.dimensions_m, obj.T_world_object, settings)
        refiner.set_box_model()
    s = refiner.settings
    points = box_cloud(np.asarray(frame.depth_mm), frame.intrinsics, T_world_camera, refiner.T_world_object,
                       obj.dimensions_m, s.neighbourhood_m)
    if points is None:
        rec = ViewRefinement("slam", "the box is not in front of the camera", refiner.T_world_object.copy(),
                             refiner.T_world_object.copy())
        return refiner, obj, rec
    rec = refiner.refine(points, T_world_camera, in_view=view_mask(frame.depth_mm, frame.intrinsics))
    if rec.used != "refined":
        return refiner, obj, rec
    return refiner, dataclasses.replace(obj, cuboid_world=Cuboid(obj.dimensions_m, rec.T_world_object, obj.method)), rec


class RefinedObject(Protocol):
    """What :func:`refine_for_view` needs of a labeled object: a dataclass with a ``cuboid_world``
    field and these (service.dataset's ``LabeledObject``; the geometry does not import the dataset)."""

    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    @property
    def T_world_object(self) -> np.ndarray: ...

    @property
    def dimensions_m(self) -> np.ndarray: ...

    @property
    def method(self) -> str: ...


_Obj = TypeVar("_Obj", bound=RefinedObject)


def refine_for_view(refiner: ObjectRefiner | None, obj: _Obj, frame: RGBDFrame, T_world_camera: np.ndarray,
                    settings: RefineSettings | None = None,
                    cloud_stride: int = 2) -> tuple[ObjectRefiner, _Obj, ViewRefinement]:
    """One saved view of the scan: returns ``(refiner, obj_for_this_view, record)``.

    The first call (``refiner`` None, the labeling spot) keeps the reference points and labels
    with ``obj`` unchanged; later calls return a copy of ``obj`` (a ``LabeledObject``) whose
    ``cuboid_world`` holds the pose used in this view.
    """


    T_wo = obj.T_world_object if refiner is None else refiner.T_world_object
    s = settings or (refiner.settings if refiner is not None else RefineSettings())
    points = box_cloud(np.asarray(frame.depth_mm), frame.intrinsics, T_world_camera, T_wo, obj.dimensions_m,
                       s.neighbourhood_m)
    if points is None:   # the box is not in front of the camera: the whole view, thinned
        points, _ = rgbd_to_cloud(np.asarray(frame.color_rgb), np.asarray(frame.depth_mm), frame.intrinsics,
                                  stride=cloud_stride)
    if refiner is None:
        refiner = ObjectRefiner(obj.dimensions_m, obj.T_world_object, settings)
        return refiner, obj, refiner.set_reference(points, T_world_camera)
    rec = refiner.refine(points, T_world_camera)
    if rec.used != "refined":
        return refiner, obj, rec
    cub = Cuboid(obj.dimensions_m, rec.T_world_object, obj.method)
    return refiner, dataclasses.replace(obj, cuboid_world=cub), rec
