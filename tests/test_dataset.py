"""The session folder: hostile names, JSON round trip, resume, hostile indexes, full disk, killed writers."""
from __future__ import annotations

import errno
import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np
import pytest
import scene_util as su
from hypothesis import given, settings
from hypothesis import strategies as st

from labelbot.service.dataset.labeling import label_view
from labelbot.service.dataset.ply import read_ply
from labelbot.service.dataset.session import RESERVED_NAMES, DatasetError, SessionWriter, load_session, sanitize_name

INTR = su.intrinsics()
VIEW_FILES = ("color.png", "depth.png", "preview.jpg", "scene.ply", "labels.json")


@pytest.mark.parametrize("text", [
    "../../etc/passwd", "a/b", "a\\b", "\x00", "x\x00y\n", "é" * 300, "🍎🍌", "CON", "nul", "", "...", ". .",
    "-rf", "  Tür  ", "scene", "Lpt1",
])
def test_sanitize_hostile_names(text):
    s = sanitize_name(text)
    assert 1 <= len(s) <= 48
    assert all(c in "abcdefghijklmnopqrstuvwxyz0123456789_-" for c in s)
    assert ".." not in s and not s.startswith(("-", "."))
    assert s not in {"con", "nul", "lpt1", "scene"}


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=200), st.sets(st.text(alphabet="abc-2", max_size=4), max_size=5))
def test_sanitize_any_text_is_a_safe_unique_name(text, taken):
    s = sanitize_name(text, taken=taken)
    assert re.fullmatch(r"[a-z0-9_][a-z0-9_-]{0,47}", s)
    assert s not in taken and s not in RESERVED_NAMES
    assert sanitize_name(text, taken=taken) == s  # deterministic


def test_sanitize_examples_and_uniqueness():
    assert sanitize_name("Red Mug (Anna's)") == "red_mug_anna_s"
    assert sanitize_name("  Tür  ") == "tur"
    assert sanitize_name("") == "object" and sanitize_name("🍎") == "object"
    assert sanitize_name("../../etc/passwd") == "etc_passwd"
    assert sanitize_name("ｃｕｐ") == "cup"  # NFKC folds full-width letters
    taken = {"cup", "cup-2"}
    assert sanitize_name("Cup", taken=taken) == "cup-3"
    long_taken = {sanitize_name("x" * 100)}
    unique = sanitize_name("x" * 100, taken=long_taken)
    assert unique.endswith("-2") and len(unique) <= 48


def _scene():
    cup = su.box_on_floor("Red Cup", [0.3, 0.2, 0.25], 2.0, 0.2, 0.3, owner="Anna", place="kitchen")
    evil = su.box_on_floor("../../etc/passwd", [0.4, 0.4, 0.3], 2.2, -0.4, -0.2, owner="x/y\\z", place="")
    return [cup, evil]


def _poses():
    return [su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35), su.camera_pose(0.8, 0.5, 1.0, -0.3, 0.3)]


