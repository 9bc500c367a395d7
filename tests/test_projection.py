"""Box projection: near-plane clipping, distortion-bounded 2D boxes, truncation, visibility."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.lens import project_points
from labelbot.service.geometry.projection import EDGES, box_2d_in_front, project_box, visibility
from labelbot.wire.spatial import make_T, rot_y
from labelbot.wire.types import CameraIntrinsics

PINHOLE = CameraIntrinsics.from_pinhole(640, 480, 525.0, 525.0, 319.5, 239.5)
KINECT = CameraIntrinsics.from_pinhole(1280, 720, 605.3, 605.1, 639.2, 366.8,
                                       [0.52, -2.61, 0.0007, -0.0003, 1.51, 0.40, -2.44, 1.44])
# Object z up = camera -y, object y = camera z.
R_CAM_OBJ = np.column_stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).astype(float)


def box(centre, dims=(0.4, 0.3, 0.2), yaw=0.0) -> Cuboid:
    return Cuboid(np.array(dims, float), make_T(rot_y(yaw) @ R_CAM_OBJ, centre), "test")


def test_box_in_view_pinhole_matches_corner_bounds():
    c = box([0.1, 0.05, 2.0], yaw=0.4).corners()
    p = project_box(c, PINHOLE)
    px = project_points(c, PINHOLE)
    np.testing.assert_allclose(p.box_2d_px, [*px.min(axis=0), *px.max(axis=0)], atol=1e-9)
    assert p.truncation == 0.0 and p.in_front.all()
    np.testing.assert_allclose(p.corners_px, px)
    assert len(p.edges_px) == 12 * 7


BARREL = CameraIntrinsics.from_pinhole(1280, 720, 605.3, 605.1, 639.2, 366.8, [-0.3, 0.08])


@pytest.mark.parametrize("intr", [KINECT, BARREL], ids=["kinect", "barrel"])
def test_distorted_edges_are_bounded_by_samples(intr):
    # A wide box reaching near the image border where distortion bends its edges.
    c = box([0.0, 0.0, 1.2], dims=(1.6, 0.3, 0.9), yaw=0.2).corners()
    p = project_box(c, intr, samples_per_edge=16)
    t = np.linspace(0, 1, 2001)[:, None]
    dense = np.vstack([project_points(c[i] + t * (c[j] - c[i]), intr) for i, j in EDGES])
    dense_box = [*dense.min(axis=0), *dense.max(axis=0)]
    assert p.truncation == 0.0
    np.testing.assert_allclose(p.box_2d_px, dense_box, atol=0.5)
    if intr is BARREL:
        # The corners alone miss the bulging edges by several pixels.
        corners_only = project_points(c, intr)
        assert np.max(np.abs(np.array(dense_box) - [*corners_only.min(0), *corners_only.max(0)])) > 3.0


def test_near_plane_clipping_never_uses_points_behind():
    # Box from z = -0.5 to z = 1.5 (camera half inside it in depth, but beside it).
    c = box([0.6, 0.0, 0.5], dims=(0.4, 2.0, 0.2)).corners()
    p = project_box(c, PINHOLE, near_m=0.1)
    assert (~p.in_front).sum() == 4 and np.isnan(p.corners_px[~p.in_front]).all()
    assert p.box_2d_px is not None and np.all(np.isfinite(p.box_2d_px))
    # Box touches the near plane at x in [0.4, 0.8] m: u = 319.5 + 525 * 0.4 / 0.1 is far right -> clipped.
    assert p.box_2d_px[2] == pytest.approx(639.5)
    # The left edge is the far end at z = 1.5: u = 319.5 + 525 * 0.4 / 1.5.
    assert p.box_2d_px[0] == pytest.approx(319.5 + 525 * 0.4 / 1.5)
    assert 0.0 < p.truncation < 1.0
    for (u0, v0), (u1, v1) in p.edges_px:
        assert np.isfinite([u0, v0, u1, v1]).all()


def test_truncation_fraction():
    # Box spanning u from 319.5 + 525 * 0.5 / 2 +- 525 * 0.5 / 2 (frontal face) -> half outside on the right.
    c = box([1.0, 0.0, 2.0], dims=(1.0, 1e-6, 0.4)).corners()
    p = project_box(c, PINHOLE)
    u0, u1 = 319.5 + 525 * 0.5 / 2, 319.5 + 525 * 1.5 / 2
    expected = 1 - (639.5 - u0) / (u1 - u0)
    assert p.truncation == pytest.approx(expected, abs=1e-4)
    assert p.box_2d_px[0] == pytest.approx(u0, abs=1e-3) and p.box_2d_px[2] == pytest.approx(639.5)


def test_behind_and_outside_give_none():
    assert project_box(box([0, 0, -2.0]).corners(), PINHOLE).box_2d_px is None
    assert project_box(box([5.0, 0, 1.0]).corners(), PINHOLE).box_2d_px is None
    assert project_box(box([5.0, 0, 1.0]).corners(), KINECT).box_2d_px is None


def test_camera_inside_box_covers_image():
    p = project_box(box([0, 0, 0.2], dims=(3, 3, 3)).corners(), PINHOLE)
    assert p.box_2d_px == [-0.5, -0.5, 639.5, 479.5]


def test_bad_corners():
    with pytest.raises(ValueError, match="8"):
        project_box(np.zeros((4, 3)), PINHOLE)


def wall(depth_m: float) -> np.ndarray:
    return np.full((PINHOLE.height, PINHOLE.width), int(depth_m * 1000), dtype=np.uint16)


def test_visibility_free_view_occluded_and_unknown():
    b = box([0.0, 0.0, 2.0], yaw=0.5)
    assert visibility(b, wall(4.0), PINHOLE) == 1.0
    assert visibility(b, wall(0.8), PINHOLE) == 0.0        # something right in front of the camera
    assert visibility(b, wall(0.0), PINHOLE) == 0.0        # no depth anywhere: nothing known
    # Level camera at the box's mid height, box straight ahead: only the front face (z = 1.85) faces it.
    front = box([0.0, 0.0, 2.0])
    assert visibility(front, wall(1.85), PINHOLE) == 1.0   # the reading is the face itself
    assert visibility(front, wall(1.83), PINHOLE) == 1.0   # within the 3 cm tolerance
    assert visibility(front, wall(1.80), PINHOLE) == 0.0   # 5 cm nearer: occluded


def test_visibility_half_occluded_and_half_outside():
    b = box([0.0, 0.0, 2.0], dims=(0.6, 1e-3, 0.6))      # a frontal square, pixels u in 240.75..398.25
    d = wall(4.0)
    d[:, :320] = 1000                                       # occluder over the left half
    assert visibility(b, d, PINHOLE, samples=900) == pytest.approx(0.5, abs=0.05)
    d[:, :320] = 0                                          # left half unknown: excluded
    assert visibility(b, d, PINHOLE, samples=900) == 1.0
    edge = box([0.6, 0.0, 1.0], dims=(0.6, 1e-3, 0.3))      # u from 476 to 791: right part off-image
    frac = (639.5 - (319.5 + 525 * 0.3)) / (525 * 0.6)
    assert visibility(edge, wall(4.0), PINHOLE, samples=900) == pytest.approx(frac, abs=0.05)


def test_visibility_box_behind_camera():
    assert visibility(box([0, 0, -3.0]), wall(4.0), PINHOLE) == 0.0


@pytest.mark.parametrize("intr", [PINHOLE, KINECT, BARREL], ids=["pinhole", "kinect", "barrel"])
def test_the_fast_2d_box_of_a_box_in_front_is_project_boxs(intr):
    """box_2d_in_front (the outline fit's cost function) gives project_box's box_2d_px exactly for
    boxes wholly in front of the camera, partly outside the image or not, and None where
    project_box has no box or a corner is nearer than near_m."""
    rng = np.random.default_rng(3)
    compared = 0
    for _ in range(400):
        c = box([rng.uniform(-2.5, 2.5), rng.uniform(-1.5, 1.5), rng.uniform(0.2, 4.0)],
                dims=tuple(rng.uniform(0.03, 1.2, 3)), yaw=rng.uniform(-3.0, 3.0)).corners()
        fast = box_2d_in_front(c, intr)
        if np.any(c[:, 2] < 0.1):
            assert fast is None
            continue
        slow = project_box(c, intr).box_2d_px
        assert (fast is None) == (slow is None)
        if slow is not None:
            assert fast == slow
            compared += 1
    assert compared > 100
