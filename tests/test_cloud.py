"""Point clouds from a real Kinect frame (against the PCD upstream ships for it) and box cropping."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from labelbot.service.geometry.cloud import crop_mask, rgbd_to_cloud
from labelbot.wire.spatial import apply_T, invert_T, make_T, rot_x, rot_z
from labelbot.wire.types import CameraIntrinsics

FRAME = "frame_20121214T142255.814212"


@pytest.fixture(scope="module")
def kinect_frame(data_dir):
    d = data_dir / "rgbd_pcl_kinect"
    cam = json.loads((d / "camera.json").read_text())
    intr = CameraIntrinsics.from_dict(cam)
    depth = cv2.imread(str(d / f"{FRAME}_depth.tiff"), cv2.IMREAD_UNCHANGED)
    bgr = cv2.imread(str(d / f"{FRAME}_rgb.tiff"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    return intr, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth, d / f"{FRAME}.pcd"


def test_backprojection_matches_upstream_pcd(kinect_frame):
    import open3d as o3d
    intr, rgb, depth, pcd_path = kinect_frame
    pcd = o3d.io.read_point_cloud(str(pcd_path), remove_nan_points=False, remove_infinite_points=False)
    ref = np.asarray(pcd.points).reshape(480, 640, 3)
    ref_valid = np.all(np.isfinite(ref), axis=2)
    points, colors = rgbd_to_cloud(rgb, depth, intr)
    assert points.dtype == np.float32 and colors.dtype == np.uint8
    np.testing.assert_array_equal(ref_valid, depth > 0)             # same hole mask
    assert points.shape[0] == ref_valid.sum() > 200_000
    np.testing.assert_allclose(points, ref[ref_valid], atol=2e-6)
    ref_rgb = np.round(np.asarray(pcd.colors).reshape(480, 640, 3) * 255).astype(np.uint8)
    np.testing.assert_array_equal(colors, ref_rgb[ref_valid])


def test_stride_and_depth_range(kinect_frame):
    intr, rgb, depth, _ = kinect_frame
    full, _ = rgbd_to_cloud(rgb, depth, intr)
    p2, c2 = rgbd_to_cloud(rgb, depth, intr, stride=2)
    assert p2.shape[0] == np.count_nonzero(depth[::2, ::2]) and c2.shape == p2.shape
    near, _ = rgbd_to_cloud(rgb, depth, intr, max_depth_m=0.9)
    assert 0 < near.shape[0] < full.shape[0] and near[:, 2].max() <= 0.9
    with pytest.raises(ValueError, match="color image"):
        rgbd_to_cloud(rgb[:, :, 0], depth, intr)
    with pytest.raises(ValueError, match="depth image"):
        rgbd_to_cloud(rgb, depth[:100], intr)


def test_distortion_is_applied():
    intr = CameraIntrinsics.from_pinhole(64, 48, 50.0, 50.0, 31.5, 23.5, [-0.3, 0.1])
    depth = np.full((48, 64), 1500, np.uint16)
    pts, _ = rgbd_to_cloud(np.zeros((48, 64, 3), np.uint8), depth, intr)
    from labelbot.service.geometry.lens import project_points
    v, u = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(project_points(pts.astype(np.float64), intr),
                               np.stack([u.ravel(), v.ravel()], 1), atol=1e-3)


def brute_force_inside(points, T, dims, margin):
    T_obj = np.linalg.inv(T)
    out = []
    for p in points:
        q = T_obj @ np.append(p, 1.0)
        out.append(all(abs(q[i]) <= dims[i] / 2 + margin[i] for i in range(3)))
    return np.array(out)


BOX_T = make_T(rot_z(0.7) @ rot_x(0.3), [0.2, -0.1, 1.5])
BOX_DIMS = np.array([0.5, 0.3, 0.2])


def test_crop_matches_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 0.5, (3000, 3)) + BOX_T[:3, 3]
    for margin in [(0, 0, 0), (0.05, 0.0, 0.1)]:
        expected = brute_force_inside(pts, BOX_T, BOX_DIMS, margin)
        assert 0 < expected.sum() < len(pts)
        np.testing.assert_array_equal(crop_mask(pts, BOX_T, BOX_DIMS, margin), expected)
        np.testing.assert_array_equal(crop_mask(pts, BOX_T, BOX_DIMS, margin, backend="open3d"), expected)
    # Float32 clouds (what rgbd_to_cloud returns) work too.
    np.testing.assert_array_equal(crop_mask(pts.astype(np.float32), BOX_T, BOX_DIMS),
                                  brute_force_inside(pts, BOX_T, BOX_DIMS, (0, 0, 0)))


def test_numpy_and_open3d_agree_on_a_million_points():
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.6, 0.6, (1_000_000, 3)) + BOX_T[:3, 3]
    margin = np.array([0.02, 0.01, 0.0])
    a = crop_mask(pts, BOX_T, BOX_DIMS, margin, backend="numpy")
    b = crop_mask(pts, BOX_T, BOX_DIMS, margin, backend="open3d")
    local = np.abs(apply_T(invert_T(BOX_T), pts))
    boundary = np.any(np.abs(local - (BOX_DIMS / 2 + margin)) < 1e-9, axis=1)
    assert a.sum() > 10_000
    np.testing.assert_array_equal(a[~boundary], b[~boundary])


def test_crop_bad_input():
    with pytest.raises(ValueError, match="backend"):
        crop_mask(np.zeros((3, 3)), BOX_T, BOX_DIMS, backend="gpu")
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        crop_mask(np.zeros((3, 2)), BOX_T, BOX_DIMS)
    with pytest.raises(ValueError, match="non-negative"):
        crop_mask(np.zeros((3, 3)), BOX_T, [-1, 1, 1])