def test_round_trip_of_files_and_json(tmp_path):
    objects = _scene()
    root = tmp_path / "data"
    with SessionWriter(root, INTR, objects, session_id="s1") as writer:
        writer.scene_cloud = "ply"          # the whole scene's cloud in every view, as before 2026-12-15
        ids = [o.id for o in writer.objects]
        assert ids == ["red_cup", "etc_passwd"]
        saved = []
        for k, T in enumerate(_poses()):
            frame = su.render(objects, T, INTR, stamp_ns=1000 + k)
            labels = label_view(objects, frame, T)
            vid = writer.write_view(frame, T, labels)
            saved.append((vid, frame, labels))
            assert {"labels", "color_png", "scene_ply", "commit", "total"} <= set(writer.last_timings)
    # Nothing escaped the root folder.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data"]

    session = load_session(root / "s1")
    assert [v.id for v in session.views] == ["000001", "000002"]
    assert session.camera.width == INTR.width and np.allclose(session.camera.K, INTR.K)
    for got, want in zip(session.objects, objects):
        assert (got.name, got.owner, got.place) == (want.name, want.owner, want.place)
        np.testing.assert_allclose(got.T_world_object, want.T_world_object)
        np.testing.assert_allclose(got.dimensions_m, want.dimensions_m)
        np.testing.assert_allclose(got.T_world_camera_at_label, want.T_world_camera_at_label)
        for name, p in want.feature_points_camera.items():
            np.testing.assert_allclose(got.feature_points_camera[name], p)
    details = json.loads((root / "s1" / "objects" / "etc_passwd.json").read_text())
    assert details["name"] == "../../etc/passwd" and details["samples"]["P1"]

    for view, (vid, frame, labels) in zip(session.views, saved):
        assert view.id == vid and view.stamp_ns == frame.stamp_ns
        color = cv2.cvtColor(cv2.imread(str(view.color_path)), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(color, frame.color_rgb)
        np.testing.assert_array_equal(cv2.imread(str(view.depth_path), cv2.IMREAD_UNCHANGED), frame.depth_mm)
        assert cv2.imread(str(view.preview_path)).shape == frame.color_rgb.shape
        points, colors = read_ply(view.scene_path)
        np.testing.assert_array_equal(points, labels.scene_points_m)
        np.testing.assert_array_equal(colors, labels.scene_colors)
        data = view.labels()
        assert data["view_id"] == vid and data["image"] == "color.png"
        np.testing.assert_allclose(data["T_world_camera"], view.T_world_camera)
        for entry, lab, oid in zip(data["objects"], labels.objects, ids):
            assert entry["id"] == oid and entry["name"] == lab.object.name and entry["cloud"] == f"{oid}.ply"
            np.testing.assert_allclose(entry["T_camera_object"], lab.T_camera_object)
            np.testing.assert_allclose(entry["corners_camera_m"], lab.corners_camera_m)
            np.testing.assert_allclose(entry["corners_world_m"], lab.corners_world_m)
            np.testing.assert_allclose(np.array(entry["corners_px"], float), lab.corners_px)
            np.testing.assert_allclose(entry["box_2d_px"], lab.box_2d_px)
            assert entry["truncation"] == lab.truncation and entry["visibility"] == lab.visibility
            crop, _ = read_ply(view.file(entry["cloud"]))
            assert crop.shape[0] == entry["points_in_box"] == lab.points_in_box
            np.testing.assert_array_equal(crop, lab.crop_points_m)


def test_resume_continues_numbering_cleans_leftovers_and_adopts_complete_views(tmp_path):
    objects = _scene()[:1]
    T = _poses()[0]
    frame = su.render(objects, T, INTR)
    with SessionWriter(tmp_path, INTR, objects, session_id="s") as w:
        w.write_view(frame, T)
        w.write_view(frame, T)
        with pytest.raises(DatasetError, match="another writer"):
            SessionWriter(tmp_path, INTR, objects, session_id="s")
    views = tmp_path / "s" / "views"
    (views / ".tmp-000003.123.abcd").mkdir()              # a killed save
    (views / ".tmp-000003.123.abcd" / "color.png").write_bytes(b"partial")
    os.rename(views / "000002", views / "000004")         # complete on disk, not yet listed
    index = json.loads((tmp_path / "s" / "dataset.json").read_text())
    index["views"] = index["views"][:1]
    (tmp_path / "s" / "dataset.json").write_text(json.dumps(index))
    assert [v.id for v in load_session(tmp_path / "s").views] == ["000001"]  # the loader ignores both

    with SessionWriter(tmp_path, INTR, objects, session_id="s") as w:
        assert w.write_view(frame, T) == "000005"
        assert [o.id for o in w.objects] == ["red_cup"]
    assert sorted(p.name for p in views.iterdir()) == ["000001", "000004", "000005"]
    session = load_session(tmp_path / "s")
    assert [v.id for v in session.views] == ["000001", "000004", "000005"]
    assert len(session.objects) == 1


def test_hostile_index_cannot_lead_outside(tmp_path):
    objects = _scene()[:1]
    T = _poses()[0]
    with SessionWriter(tmp_path, INTR, objects, session_id="s") as w:
        w.write_view(su.render(objects, T, INTR), T)
    index_path = tmp_path / "s" / "dataset.json"
    good = json.loads(index_path.read_text())
    (tmp_path / "secret.json").write_text("{}")

    def load_with(change):
        index = json.loads(json.dumps(good))
        change(index)
        index_path.write_text(json.dumps(index))
        return load_session(tmp_path / "s")

    with pytest.raises(DatasetError, match="outside the session"):
        load_with(lambda i: i["views"][0].update(labels="../secret.json"))
    with pytest.raises(DatasetError, match="relative path"):
        load_with(lambda i: i["views"][0].update(labels=str(tmp_path / "secret.json")))
    with pytest.raises(DatasetError, match="safe id"):
        load_with(lambda i: i["views"][0].update(id="../.."))
    with pytest.raises(DatasetError, match="not a safe name"):
        load_with(lambda i: i["objects"][0].update(id="../../x"))
    with pytest.raises(DatasetError, match="T_world_object"):
        load_with(lambda i: i["objects"][0].update(T_world_object=[[1, 0], [0, 1]]))
    with pytest.raises(DatasetError, match="format"):
        load_with(lambda i: i.update(format="something-else"))

    # A view folder that is a symlink to elsewhere is refused too.
    index_path.write_text(json.dumps(good))
    outside = tmp_path / "elsewhere"
    os.rename(tmp_path / "s" / "views" / "000001", outside)
    os.symlink(outside, tmp_path / "s" / "views" / "000001")
    with pytest.raises(DatasetError, match="outside the session"):
        load_session(tmp_path / "s")


def test_disk_full_gives_clear_error_and_keeps_the_index(tmp_path, monkeypatch):
    objects = _scene()
    T = _poses()[0]
    frame = su.render(objects, T, INTR)
    writer = SessionWriter(tmp_path, INTR, objects, session_id="s")
    writer.write_view(frame, T)
    index_before = (tmp_path / "s" / "dataset.json").read_bytes()
    real_write = os.write
    budget = [60_000]  # enough for the PNGs, runs out inside a later file

    def write_until_full(fd, data):
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real_write(fd, bytes(memoryview(data).cast("B")[: budget[0]]))
        budget[0] -= n
        return n

    monkeypatch.setattr(os, "write", write_until_full)
    with pytest.raises(DatasetError, match=r"no space left.*\.(png|jpg|ply|json)"):
        writer.write_view(frame, T)
    monkeypatch.undo()
    assert (tmp_path / "s" / "dataset.json").read_bytes() == index_before
    assert sorted(p.name for p in (tmp_path / "s" / "views").iterdir()) == ["000001"]
    assert writer.write_view(frame, T) == "000002"  # space is back: the session goes on
    writer.close()
    assert [v.id for v in load_session(tmp_path / "s").views] == ["000001", "000002"]


CHILD = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[2])
    import scene_util as su
    from labelbot.service.dataset.session import SessionWriter
    intr = su.intrinsics(160, 120, 130.0)
    objects = [su.box_on_floor("Cup", [0.3, 0.2, 0.25], 2.0, 0.1, 0.3),
               su.box_on_floor("Box", [0.4, 0.4, 0.3], 2.2, -0.4, -0.2)]
    T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
    frame = su.render(objects, T, intr)
    writer = SessionWriter(sys.argv[1], intr, objects, session_id="killed")
    print("ready", flush=True)
    while True:
        print(writer.write_view(frame, T), flush=True)
