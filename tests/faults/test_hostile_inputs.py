"""Hostile files given to the command line: one clear line, the documented exit code, no traceback,
no partial output. Each case was a traceback or a crash before (found by trying as an attacker)."""
from __future__ import annotations

import json
import pathlib
import shutil
import struct
import subprocess
import sys
import zlib

import pytest
import scene_util as su

from labelbot.service.dataset.session import SessionWriter

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
INTR = su.intrinsics(320, 240, 260.0)


def labelbot(*args, timeout=120):
    return subprocess.run([str(LABELBOT), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def one_line(r) -> bool:
    return "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


# --- fit ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("content, words", [
    ("[" * 100_000 + "]" * 100_000, "nests too deeply"),
    ('{"P0": [' + "9" * 5000 + ', 0, 1]}', "not a usable number"),
    (" " * 10_000_001, "larger than"),
])
def test_fit_refuses_hostile_json_with_exit_2(tmp_path, content, words):
    path = tmp_path / "points.json"
    path.write_text(content)
    r = labelbot("fit", path)
    assert r.returncode == 2 and words in r.stderr and one_line(r), r.stderr[-2000:]


# --- inspect --------------------------------------------------------------------------------------

def _png_declaring(path: pathlib.Path, width: int, height: int) -> None:
    """A PNG whose header declares width x height (the pixel data is a few bytes only)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))


@pytest.mark.parametrize("w, h", [(30000, 30000), (100_000, 100_000)])
def test_inspect_refuses_an_image_declaring_too_many_pixels(tmp_path, w, h):
    path = tmp_path / "huge.png"
    _png_declaring(path, w, h)
    r = labelbot("inspect", path, timeout=60)      # was: SIGSEGV after 15 s at 5.4 GB
    assert r.returncode == 2 and "declares" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]


def test_inspect_on_a_broken_very_wide_image_is_one_clear_error(tmp_path):
    path = tmp_path / "wide.png"
    _png_declaring(path, 100_000, 10)
    r = labelbot("inspect", path, timeout=60)      # was: a cv2 traceback
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert any(line.startswith("labelbot inspect: cannot read image") for line in r.stderr.splitlines())


# --- export ---------------------------------------------------------------------------------------

@pytest.fixture()
def session(tmp_path):
    objects = [su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4)]
    with SessionWriter(tmp_path / "data", INTR, objects, session_id="s") as w:
        for k, T in enumerate([su.camera_pose(0.0, 0.0, 0.7, 0.0), su.camera_pose(0.4, 0.3, 0.7, -0.15)]):
            w.write_view(su.render(objects, T, INTR, stamp_ns=k), T)
    return tmp_path / "data" / "s"


@pytest.mark.parametrize("fmt", ["yolo", "coco", "kitti", "objectron"])
def test_export_with_a_deleted_color_image_writes_nothing(session, tmp_path, fmt):
    (session / "views" / "000002" / "color.png").unlink()
    out = tmp_path / "out"
    r = labelbot("export", session, "--format", fmt, "--out", out, "--quiet")
    assert r.returncode == 2 and "000002" in r.stderr and one_line(r), r.stderr
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("field, value", [("visibility", "high"), ("box_2d_px", [1, 2]), ("name", 7),
                                          ("T_camera_object", "eye"), ("objects", {"a": 1})])
def test_export_with_wrong_types_in_labels_is_one_line(session, tmp_path, field, value):
    path = session / "views" / "000001" / "labels.json"
    data = json.loads(path.read_text())
    if field == "objects":
        data["objects"] = value
    else:
        data["objects"][0][field] = value
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    r = labelbot("export", session, "--format", "coco", "--out", out, "--quiet")
    assert r.returncode == 2 and one_line(r) and field in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_export_failing_midway_removes_what_it_wrote(session, tmp_path, monkeypatch):
    from labelbot.service.dataset.atomic import DatasetError
    from labelbot.service.dataset.export import ExportOptions, common, export_session

    calls = {"n": 0}
    real = common.place_image

    def failing(src, dst, link):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        real(src, dst, link)

    monkeypatch.setattr(common, "place_image", failing)
    import labelbot.service.dataset.export.yolo as yolo
    monkeypatch.setattr(yolo, "place_image", failing)
    out = tmp_path / "out"
    with pytest.raises(DatasetError, match="No space left"):
        export_session(session, "yolo", out, ExportOptions(progress=False))
    assert not any(out.iterdir())
    shutil.rmtree(out)


# --- scenes (labelbot demo --scene FILE) ------------------------------------------------------------

def _scene_file(tmp_path, old: str, new: str) -> pathlib.Path:
    from labelbot.drivers.sim.scene import SCENES_DIR
    text = (SCENES_DIR / "tiny.toml").read_text()
    assert old in text
    path = tmp_path / "scene.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize("old, new, words", [
    ("fps = 15.0", "fps = 1e-9", "camera.fps"),                                        # was: hangs
    ("fps = 15.0", "fps = 15.0\nwidth = 0.5", "camera.width"),                        # was: hangs in P0
    ("position_m = [2.5, 1.5, 0.0]", "position_m = [50.0, 1.5, 0.0]", "outside"),      # was: GeometryError
    ("stops = [[1.4, 0.6, 35.0]", "stops = [[-9.0, 0.6, 35.0]", "robot.stops[0]"),
])
def test_demo_refuses_a_hostile_scene_in_one_line(tmp_path, old, new, words):
    path = _scene_file(tmp_path, old, new)
    r = labelbot("demo", "--scene", path, "--out", tmp_path / "out", timeout=120)
    assert r.returncode == 1 and words in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
