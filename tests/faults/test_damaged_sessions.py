"""One damaged session must not stop the robot (issue 27, item 3).

At start-up the service repairs every interrupted session under its dataset root. Before, a
``scan.json`` with ``"saved_stops": 5``, a view without ``"id"``, ``"views": 5`` or an unindexed
view whose labels.json has ``"stamp_ns": "x"`` gave a TypeError/ValueError traceback and exit 1 (a
restart loop under systemd). Now such a session is set aside: moved to ``<root>/damaged/<id>``
with every file, named in the log and in ``ctl status`` (``damaged_sessions``), and the service
starts; a healthy interrupted session beside it is repaired as before. ``export`` and ``relabel``
on dataset.json fields of the wrong type (``stamp_ns`` of "abc", 1e400, [1], null) say so in one
line, exit 2 (were tracebacks)."""
from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys

import pytest
import scene_util as su
from fault_fakes import SinkCamera, SinkHands, SinkSlam, SinkSpeech

from labelbot.service.config.sections import DatasetConfig
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings
from labelbot.service.dataset.session import SessionWriter

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
INTR = su.intrinsics(160, 120, 130.0)
OBJ = su.box_on_floor("Cup", [0.3, 0.2, 0.25], 2.0, 0.1, 0.3)
T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)


def _interrupted(root: pathlib.Path, sid: str) -> pathlib.Path:
    with SessionWriter(root, INTR, [OBJ], session_id=sid) as w:
        w.write_view(su.render([OBJ], T, INTR, stamp_ns=10), T)
        w.write_view(su.render([OBJ], T, INTR, stamp_ns=20), T)
        path = w.path
    (path / "scan.json").write_text(json.dumps({"stops": [[1.0, 0.0, 0.0], [1.2, 0.4, 0.3]], "saved_stops": [0, 1],
                                                "finished": False}))
    (path / ".lock").write_text("")
    return path


def _edit(path: pathlib.Path, change) -> None:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def _unindexed_view_with_a_bad_stamp(s: pathlib.Path) -> None:
    """View 000002 is complete on disk but not indexed (killed between the rename and the index)."""
    _edit(s / "dataset.json", lambda d: d.update(views=d["views"][:1]))
    _edit(s / "views" / "000002" / "labels.json", lambda d: d.update(stamp_ns="x"))


DAMAGE = {
    "scan.json saved_stops 5": lambda s: _edit(s / "scan.json", lambda d: d.update(saved_stops=5)),
    "scan.json stops 'abc'": lambda s: _edit(s / "scan.json", lambda d: d.update(stops="abc")),
    "scan.json stop of text": lambda s: _edit(s / "scan.json", lambda d: d.update(stops=[[1, "a", 0]])),
    "scan.json a list": lambda s: (s / "scan.json").write_text("[1, 2]"),
    "a view without id": lambda s: _edit(s / "dataset.json", lambda d: d["views"][0].pop("id")),
    "views 5": lambda s: _edit(s / "dataset.json", lambda d: d.update(views=5)),
    "camera 5": lambda s: _edit(s / "dataset.json", lambda d: d.update(camera=5)),
    "dataset.json cut off": lambda s: (s / "dataset.json").write_text((s / "dataset.json").read_text()[:50]),
    "unindexed view with stamp_ns 'x'": _unindexed_view_with_a_bad_stamp,
}


