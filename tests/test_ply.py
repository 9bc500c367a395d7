"""Our binary PLY writer against open3d's reader, and our reader against open3d's writer."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.ply import read_ply, write_ply


def _cloud(n, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-3, 3, size=(n, 3)).astype(np.float32)
    colors = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    return points, colors


def test_open3d_reads_our_file(tmp_path):
    import open3d as o3d

    points, colors = _cloud(5000)
    path = tmp_path / "scene.ply"
    write_ply(path, points, colors, comment="frame camera")
    cloud = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(np.asarray(cloud.points).astype(np.float32), points)
    np.testing.assert_array_equal(np.round(np.asarray(cloud.colors) * 255).astype(np.uint8), colors)


def test_we_read_open3d_file_and_our_own(tmp_path):
    import open3d as o3d

    points, colors = _cloud(777, seed=3)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    cloud.colors = o3d.utility.Vector3dVector(colors / 255.0)
    o3d.io.write_point_cloud(str(tmp_path / "o3d.ply"), cloud, write_ascii=False)
    got_points, got_colors = read_ply(tmp_path / "o3d.ply")
    np.testing.assert_allclose(got_points, points, atol=1e-6)
    np.testing.assert_array_equal(got_colors, colors)

    write_ply(tmp_path / "ours.ply", points)
    got_points, got_colors = read_ply(tmp_path / "ours.ply")
    np.testing.assert_array_equal(got_points, points)
    assert got_colors is None


def test_empty_cloud_round_trips(tmp_path):
    write_ply(tmp_path / "e.ply", np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8))
    points, colors = read_ply(tmp_path / "e.ply")
    assert points.shape == (0, 3) and colors.shape == (0, 3)


def test_bad_inputs_are_named(tmp_path):
    with pytest.raises(ValueError, match="shape"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 2)))
    with pytest.raises(ValueError, match="uint8"):
        write_ply(tmp_path / "x.ply", np.zeros((4, 3)), np.zeros((4, 3), np.float32))
    points, colors = _cloud(100)
    write_ply(tmp_path / "t.ply", points, colors)
    data = (tmp_path / "t.ply").read_bytes()
    (tmp_path / "t.ply").write_bytes(data[:-7])
    with pytest.raises(DatasetError, match="truncated"):
        read_ply(tmp_path / "t.ply")
    (tmp_path / "a.ply").write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(DatasetError, match="binary_little_endian"):
        read_ply(tmp_path / "a.ply")
