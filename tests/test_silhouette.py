"""Moving a small far box's faces to its colour outlines (service/geometry/silhouette.py), on views
ray-cast by tests/scene_util (a checkered floor, faces in distinct colours)."""
from __future__ import annotations

import numpy as np
from scene_util import box_on_floor, camera_pose, intrinsics, render

from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.evaluation import iou_2d
from labelbot.service.geometry.projection import project_box
from labelbot.service.geometry.silhouette import OutlineView, colour_outline, fit_to_outlines
from labelbot.wire.spatial import invert_T, make_T

INTR = intrinsics(320, 240, 260.0)


def _views(box, angles_deg, dist_m=2.0):
    out = []
    for a in np.radians(angles_deg):
        x, y = 1.0 - dist_m * np.cos(a), 0.5 - dist_m * np.sin(a)
        T_wc = camera_pose(x, y, 0.6, a, 0.15)
        out.append((T_wc, render([box], T_wc, INTR)))
    return out


def _true_2d(box, T_wc):
    return project_box(box_corners(invert_T(T_wc) @ box.T_world_object, box.dimensions_m), INTR).box_2d_px


def test_the_outline_of_a_small_box_is_its_true_2d_box_to_a_pixel():
    box = box_on_floor("tea", [0.06, 0.055, 0.07], 1.0, 0.5, np.radians(25.0))
    for T_wc, frame in _views(box, [0.0, 40.0]):
        # the box given 4 mm too small on every side: its own pixels still seed the outline
        small = box.dimensions_m - 0.008
        T_cb = invert_T(T_wc) @ box.T_world_object @ make_T(np.eye(3), [0, 0, -0.004])
        o = colour_outline(OutlineView(frame.color_rgb, frame.depth_mm, INTR, T_cb), small)
        assert o is not None
        assert np.max(np.abs(np.asarray(o) - np.asarray(_true_2d(box, T_wc)))) <= 1.0, (o, _true_2d(box, T_wc))


def test_faces_move_to_the_outlines_and_the_2d_boxes_tighten():
    box = box_on_floor("tea", [0.06, 0.055, 0.07], 1.0, 0.5, np.radians(25.0))
    # the depth fit: both length faces 5 mm in, the top 4 mm low
    dims = box.dimensions_m - np.array([0.010, 0.0, 0.004])
    T_ob = make_T(np.eye(3), [0.0, 0.0, -0.002])
    views = [OutlineView(f.color_rgb, f.depth_mm, INTR, invert_T(T_wc) @ box.T_world_object @ T_ob)
             for T_wc, f in _views(box, [-40.0, -15.0, 10.0, 35.0])]
    truth = [_true_2d(box, T_wc) for T_wc, _ in _views(box, [-40.0, -15.0, 10.0, 35.0])]
    fit = fit_to_outlines(views, dims)
    assert fit.reason == "" and len(fit.outlines) == 4
    assert fit.iou_after > fit.iou_before + 0.03
    before = [iou_2d(project_box(box_corners(v.T_camera_box, dims), INTR).box_2d_px, t) for v, t in zip(views, truth)]
    after = [iou_2d(project_box(box_corners(v.T_camera_box @ fit.T_box_fitted, fit.dimensions_m), INTR).box_2d_px, t)
             for v, t in zip(views, truth)]
    assert np.mean(after) > np.mean(before) + 0.03 and np.median(after) > 0.9, (before, after)
    assert fit.face_shifts_m[4] > 0.0 and fit.face_shifts_m[0] + fit.face_shifts_m[1] > 0.004


def test_a_large_box_is_left_to_the_depth():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, 0.0)
    views = [OutlineView(f.color_rgb, f.depth_mm, INTR, invert_T(T_wc) @ box.T_world_object)
             for T_wc, f in _views(box, [0.0, 30.0])]
    fit = fit_to_outlines(views, box.dimensions_m)
    assert fit.outlines == {} and "0 view" in fit.reason
    assert np.array_equal(fit.T_box_fitted, np.eye(4)) and np.array_equal(fit.dimensions_m, box.dimensions_m)
