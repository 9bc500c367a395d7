"""Accuracy metrics: exact 3D IoU of convex boxes, matched corner errors, 2D IoU."""
import numpy as np
import pytest

from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.evaluation import corner_errors, dimension_errors, iou_2d, iou_3d
from labelbot.wire.spatial import make_T, rot_x, rot_z


def _box(center, dims, yaw=0.0, roll=0.0):
    return box_corners(make_T(rot_z(yaw) @ rot_x(roll), np.asarray(center, float)), dims)


def test_iou_of_shifted_unit_cubes_is_exact():
    assert iou_3d(_box([0, 0, 0], [1, 1, 1]), _box([0.5, 0, 0], [1, 1, 1])) == pytest.approx(1 / 3)
    assert iou_3d(_box([0, 0, 0], [1, 1, 1]), _box([0, 0, 0], [1, 1, 1])) == pytest.approx(1.0)
    assert iou_3d(_box([0, 0, 0], [1, 1, 1]), _box([3, 0, 0], [1, 1, 1])) == 0.0


def test_iou_of_rotated_boxes_matches_monte_carlo():
    rng = np.random.default_rng(3)
    a_T = make_T(rot_z(0.4) @ rot_x(0.2), np.array([0.1, -0.05, 0.02]))
    a = box_corners(a_T, [0.6, 0.4, 0.3])
    b = _box([0, 0, 0], [0.5, 0.5, 0.35], yaw=-0.3)
    # brute force: points sampled in a bounding volume, inside-tests by the boxes' own frames
    pts = rng.uniform(-0.6, 0.6, size=(400_000, 3))

    def inside(T, dims, p):
        local = (p - T[:3, 3]) @ T[:3, :3]
        return np.all(np.abs(local) <= np.asarray(dims) / 2, axis=1)

    in_a = inside(a_T, [0.6, 0.4, 0.3], pts)
    in_b = inside(make_T(rot_z(-0.3), np.zeros(3)), [0.5, 0.5, 0.35], pts)
    mc = (in_a & in_b).sum() / (in_a | in_b).sum()
    assert iou_3d(a, b) == pytest.approx(mc, abs=0.01)


def test_corner_errors_match_corners_in_any_order():
    a = _box([1, 2, 0.5], [0.4, 0.3, 0.2], yaw=0.7)
    shuffled = a[[3, 0, 6, 1, 7, 2, 4, 5]] + 0.01
    errs = corner_errors(shuffled, a)
    assert np.allclose(errs, np.sqrt(3) * 0.01)


def test_dimension_errors_pair_length_and_width_either_way():
    assert np.allclose(dimension_errors([0.30, 0.52, 0.2], [0.5, 0.3, 0.21]), [0.0, 0.02, -0.01])


def test_iou_2d():
    assert iou_2d([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)
    assert iou_2d(None, [0, 0, 1, 1]) == 0.0
