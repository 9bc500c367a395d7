"""Refinement of the box against the object's own points, on ray-cast RGB-D views (tests/scene_util)."""
from __future__ import annotations

import numpy as np
import pytest
from scene_util import box_on_floor, camera_pose, intrinsics, render

from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.refine import ObjectRefiner
from labelbot.wire.spatial import apply_T, invert_T, make_T, rot_z

INTR = intrinsics(320, 240, 260.0)


def _cloud(objects, T_world_camera):
    frame = render(objects, T_world_camera, INTR)
    points, _ = rgbd_to_cloud(frame.color_rgb, frame.depth_mm, INTR)
    return points


def _view_from(angle_rad: float, dist_m: float = 1.4) -> np.ndarray:
    x, y = 1.0 - dist_m * np.cos(angle_rad), 0.5 - dist_m * np.sin(angle_rad)
    return camera_pose(x, y, 1.0, angle_rad, 0.5)


def _slam_error(T_world_camera: np.ndarray, dx_m: float, dy_m: float, dyaw_deg: float) -> np.ndarray:
    """The pose SLAM reports: the true one with a planar error (yaw about the camera, shift)."""
    c = T_world_camera[:3, 3]
    R = rot_z(np.radians(dyaw_deg))
    delta = make_T(R, c - R @ c + np.array([dx_m, dy_m, 0.0]))
    return delta @ T_world_camera


def test_recovers_a_planar_pose_error_to_under_a_centimetre():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    T_wc0 = _view_from(0.0)
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object)
    ref = refiner.set_reference(_cloud([box], T_wc0), T_wc0)
    assert ref.used == "reference" and ref.model_points > 200
    # the model holds the object's faces, not the floor
    assert refiner.model_object_m[:, 2].min() > -box.dimensions_m[2] / 2 + 0.01

    T_wc1_true = _view_from(np.radians(35.0))
    T_wc1_slam = _slam_error(T_wc1_true, 0.04, 0.03, 2.0)   # 5 cm, 2 deg
    rec = refiner.refine(_cloud([box], T_wc1_true), T_wc1_slam)
    corners_true_cam = apply_T(invert_T(T_wc1_true) @ box.T_world_object, box_corners(np.eye(4), box.dimensions_m))
    corners_slam_cam = apply_T(invert_T(T_wc1_slam) @ rec.T_world_object_slam, box_corners(np.eye(4), box.dimensions_m))
    corners_ref_cam = apply_T(invert_T(T_wc1_slam) @ rec.T_world_object, box_corners(np.eye(4), box.dimensions_m))
    err_slam = np.linalg.norm(corners_slam_cam - corners_true_cam, axis=1).mean()
    err_ref = np.linalg.norm(corners_ref_cam - corners_true_cam, axis=1).mean()
    assert rec.used == "refined", rec.reason
    assert err_slam > 0.04, err_slam
    assert err_ref < 0.01, (err_ref, rec)
    assert 0.03 < rec.correction_m < 0.2 and 1.0 < rec.correction_deg < 3.0


def test_empty_neighbourhood_is_refused_and_keeps_the_slam_pose():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, 0.0)
    T_wc0 = _view_from(0.0)
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object)
    refiner.set_reference(_cloud([box], T_wc0), T_wc0)
    # the object is gone: only the floor around the predicted box (and the floor is cut away)
    T_wc1 = _slam_error(_view_from(np.radians(30.0)), 0.03, 0.03, 1.0)
    rec = refiner.refine(_cloud([], T_wc1), T_wc1)
    assert rec.used == "slam"
    assert "too few points" in rec.reason
    np.testing.assert_array_equal(rec.T_world_object, box.T_world_object)


def test_an_object_elsewhere_is_not_a_plausible_correction():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, 0.0)
    T_wc0 = _view_from(0.0)
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object)
    refiner.set_reference(_cloud([box], T_wc0), T_wc0)
    # a flat featureless slab where the box was predicted: nothing to lock onto but a plane
    slab = box_on_floor("slab", [1.2, 1.2, 0.05], 1.0, 0.5, 0.0)
    T_wc1 = _view_from(np.radians(30.0))
    rec = refiner.refine(_cloud([slab], T_wc1), T_wc1)
    assert rec.used == "slam", rec
    assert rec.reason
    np.testing.assert_array_equal(rec.T_world_object, box.T_world_object)


