"""Label accuracy against ground truth: pure functions on corner arrays and 2D boxes.

All 3D inputs are ``(8, 3)`` corner arrays in one common frame (metres), in any corner order:
the functions match corners themselves, so a box found with its length and width swapped, or
turned by 180°, is compared fairly. The boxes need only be convex (the paper's non-orthonormal
boxes are parallelepipeds, which are).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment, linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError


def _halfspaces(corners: np.ndarray) -> np.ndarray:
    hull = ConvexHull(corners)
    return hull.equations  # rows [n, d] with n·x + d <= 0 inside


def convex_volume(corners: np.ndarray) -> float:
    try:
        return float(ConvexHull(np.asarray(corners, float)).volume)
    except QhullError:
        return 0.0


def intersection_volume(corners_a: np.ndarray, corners_b: np.ndarray) -> float:
    """Exact volume of the intersection of two convex polyhedra given by their corners."""
    try:
        hs = np.vstack([_halfspaces(np.asarray(corners_a, float)), _halfspaces(np.asarray(corners_b, float))])
    except QhullError:
        return 0.0
    # Chebyshev centre: the point deepest inside both (maximise r with n·x + r|n| <= -d).
    norms = np.linalg.norm(hs[:, :3], axis=1)
    c = np.zeros(4)
    c[3] = -1.0
    A = np.hstack([hs[:, :3], norms[:, None]])
    res = linprog(c, A_ub=A, b_ub=-hs[:, 3], bounds=[(None, None)] * 3 + [(0, None)], method="highs")
    if not res.success or res.x[3] <= 1e-9:
        return 0.0
    try:
        inter = HalfspaceIntersection(hs, res.x[:3])
        return float(ConvexHull(inter.intersections).volume)
    except QhullError:
        return 0.0


def iou_3d(corners_a: np.ndarray, corners_b: np.ndarray) -> float:
    inter = intersection_volume(corners_a, corners_b)
    union = convex_volume(corners_a) + convex_volume(corners_b) - inter
    return 0.0 if union <= 0 else inter / union


def iou_2d(box_a: Sequence[float] | np.ndarray | None, box_b: Sequence[float] | np.ndarray | None) -> float:
    """IoU of two ``[x_min, y_min, x_max, y_max]`` boxes; 0 when either is missing."""
    if box_a is None or box_b is None:
        return 0.0
    ax0, ay0, ax1, ay1 = map(float, box_a)
    bx0, by0, bx1, by1 = map(float, box_b)
    iw = max(0.0, min(ax1, bx1) - max(ax0, bx0))
    ih = max(0.0, min(ay1, by1) - max(ay0, by0))
    inter = iw * ih
    union = (ax1 - ax0) * (ay1 - ay0) + (bx1 - bx0) * (by1 - by0) - inter
    return 0.0 if union <= 0 else inter / union


def corner_errors(corners_est: np.ndarray, corners_true: np.ndarray) -> np.ndarray:
    """Distance of each estimated corner to its matched true corner (optimal one-to-one matching)."""
    est = np.asarray(corners_est, float)
    true = np.asarray(corners_true, float)
    cost = np.linalg.norm(est[:, None, :] - true[None, :, :], axis=2)
    rows, cols = linear_sum_assignment(cost)
    return cost[rows, cols]


def dimension_errors(dims_est: npt.ArrayLike, dims_true: npt.ArrayLike) -> np.ndarray:
    """Signed errors (estimated − true) of length, width, height, pairing length/width either way.

    A box may be found with length and width swapped (which edge faced the camera is a choice of
    the person); the pairing with the smaller total error is used.
    """
    e = np.asarray(dims_est, float)
    t = np.asarray(dims_true, float)
    straight = e - t
    swapped = e - t[[1, 0, 2]]
    return straight if np.abs(straight).sum() <= np.abs(swapped).sum() else swapped