def _files(folder: pathlib.Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".lock" and not p.name.startswith(".tmp")}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_session_is_set_aside_and_the_service_starts(tmp_path, damage, caplog):
    root = tmp_path / "data"
    healthy = _interrupted(root, "20260101T000000Z-healthy")
    bad = _interrupted(root, "20260102T000000Z-bad")
    DAMAGE[damage](bad)
    before = _files(bad)
    svc = LabelingService(ServiceSettings(dataset=DatasetConfig(root=str(root))), camera=SinkCamera(), speech=SinkSpeech(),
                          slam=SinkSlam(), hands=SinkHands())
    svc.start()                                   # was: a traceback, exit 1
    try:
        status = svc.status()
        [entry] = status["damaged_sessions"]
        aside = root / "damaged" / bad.name
        assert bad.name in entry, entry
        if damage == "unindexed view with stamp_ns 'x'":      # the session itself is sound: repaired,
            assert not aside.exists() and bad.is_dir()          # the damaged view left out of it
            assert "000002" in entry and "stamp_ns" in entry
            assert str(bad) in status["interrupted_sessions"]
        else:
            assert str(aside) in entry
            assert not bad.exists() and _files(aside) == before   # moved with every file, nothing deleted
        assert str(healthy) in status["interrupted_sessions"]
        assert any(bad.name in r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    finally:
        svc.stop()


def _labelbot(*args):
    return subprocess.run([str(LABELBOT), *map(str, args)], capture_output=True, text=True, timeout=120)


@pytest.fixture()
def finished(tmp_path):
    with SessionWriter(tmp_path / "data", INTR, [OBJ], session_id="s") as w:
        w.write_view(su.render([OBJ], T, INTR, stamp_ns=1_000_000_000), T)
        w.write_view(su.render([OBJ], T, INTR, stamp_ns=2_000_000_000), T)
    return tmp_path / "data" / "s"


STAMPS = {"text": '"abc"', "1e400": "1e400", "a list": "[1]", "null": "null", "negative": "-5", "true": "true"}


def _bad_stamp(session: pathlib.Path, raw: str) -> None:
    text = (session / "dataset.json").read_text()
    data = json.loads(text)
    data["views"][0]["stamp_ns"] = "@@STAMP@@"
    (session / "dataset.json").write_text(json.dumps(data).replace('"@@STAMP@@"', raw))


@pytest.mark.parametrize("stamp", list(STAMPS))
def test_export_refuses_a_stamp_of_the_wrong_type_in_one_line(finished, tmp_path, stamp):
    _bad_stamp(finished, STAMPS[stamp])
    out = tmp_path / "out"
    r = _labelbot("export", finished, "--format", "yolo", "--out", out, "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "stamp_ns" in r.stderr, r.stderr[-1500:]
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("stamp", list(STAMPS))
def test_relabel_refuses_a_stamp_of_the_wrong_type_in_one_line(finished, tmp_path, stamp):
    _bad_stamp(finished, STAMPS[stamp])
    traj = tmp_path / "poses.tum"
    traj.write_text("0.5 0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 1\n")
    before = _files(finished)
    r = _labelbot("relabel", finished, "--trajectory", traj)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "stamp_ns" in r.stderr, r.stderr[-1500:]
    assert len(r.stderr.strip().splitlines()) == 1
    assert _files(finished) == before


def test_a_damaged_session_is_set_aside_by_a_real_service_process(tmp_path):
    """`labelbot run` itself: it starts (answers ctl status) and lists the session set aside."""
    import uuid

    import service_util as svc_util

    from labelbot.wire.bus import free_port
    root = tmp_path / "data"
    bad = _interrupted(root, "20260102T000000Z-bad")
    DAMAGE["views 5"](bad)
    data_dir = pathlib.Path(__file__).resolve().parents[1] / "data"
    robot = f"d{uuid.uuid4().hex[:8]}"
    cfg = svc_util.replay_config(tmp_path, data_dir, robot, free_port())
    proc, env = svc_util.start(cfg, tmp_path, output=False)
    try:
        status = svc_util.wait_status(env, robot, lambda s: "damaged_sessions" in s, timeout_s=90)
        assert bad.name in status["damaged_sessions"][0]
        rc, out, _ = svc_util.ctl(env, robot, "status")
        assert rc == 0 and "damaged sessions" in out and bad.name in out, out
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    assert (root / "damaged" / bad.name / "dataset.json").is_file()
    shutil.rmtree(root / "damaged")
    assert os.listdir(root) == [] or all(not p.startswith("2026") for p in os.listdir(root))
