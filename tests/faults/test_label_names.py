"""The label rules (at most 64 characters, printable: no control characters, line breaks or bidi
overrides) on every name, owner and place wherever it enters (issue 27, item 10): the spoken or
typed label, ``labelbot objects rename``, the object map file, a session's dataset.json and
labels.json. Before: ``objects rename`` stored a 100 000-character name with raw ESC and newline
characters (exit 0), and every reader took such text from a file as it was."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import scene_util as su

from labelbot.dialogs.grammar import parse_label
from labelbot.service.dataset.objects_map import ObjectMap, map_path
from labelbot.service.dataset.session import SessionWriter

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
INTR = su.intrinsics(160, 120, 130.0)
HOSTILE = ["x" * 100_000 + "\x1b[2J\n", "red\x1b[31m mug", "two\nlines", "mug\u202eevil", "tab\there", "del\x7f"]


def labelbot(*args, timeout=120):
    return subprocess.run([str(LABELBOT), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def one_line(r) -> bool:
    return "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


@pytest.fixture()
def root(tmp_path):
    m = ObjectMap(map_path(tmp_path, "robot", "default"), "robot", "default")
    m.add("storage box", "park", "room 104", np.array([0.4, 0.3, 0.3]), np.eye(4))
    return tmp_path


@pytest.mark.parametrize("field", ["name", "--owner", "--place"])
@pytest.mark.parametrize("text", HOSTILE, ids=["huge+esc+newline", "esc", "newline", "bidi", "tab", "del"])
def test_objects_rename_refuses_hostile_text(root, field, text):
    before = map_path(root, "robot", "default").read_bytes()
    args = ["objects", "--root", root, "rename", "storage_box"]
    args += [text] if field == "name" else [field, text]
    r = labelbot(*args)
    assert r.returncode == 2 and one_line(r), (r.returncode, r.stderr[-300:])
    assert "\x1b" not in r.stderr and len(r.stderr) < 400      # the text is not echoed raw
    assert map_path(root, "robot", "default").read_bytes() == before


def test_objects_rename_keeps_any_script(root):
    r = labelbot("objects", "--root", root, "rename", "storage_box", "Müllers Kaffeebecher", "--owner", "Анна")
    assert r.returncode == 0, r.stderr
    [entry] = json.loads(map_path(root, "robot", "default").read_text())["objects"]
    assert (entry["name"], entry["owner"]) == ("Müllers Kaffeebecher", "Анна")


@pytest.mark.parametrize("key", ["name", "owner", "place"])
def test_a_map_file_with_hostile_text_is_refused_naming_the_field(root, key):
    path = map_path(root, "robot", "default")
    data = json.loads(path.read_text())
    data["objects"][0][key] = "bad\x1b]0;owned\x07 text"
    path.write_text(json.dumps(data))
    r = labelbot("objects", "--root", root)
    assert r.returncode == 2 and one_line(r) and key in r.stderr, r.stderr
    assert "\x1b" not in r.stderr


@pytest.fixture()
def session(tmp_path):
    obj = su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.0, 0.1, 0.3)
    T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
    with SessionWriter(tmp_path / "data", INTR, [obj], session_id="s") as w:
        w.write_view(su.render([obj], T, INTR), T)
    return tmp_path / "data" / "s"


@pytest.mark.parametrize("where", ["dataset.json", "labels.json"])
@pytest.mark.parametrize("key", ["name", "owner", "place"])
def test_a_session_with_hostile_text_exports_nothing_and_says_which_field(session, tmp_path, where, key):
    path = session / "dataset.json" if where == "dataset.json" else session / "views" / "000001" / "labels.json"
    data = json.loads(path.read_text())
    data["objects"][0][key] = "line one\nline two" if key != "place" else "z" * 5000
    path.write_text(json.dumps(data))
    out = tmp_path / "out"
    r = labelbot("export", session, "--format", "coco", "--out", out, "--quiet")
    assert r.returncode == 2 and one_line(r) and key in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())


def test_the_spoken_label_takes_only_printable_words():
    got = parse_label("start red\x1b[31m mug space an\nna end")
    assert got.status == "label" and "\x1b" not in got.name and "\n" not in (got.owner or "")
