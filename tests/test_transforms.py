"""Rigid transforms, quaternions, box re-placement and the paper's planar pose difference (eq. 8-9)."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.service.geometry.transforms import paper_planar_delta, paper_pose_difference, replace_box
from labelbot.wire.spatial import (
    T_from_xyz_quat,
    apply_T,
    invert_T,
    is_rotation,
    make_T,
    nearest_rotation,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle_deg,
    xyz_quat_from_T,
)

RNG = np.random.default_rng(7)


def random_rotation(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return T_from_xyz_quat(np.zeros(3), q)[:3, :3]


def random_T(rng) -> np.ndarray:
    return make_T(random_rotation(rng), rng.uniform(-3, 3, 3))


def test_rotations_follow_right_hand_rule():
    # +90 deg about z maps x to y; about x maps y to z; about y maps z to x.
    np.testing.assert_allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_invert_and_apply_round_trip():
    for _ in range(20):
        T = random_T(RNG)
        p = RNG.normal(size=(50, 3))
        np.testing.assert_allclose(apply_T(invert_T(T), apply_T(T, p)), p, atol=1e-12)
        np.testing.assert_allclose(invert_T(T) @ T, np.eye(4), atol=1e-12)


def test_invert_non_orthonormal_uses_general_inverse():
    T = make_T(np.diag([2.0, 0.5, 1.0]) @ rot_z(0.3), [1, 2, 3])
    np.testing.assert_allclose(invert_T(T) @ T, np.eye(4), atol=1e-12)


def test_apply_single_point_and_bad_shape():
    T = make_T(rot_z(np.pi / 2), [1, 0, 0])
    np.testing.assert_allclose(apply_T(T, [1, 0, 0]), [1, 1, 0], atol=1e-15)
    with pytest.raises(ValueError, match="4x4"):
        apply_T(np.eye(3), [1, 0, 0])


def test_is_rotation_and_nearest_rotation():
    R = random_rotation(RNG)
    assert is_rotation(R)
    assert not is_rotation(-R)              # det -1
    assert not is_rotation(1.01 * R)
    noisy = R + RNG.normal(scale=0.01, size=(3, 3))
    Rn = nearest_rotation(noisy)
    assert is_rotation(Rn, tol=1e-12)
    assert rotation_angle_deg(R, Rn) < 2.0
    # A reflection is projected to a proper rotation, not kept.
    assert is_rotation(nearest_rotation(np.diag([1.0, 1.0, -1.0])), tol=1e-12)


def test_quaternion_round_trip_and_known_value():
    T = T_from_xyz_quat([1, 2, 3], [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(T[:3, :3], rot_z(np.pi / 2), atol=1e-15)
    for _ in range(50):
        T = random_T(RNG)
        xyz, q = xyz_quat_from_T(T)
        assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(T_from_xyz_quat(xyz, q), T, atol=1e-12)
    # Near 180 degrees (trace close to -1) the stable branch is used.
    xyz, q = xyz_quat_from_T(make_T(rot_x(np.pi - 1e-9), np.zeros(3)))
    np.testing.assert_allclose(np.abs(q), [1, 0, 0, 0], atol=1e-8)


def test_rotation_angle_deg():
    assert rotation_angle_deg(np.eye(3), rot_y(np.radians(30))) == pytest.approx(30.0, abs=1e-12)
    assert rotation_angle_deg(rot_z(0.2), rot_z(0.2)) == pytest.approx(0.0, abs=1e-6)
    assert rotation_angle_deg(np.eye(3), rot_x(np.pi)) == pytest.approx(180.0, abs=1e-9)


def test_replace_box_keeps_world_pose_of_object():
    for _ in range(20):
        T_w_clabel, T_w_cnow, T_clabel_obj = random_T(RNG), random_T(RNG), random_T(RNG)
        T_cnow_obj = replace_box(T_w_clabel, T_w_cnow, T_clabel_obj)
        np.testing.assert_allclose(T_w_cnow @ T_cnow_obj, T_w_clabel @ T_clabel_obj, atol=1e-12)


def test_replace_box_known_case():
    # Camera drives 1 m straight ahead (camera z) and the box 3 m in front comes 1 m closer.
    T_w_c0 = np.eye(4)
    T_w_c1 = make_T(np.eye(3), [0, 0, 1.0])
    T_c0_obj = make_T(np.eye(3), [0, 0, 3.0])
    np.testing.assert_allclose(replace_box(T_w_c0, T_w_c1, T_c0_obj)[:3, 3], [0, 0, 2.0])


def test_paper_pose_difference_is_eq8():
    a = 0.3
    expected = np.array([[np.cos(a), 0, np.sin(a), 0], [0, 1, 0, 0], [-np.sin(a), 0, np.cos(a), 0], [0, 0, 0, 1]]) \
        @ np.array([[1, 0, 0, 0.5], [0, 1, 0, 0], [0, 0, 1, -0.2], [0, 0, 0, 1.0]])
    np.testing.assert_allclose(paper_pose_difference(0.5, -0.2, a), expected, atol=1e-15)


# Camera optical frame of an untilted camera on the robot: camera z = base x, camera x = -base y, camera y = -z.
R_BASE_CAMERA = np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]).astype(float)


def camera_pose(x_m, y_m, yaw_rad, height_m=0.4, tilt_rad=0.0) -> np.ndarray:
    """T_world_camera for a robot at (x, y, yaw) with its camera mounted at height_m, pitched down by tilt."""
    T_w_base = make_T(rot_z(yaw_rad), [x_m, y_m, 0.0])
    T_base_cam = make_T(R_BASE_CAMERA @ rot_x(-tilt_rad), [0.1, 0.0, height_m])
    return T_w_base @ T_base_cam


def test_paper_and_full_se3_agree_on_planar_motion():
    for _ in range(200):
        T_label = camera_pose(*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi))
        T_now = camera_pose(*RNG.uniform(-5, 5, 2), RNG.uniform(-np.pi, np.pi))
        T_clabel_obj = make_T(rot_y(RNG.uniform(-np.pi, np.pi)) @ R_BASE_CAMERA.T, RNG.uniform(-2, 2, 3))
        full = replace_box(T_label, T_now, T_clabel_obj)
        dx, dz, da = paper_planar_delta(T_label, T_now)
        paper = paper_pose_difference(dx, dz, da) @ T_clabel_obj      # eq. 9 on the box pose
        np.testing.assert_allclose(paper, full, atol=1e-9)


def test_paper_planar_delta_signs():
    # Robot turns left by 30 degrees in place: Δangle = +30 deg.
    dx, dz, da = paper_planar_delta(camera_pose(0, 0, 0, ), camera_pose(0, 0, np.radians(30)))
    assert np.degrees(da) == pytest.approx(30.0)
    # Robot drives 1 m forward: Δd_Z = -1 (minus the displacement in the labeling camera frame).
    dx, dz, da = paper_planar_delta(camera_pose(0, 0, 0), camera_pose(1.0, 0, 0))
    assert (dx, dz, da) == pytest.approx((0.0, -1.0, 0.0), abs=1e-12)


def box_corner_error_m(T_a: np.ndarray, T_b: np.ndarray) -> float:
    corners = np.array([[sx, sy, sz] for sx in (-.2, .2) for sy in (-.15, .15) for sz in (-.1, .1)])
    return float(np.max(np.linalg.norm(apply_T(T_a, corners) - apply_T(T_b, corners), axis=1)))


def test_paper_model_breaks_with_camera_tilt():
    # Same planar robot motion, camera pitched down 20 degrees: camera y no longer parallel to gravity.
    T_label = camera_pose(0, 0, 0, tilt_rad=np.radians(20))
    T_now = camera_pose(1.0, 1.0, np.radians(60), tilt_rad=np.radians(20))
    T_clabel_obj = make_T(np.eye(3), [0, 0.3, 2.0])
    full = replace_box(T_label, T_now, T_clabel_obj)
    paper = paper_pose_difference(*paper_planar_delta(T_label, T_now)) @ T_clabel_obj
    assert box_corner_error_m(paper, full) > 0.1


def test_paper_model_breaks_with_vertical_motion():
    T_label = camera_pose(0, 0, 0, height_m=0.4)
    T_now = camera_pose(0.5, 0, 0.2, height_m=0.7)      # the camera rose by 0.3 m (e.g. a ramp, a lift)
    T_clabel_obj = make_T(np.eye(3), [0, 0.3, 2.0])
    full = replace_box(T_label, T_now, T_clabel_obj)
    paper = paper_pose_difference(*paper_planar_delta(T_label, T_now)) @ T_clabel_obj
    assert box_corner_error_m(paper, full) == pytest.approx(0.3, abs=1e-9)
