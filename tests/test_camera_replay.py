"""Replay of real recorded RGB-D frames (slambook2 Kinect frames, one TUM frame) in both folder layouts."""
from __future__ import annotations

import json
import shutil
import threading

import cv2
import numpy as np
import pytest

from labelbot.drivers.camera_replay import ReplayCamera
from labelbot.drivers.interfaces import DriverError


def replay_all(camera: ReplayCamera):
    got = []
    camera.start(got.append)
    assert camera.wait(60.0)
    camera.stop()
    return got


def test_plain_folder_slambook(data_dir):
    root = data_dir / "rgbd_slambook2"
    camera = ReplayCamera(root)
    frames = replay_all(camera)
    assert len(frames) == 2 and camera.skipped == []
    intr = camera.intrinsics
    assert (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy) == (640, 480, 518.0, 519.0, 325.5, 253.5)
    for i, f in enumerate(frames, start=1):
        bgr = cv2.imread(str(root / "color" / f"{i}.png"), cv2.IMREAD_COLOR)
        raw = cv2.imread(str(root / "depth" / f"{i}.pgm"), cv2.IMREAD_UNCHANGED)
        assert f.color_rgb.shape == (480, 640, 3) and f.color_rgb.dtype == np.uint8
        np.testing.assert_array_equal(f.color_rgb, bgr[:, :, ::-1])
        assert f.depth_mm.dtype == np.uint16 and f.depth_mm.shape == (480, 640)
        np.testing.assert_array_equal(f.depth_mm, raw)  # depth_scale 1000: already millimetres
        valid = f.depth_mm[f.depth_mm > 0]
        assert 0.6 < valid.size / f.depth_mm.size < 0.8          # SOURCE.md: 27-32 % holes
        assert 700 <= valid.min() and valid.max() <= 9900         # 0.71-9.8 m
        assert 2000 < np.median(valid) < 4000                     # about 2.9 m
    assert [f.seq for f in frames] == [0, 1]
    assert [f.stamp_ns for f in frames] == [0, 33_333_333]


def test_tum_frame_depth_scale(data_dir):
    frames = replay_all(ReplayCamera(data_dir / "rgbd_tum_single_frame"))
    assert len(frames) == 1
    raw = cv2.imread(str(data_dir / "rgbd_tum_single_frame" / "TUM_depth.png"), cv2.IMREAD_UNCHANGED)
    depth = frames[0].depth_mm
    assert depth.dtype == np.uint16
    np.testing.assert_array_equal(depth, np.rint(raw / 5.0).astype(np.uint16))  # 5000 per metre -> mm
    valid = depth[depth > 0]
    assert 1400 <= valid.min() and valid.max() <= 9400 and 2000 < np.median(valid) < 2800
    assert frames[0].intrinsics.fx == 525.0
    # an explicit depth_scale overrides camera.json
    same = replay_all(ReplayCamera(data_dir / "rgbd_tum_single_frame", depth_scale=1000.0))
    np.testing.assert_array_equal(same[0].depth_mm, raw)


def make_dataset(tmp_path, data_dir):
    """A labelbot dataset folder made from the real slambook frames (color.png / depth.png per view)."""
    src = data_dir / "rgbd_slambook2"
    root = tmp_path / "session"
    views = []
    for i, vid in ((1, "v000"), (2, "v001")):
        (root / "views" / vid).mkdir(parents=True)
        shutil.copy(src / "color" / f"{i}.png", root / "views" / vid / "color.png")
        depth = cv2.imread(str(src / "depth" / f"{i}.pgm"), cv2.IMREAD_UNCHANGED)
        assert cv2.imwrite(str(root / "views" / vid / "depth.png"), depth)
        views.append({"id": vid, "stamp_ns": 1_700_000_000_000_000_000 + i * 500_000_000})
    views.append({"id": "v002", "stamp_ns": 1_700_000_002_000_000_000})   # folder missing
    (root / "views" / "v003").mkdir()
    (root / "views" / "v003" / "color.png").write_bytes(b"not a png")
    (root / "views" / "v003" / "depth.png").write_bytes(b"not a png")
    views.append({"id": "v003", "stamp_ns": 1_700_000_003_000_000_000})
    camera = {"width": 640, "height": 480, "K": [[518.0, 0, 325.5], [0, 519.0, 253.5], [0, 0, 1]],
              "distortion": [0.0] * 8}
    (root / "dataset.json").write_text(json.dumps({"camera": camera, "views": views}))
    return root


def test_dataset_layout_skips_bad_views(tmp_path, data_dir):
    root = make_dataset(tmp_path, data_dir)
    camera = ReplayCamera(root)
    frames = replay_all(camera)
    assert [f.stamp_ns for f in frames] == [1_700_000_000_500_000_000, 1_700_000_001_000_000_000]
    assert [name for name, _ in camera.skipped] == ["v002", "v003"]
    assert "missing color.png" in camera.skipped[0][1] and "unreadable color" in camera.skipped[1][1]
    raw = cv2.imread(str(data_dir / "rgbd_slambook2" / "depth" / "2.pgm"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(frames[1].depth_mm, raw)


def test_stamps_file_rate_and_loop(tmp_path, data_dir):
    root = tmp_path / "rec"
    shutil.copytree(data_dir / "rgbd_slambook2", root)
    (root / "stamps.txt").write_text("# stamp per frame\n1305031102.175304\n1305031102.211214\n")
    got, done = [], threading.Event()

    def sink(frame):
        got.append(frame)
        if len(got) == 5:
            done.set()

    camera = ReplayCamera(root, rate_hz=200.0, loop=True)
    camera.start(sink)
    assert done.wait(60.0)
    camera.stop()
    stamps = [f.stamp_ns for f in got[:5]]
    assert stamps[:2] == [1305031102175304000, 1305031102211214000]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))     # loops keep stamps increasing
    assert stamps[2] - stamps[0] == (stamps[1] - stamps[0]) + 5_000_000   # span + one 200 Hz period
    assert [f.seq for f in got[:5]] == [0, 1, 2, 3, 4]


def test_clear_errors(tmp_path, data_dir):
    with pytest.raises(DriverError, match="not found"):
        ReplayCamera(tmp_path / "nope").open()
    (tmp_path / "empty").mkdir()
    with pytest.raises(DriverError, match="neither dataset.json nor camera.json"):
        ReplayCamera(tmp_path / "empty").open()
    root = tmp_path / "rec"
    shutil.copytree(data_dir / "rgbd_slambook2", root)
    (root / "stamps.txt").write_text("1\n")
    with pytest.raises(DriverError, match="1 stamps for 2 color images"):
        ReplayCamera(root).open()
    (root / "camera.json").write_text(json.dumps({"width": 640, "height": 480}))
    with pytest.raises(DriverError, match="bad camera intrinsics"):
        ReplayCamera(root).open()
    with pytest.raises(DriverError, match="after start"):
        ReplayCamera(root).intrinsics
    with pytest.raises(ValueError, match="rate_hz"):
        ReplayCamera(root, rate_hz=0)
