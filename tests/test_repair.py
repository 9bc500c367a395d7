"""`labelbot repair SESSION`: what a crash left behind is tidied, as a real process, with a report."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import scene_util as su

from labelbot.service.dataset.session import SessionWriter, load_session

INTR = su.intrinsics()


def _crashed_session(tmp_path):
    objects = [su.box_on_floor("Red Cup", [0.3, 0.2, 0.25], 2.0, 0.2, 0.3)]
    T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
    frame = su.render(objects, T, INTR)
    with SessionWriter(tmp_path, INTR, objects, session_id="s") as w:
        w.write_view(frame, T)
        w.write_view(frame, T)
    views = tmp_path / "s" / "views"
    (views / ".tmp-000003.123.abcd").mkdir()              # a save killed while writing
    (views / ".tmp-000003.123.abcd" / "color.png").write_bytes(b"x" * 1000)
    (tmp_path / "s" / ".tmp-dataset.json.99.ffff").write_text("{")   # an index write killed
    index = json.loads((tmp_path / "s" / "dataset.json").read_text())
    index["views"] = index["views"][:1]                   # killed after the rename, before the index
    (tmp_path / "s" / "dataset.json").write_text(json.dumps(index))
    return tmp_path / "s"


def _repair(*args):
    return subprocess.run([sys.executable, "-m", "labelbot.service.cli", "repair", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def test_repair_removes_leftovers_and_adopts_complete_views(tmp_path):
    session = _crashed_session(tmp_path)
    assert [v.id for v in load_session(session).views] == ["000001"]
    out = _repair(session, "--json")
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["ok"] and report["adopted"] == ["000002"]
    removed = {r["path"]: r["bytes"] for r in report["removed"]}
    assert removed == {"views/.tmp-000003.123.abcd": 1000, ".tmp-dataset.json.99.ffff": 1}
    assert [v.id for v in load_session(session).views] == ["000001", "000002"]
    assert not [p for p in session.rglob(".tmp-*")]
    again = _repair(session)
    assert again.returncode == 0 and "nothing to repair" in again.stdout


def test_repair_reports_in_words(tmp_path):
    out = _repair(_crashed_session(tmp_path))
    assert out.returncode == 0 and "adopted view 000002" in out.stdout and "removed 2 leftovers" in out.stdout


def test_repair_refuses_a_session_open_in_a_writer_and_a_non_session(tmp_path):
    session = _crashed_session(tmp_path)
    with SessionWriter(tmp_path, INTR, [], session_id="s"):
        out = _repair(session)
    assert out.returncode == 1 and out.stderr.count("\n") == 1 and "another writer" in out.stderr
    out = _repair(tmp_path)
    assert out.returncode == 1 and "not a labelbot session" in out.stderr and "Traceback" not in out.stderr
    os.makedirs(tmp_path / "empty")
    assert _repair(tmp_path / "empty").returncode == 1
