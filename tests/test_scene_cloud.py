"""The whole scene's cloud is depth + color + intrinsics: by default it is not written per view but
rebuilt on demand, point for point what the labeling built; `labelbot export --format ply` writes it."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import scene_util as su

from labelbot.service.dataset.labeling import label_view
from labelbot.service.dataset.ply import read_ply
from labelbot.service.dataset.session import SessionWriter, load_session

INTR = su.intrinsics(320, 240, 260.0)


def _session(root, mode: str):
    objects = [su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4)]
    saved = []
    with SessionWriter(root, INTR, objects, session_id=mode) as w:
        w.scene_cloud = mode
        for k, T in enumerate([su.camera_pose(0.0, 0.0, 0.7, 0.0), su.camera_pose(0.4, 0.3, 0.7, -0.15, 0.3)]):
            frame = su.render(objects, T, INTR, stamp_ns=k)
            labels = label_view(objects, frame, T)
            w.write_view(frame, T, labels)
            saved.append(labels)
    return root / mode, saved


def test_on_demand_rebuilds_exactly_what_the_labeling_built(tmp_path):
    path, saved = _session(tmp_path, "on_demand")
    session = load_session(path)
    for view, labels in zip(session.views, saved):
        assert not view.scene_path.exists() and view.labels()["cloud"] is None
        points, colors = view.scene_cloud(session.camera)
        np.testing.assert_array_equal(points, labels.scene_points_m)
        np.testing.assert_array_equal(colors, labels.scene_colors)


def test_a_view_with_scene_ply_is_read_as_written(tmp_path):
    path, saved = _session(tmp_path, "ply")
    session = load_session(path)
    for view, labels in zip(session.views, saved):
        assert view.labels()["cloud"] == "scene.ply"
        points, _ = view.scene_cloud(session.camera)
        np.testing.assert_array_equal(points, labels.scene_points_m)


def test_bytes_per_view_without_the_scene_ply(tmp_path):
    on_demand, _ = _session(tmp_path, "on_demand")
    ply, _ = _session(tmp_path, "ply")

    def view_bytes(p):
        return sum(f.stat().st_size for f in (p / "views").rglob("*") if f.is_file()) / 2
    # a 320x240 view: the scene PLY is most of it (at 1280x720 ~11 of 15.5 MB, docs/benchmarks.md)
    assert view_bytes(on_demand) < 0.6 * view_bytes(ply)


@pytest.mark.parametrize("mode", ["on_demand", "ply"])
def test_export_ply_writes_every_views_scene(tmp_path, mode):
    path, saved = _session(tmp_path, mode)
    out = tmp_path / "clouds"
    r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "export", str(path), "--format", "ply",
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    # was "0 objects": scene clouds are what it counts
    assert r.stderr.strip().splitlines()[-1] == f"exported 2 scene clouds (train 2, val 0), one PLY per view, to {out}"
    files = sorted(out.glob("*.ply"))
    assert [f.stem for f in files] == ["000001", "000002"]
    for f, labels in zip(files, saved):
        points, colors = read_ply(f)
        np.testing.assert_array_equal(points, labels.scene_points_m)
        np.testing.assert_array_equal(colors, labels.scene_colors)
