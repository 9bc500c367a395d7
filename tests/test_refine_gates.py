"""The refinement's plausibility rules (service/geometry/refine.py) on synthetic clouds: the shift's
information from the matched normals, the fit along the weakest direction (a slide the points do
not fix, an alignment that stopped short of its optimum), a view that fixes no horizontal direction,
and the Mahalanobis gate under the prior."""
from __future__ import annotations

import dataclasses

import numpy as np
from scene_util import box_on_floor, camera_pose, intrinsics, render

from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.refine import (
    ObjectRefiner,
    RefineSettings,
    ViewRefinement,
    information_along,
    planar_information,
    slide_profile,
)
from labelbot.wire.spatial import make_T, rot_z

INTR = intrinsics(320, 240, 260.0)
RNG = np.random.default_rng(3)


def _plane(normal_axis: int, offset: float, n: int = 1500, half: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    p = RNG.uniform(-half, half, (n, 3))
    p[:, normal_axis] = offset
    nn = np.zeros((n, 3))
    nn[:, normal_axis] = np.sign(offset) or 1.0
    return p, nn


def _box_faces(half=(0.2, 0.15, 0.14), n: int = 800) -> tuple[np.ndarray, np.ndarray]:
    pts, nor = [], []
    for axis in (0, 1):
        for sign in (-1.0, 1.0):
            p = RNG.uniform(-1, 1, (n, 3)) * np.asarray(half)
            p[:, axis] = sign * half[axis]
            nn = np.zeros((n, 3))
            nn[:, axis] = sign
            pts.append(p)
            nor.append(nn)
    return np.vstack(pts), np.vstack(nor)


def test_one_face_informs_only_its_normal_two_faces_both_directions():
    p, n = _plane(0, 0.2)                   # a face whose normal is x: it fixes x, not y
    info, matched = planar_information(p, p, n, np.zeros(3), np.zeros(3), 0.015)
    assert matched == len(p)
    lam, vec = np.linalg.eigh(info)
    assert lam[0] < 1e-6 * lam[1] and abs(vec[1, 0]) > 0.99        # the weak direction is y
    assert information_along(info, [1, 0]) > 0.5 * len(p)
    assert information_along(info, [0, 1]) < 1.0
    q, m = _box_faces()
    lam2 = np.linalg.eigvalsh(planar_information(q, q, m, np.zeros(3), np.zeros(3), 0.015)[0])
    assert lam2[0] > 100                     # four sides fix both directions
    # no record (a reference view, or one written before the matrix was kept): taken as fixed
    assert information_along(None, [1, 0]) == np.inf
    rec = ViewRefinement("refined", "", np.eye(4), np.eye(4), information_xy=info.tolist())
    assert rec.constrained_along([1, 0], 50.0) and not rec.constrained_along([0, 1], 50.0)


def test_the_slide_profile_peaks_where_the_model_meets_the_target():
    q, _ = _box_faces()
    target = q + np.array([0.06, 0.0, 0.0])
    offs = np.array([-0.09, -0.06, -0.03, 0.0, 0.03, 0.06, 0.09])
    prof = slide_profile(q, target, np.zeros(3), [1.0, 0.0], 0.015, offs)
    assert offs[int(np.argmax(prof))] == 0.06
    assert prof[offs == 0.06][0] > 0.95 and prof[offs == 0.0][0] < 0.6


def _cloud(objects, T_world_camera):
    frame = render(objects, T_world_camera, INTR)
    return rgbd_to_cloud(frame.color_rgb, frame.depth_mm, INTR)[0]


def test_a_long_table_seen_along_its_side_is_flat_along_its_length_and_does_not_grow_the_model():
    # a 1.4 m long, low box: from its long side the camera sees that side and the top, not the ends
    table = box_on_floor("table", [1.4, 0.5, 0.4], 1.5, 1.0, 0.0)
    T_ref = camera_pose(1.5, -0.2, 1.1, np.radians(90.0), 0.5)
    refiner = ObjectRefiner(table.dimensions_m, table.T_world_object)
    assert refiner.set_reference(_cloud([table], T_ref), T_ref).used == "reference"
    before = len(refiner.model_object_m)
    T_true = camera_pose(1.6, -0.15, 1.1, np.radians(88.0), 0.5)
    shift = make_T(np.eye(3), [0.03, 0.02, 0.0])           # SLAM 3.6 cm off
    rec = refiner.refine(_cloud([table], T_true), shift @ T_true)
    assert rec.used == "refined", rec.reason
    assert len(rec.flat_xy) == 1 and abs(rec.flat_xy[0][0]) > 0.95, rec.to_json()   # along x: the length
    assert "flat along" in rec.reason
    assert len(refiner.model_object_m) == before             # its points did not grow the model
    # the side fixes y: the box moves with the SLAM error along y (its points came with the SLAM pose)
    dy = rec.T_world_object[1, 3] - rec.T_world_object_slam[1, 3]
    assert abs(dy - 0.02) < 0.005, dy
    assert rec.information_xy is not None and rec.mahalanobis is not None
    j = rec.to_json()
    assert j["flat_xy"] and j["weak_xy"] == [] and len(j["information_xy"]) == 2


def test_a_view_of_the_top_alone_fixes_no_horizontal_direction_and_keeps_slam():
    box = box_on_floor("crate", [0.5, 0.4, 0.3], 1.0, 0.5, 0.0)
    T_ref = camera_pose(-0.4, 0.5, 1.0, 0.0, 0.4)
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object)
    refiner.set_reference(_cloud([box], T_ref), T_ref)
    # later the camera is right above the box looking down: only its top is seen
    T_top = make_T(rot_z(0.0) @ np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]), [1.0, 0.5, 1.6])
    rec = refiner.refine(_cloud([box], T_top), T_top)
    assert rec.used == "slam", rec.reason
    assert "fix no horizontal direction" in rec.reason