def _surface(kind: str, n: int = 3000, seed: int = 0):
    """Points and outward normals on a box (0.4 x 0.3 x 0.28 m) or a cylinder (r 0.13 m) side, centred at 0."""
    rng = np.random.default_rng(seed)
    if kind == "cylinder":
        a, z = rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.3, 0.3, n)
        n_ = np.column_stack([np.cos(a), np.sin(a), np.zeros(n)])
        return n_ * 0.13 + np.column_stack([np.zeros(n), np.zeros(n), z]), n_
    half = np.array([0.2, 0.15, 0.14])
    pts, nor = [], []
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            p = rng.uniform(-1, 1, (n // 4, 3)) * half
            p[:, axis] = sign * half[axis]
            nn = np.zeros((n // 4, 3))
            nn[:, axis] = sign
            pts.append(p)
            nor.append(nn)
    return np.vstack(pts), np.vstack(nor)


def test_planar_icp_recovers_a_yaw_and_shift_of_a_box():
    from labelbot.service.geometry.refine import RefineSettings, planar_icp
    target, normals = _surface("box")
    truth = make_T(rot_z(np.radians(2.5)), [0.03, -0.02, 0.0])
    model = apply_T(invert_T(truth), _surface("box", seed=1)[0])   # the model where SLAM puts it
    x, T = planar_icp(model, target, normals, np.zeros(3), (0.06, 0.03, 0.015), RefineSettings())
    assert np.degrees(x[0]) == pytest.approx(2.5, abs=0.2)
    np.testing.assert_allclose(T[:3, 3], truth[:3, 3], atol=0.003)


def test_planar_icp_leaves_what_the_points_cannot_fix_at_the_slam_pose():
    # a cylinder turned about its axis looks the same: the prior keeps the yaw, the shift is found
    from labelbot.service.geometry.refine import RefineSettings, planar_icp
    target, normals = _surface("cylinder")
    model = _surface("cylinder", seed=1)[0] - [0.04, 0.0, 0.0]
    x, T = planar_icp(model, target, normals, np.zeros(3), (0.06, 0.03, 0.015), RefineSettings())
    assert abs(np.degrees(x[0])) < 1.0   # spurious torque of sampled points only (SLAM yaw: ~1 deg)
    np.testing.assert_allclose(x[1:], [0.04, 0.0], atol=0.003)


def test_a_known_object_is_refined_against_its_box_in_the_first_view_of_a_session():
    """An object from the object map: no reference view in this session, its box is the model."""
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object)
    refiner.set_box_model()
    assert refiner.model_object_m[:, 2].min() > -box.dimensions_m[2] / 2 + 0.01   # no bottom
    T_wc_true = _view_from(np.radians(35.0))
    T_wc_slam = _slam_error(T_wc_true, 0.04, 0.03, 2.0)
    rec = refiner.refine(_cloud([box], T_wc_true), T_wc_slam)
    corners = lambda T_wc, T_wo: apply_T(invert_T(T_wc) @ T_wo, box_corners(np.eye(4), box.dimensions_m))  # noqa: E731
    err = np.linalg.norm(corners(T_wc_slam, rec.T_world_object) - corners(T_wc_true, box.T_world_object), axis=1)
    assert rec.used == "refined", rec.reason
    assert err.mean() < 0.01, (err.mean(), rec)


def test_a_known_box_behind_a_table_is_judged_on_what_the_view_shows():
    """room_objects' cabinet case (docs/accuracy.md): a known 80 cm cabinet seen at its corner over a 70 cm table.
    Its box model has every side, and most of what faces the camera is behind the table: judged on the whole
    model the fit is 0.39 < 0.4, refused, and the SLAM error (8 cm) stays in the label; judged on the part the
    view can show (view_mask) it is refined to the millimetre. The alignment itself is the same either way."""
    from labelbot.service.geometry.refine import box_cloud, view_mask
    cab = box_on_floor("cabinet", [0.42, 0.60, 0.80], 1.0, 0.5, np.radians(30.0))
    table = box_on_floor("table", [0.3, 1.2, 0.70], 0.25, 0.5, 0.0)
    T_true = camera_pose(-0.6, 0.5, 1.0, 0.0, 0.35)
    T_slam = _slam_error(T_true, 0.04, 0.03, 1.5)
    frame = render([cab, table], T_true, INTR)
    corners = lambda T_wc, T_wo: apply_T(invert_T(T_wc) @ T_wo, box_corners(np.eye(4), cab.dimensions_m))  # noqa: E731
    errors = {}
    for masked in (False, True):
        refiner = ObjectRefiner(cab.dimensions_m, cab.T_world_object)
        refiner.set_box_model()
        points = box_cloud(frame.depth_mm, INTR, T_slam, cab.T_world_object, cab.dimensions_m, 0.12)
        rec = refiner.refine(points, T_slam, in_view=view_mask(frame.depth_mm, INTR) if masked else None)
        errors[masked] = (rec.used, rec.fitness,
                          np.linalg.norm(corners(T_slam, rec.T_world_object) - corners(T_true, cab.T_world_object),
                                         axis=1).mean())
    assert errors[False][0] == "slam" and errors[False][1] < 0.4 and errors[False][2] > 0.05
    assert errors[True][0] == "refined" and errors[True][1] > 0.7 and errors[True][2] < 0.01


def test_a_known_box_cut_by_the_image_border_is_not_slid_along_the_cut():
    """Half of a known box out of the image: the part in view fits well, but it is one face and leaves the box
    free along it; the view is not refined on the strength of the shown part (the SLAM pose is kept)."""
    from labelbot.service.geometry.refine import box_cloud, view_mask
    cab = box_on_floor("cabinet", [0.42, 0.60, 0.80], 1.0, 0.5, 0.0)
    table = box_on_floor("table", [0.3, 1.0, 0.45], 0.45, 0.5, 0.0)
    T_true = camera_pose(-0.3, 0.5, 1.0, np.radians(33.0), 0.45)
    T_slam = _slam_error(T_true, 0.04, 0.03, 1.5)
    frame = render([cab, table], T_true, INTR)
    refiner = ObjectRefiner(cab.dimensions_m, cab.T_world_object)
    refiner.set_box_model()
    points = box_cloud(frame.depth_mm, INTR, T_slam, cab.T_world_object, cab.dimensions_m, 0.12)
    rec = refiner.refine(points, T_slam, in_view=view_mask(frame.depth_mm, INTR))
    assert rec.used == "slam" and "only the part of the box in view fits" in rec.reason