""")


def _check_view_complete(view):
    data = view.labels()
    color = cv2.imread(str(view.color_path))
    depth = cv2.imread(str(view.depth_path), cv2.IMREAD_UNCHANGED)
    assert color is not None and color.shape == (120, 160, 3)
    assert depth is not None and depth.dtype == np.uint16 and depth.shape == (120, 160)
    assert cv2.imread(str(view.preview_path)) is not None
    points, _ = view.scene_cloud(su.intrinsics(160, 120, 130.0)) if not view.scene_path.is_file() \
        else read_ply(view.scene_path)
    assert points.shape[0] == int((depth > 0).sum())
    for entry in data["objects"]:
        crop, _ = read_ply(view.file(entry["cloud"]))
        assert crop.shape[0] == entry["points_in_box"]


def test_killed_writer_leaves_a_loadable_session(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    tests_dir = os.path.dirname(os.path.abspath(__file__))
    rng = random.Random(1234)
    seen = 0
    for _ in range(5):
        child = subprocess.Popen([sys.executable, str(script), str(tmp_path / "root"), tests_dir],
                                 stdout=subprocess.PIPE, text=True)
        assert child.stdout.readline().strip() == "ready"
        for _ in range(rng.randint(1, 3)):      # let it finish a few views, then kill it mid-way
            assert child.stdout.readline().strip().isdigit()
        time.sleep(rng.uniform(0.0, 0.06))
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
        child.stdout.close()
        session = load_session(tmp_path / "root" / "killed")
        assert len(session.views) >= seen + 1
        seen = len(session.views)
        for view in session.views:
            _check_view_complete(view)
    ids = [int(v.id) for v in session.views]
    assert ids == sorted(set(ids))


def test_a_finished_session_leaves_no_lock_file(tmp_path):
    objects = _scene()[:1]
    T = _poses()[0]
    with SessionWriter(tmp_path, INTR, objects, session_id="s") as w:
        w.write_view(su.render(objects, T, INTR), T)
        assert (tmp_path / "s" / ".lock").exists()
    assert not (tmp_path / "s" / ".lock").exists()
    with SessionWriter(tmp_path, INTR, objects, session_id="s"):  # a resumed session locks again
        pass
    assert not (tmp_path / "s" / ".lock").exists()


def test_the_writer_refuses_text_the_reader_would_refuse(tmp_path):
    """A name, owner or place that breaks the label rules never reaches a session (it could not be read)."""
    bad = su.box_on_floor("cup", [0.3, 0.2, 0.25], 2.0, 0.2, 0.3, owner="x\ny")
    with pytest.raises(DatasetError, match="owner"):
        SessionWriter(tmp_path, INTR, [bad], session_id="s")