def test_an_alignment_short_of_its_optimum_is_restarted_then_refused():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, 0.0)
    T_ref = camera_pose(-0.4, 0.5, 1.0, 0.0, 0.4)
    T_wc = camera_pose(-0.3, 0.9, 1.0, np.radians(-15.0), 0.4)
    # one solver step per start: it stops short of a 9 cm error, restarts where the fit is better,
    # stops short again, and the view keeps its SLAM pose
    short = dataclasses.replace(RefineSettings(), max_correspondence_m=(0.06,), iterations=1)
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object, short)
    refiner.set_reference(_cloud([box], T_ref), T_ref)
    model = len(refiner.model_object_m)
    slam = make_T(np.eye(3), [0.09, 0.0, 0.0]) @ T_wc
    rec = refiner.refine(_cloud([box], T_wc), slam)
    assert rec.used == "slam", rec.reason
    assert "restarted" in rec.reason and "fits better" in rec.reason and "optimum" in rec.reason
    np.testing.assert_array_equal(rec.T_world_object, rec.T_world_object_slam)
    assert len(refiner.model_object_m) == model
    # the full solver gets there and accepts it
    full = ObjectRefiner(box.dimensions_m, box.T_world_object)
    full.set_reference(_cloud([box], T_ref), T_ref)
    rec2 = full.refine(_cloud([box], T_wc), slam)
    assert rec2.used == "refined" and "optimum" not in rec2.reason, rec2.reason
    assert abs(rec2.correction_m - 0.09) < 0.01


def test_a_correction_far_outside_the_prior_is_refused():
    box = box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    T_ref = camera_pose(-0.4, 0.5, 1.0, 0.0, 0.4)
    T_wc = camera_pose(-0.3, 0.8, 1.0, np.radians(-10.0), 0.4)
    tight = dataclasses.replace(RefineSettings(), max_mahalanobis=0.5)   # 5 cm at the 10 cm prior
    refiner = ObjectRefiner(box.dimensions_m, box.T_world_object, tight)
    refiner.set_reference(_cloud([box], T_ref), T_ref)
    slam = make_T(np.eye(3), [0.06, -0.05, 0.0]) @ T_wc     # a 7.8 cm error: 0.78 sigma
    rec = refiner.refine(_cloud([box], T_wc), slam)
    assert rec.used == "slam" and "under the SLAM prior" in rec.reason, rec.reason
    ok = ObjectRefiner(box.dimensions_m, box.T_world_object)
    ok.set_reference(_cloud([box], T_ref), T_ref)
    rec2 = ok.refine(_cloud([box], T_wc), slam)
    assert rec2.used == "refined" and 0.5 < rec2.mahalanobis < 3.5, rec2.reason
