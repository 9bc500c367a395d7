"""The object map never loses an update (issue 27, item 4).

Before: ``labelbot objects rename/remove`` exited 0, then a running service's next save wrote its
in-memory copy over them; with a damaged map file the service wrote new objects to a side file,
ignored it at the next start and overwrote it, so each restart lost what the previous run taught.
Now every change is read-modify-write under the map's lock (``objects-<robot>-<map>.json.lock``,
flock), replaced atomically; the service reads the file again when another writer changed it; a
damaged map is kept aside (``….damaged-<UTC>.json``, never deleted), the readable objects of it
carried on, and reported in the log and ``ctl status``."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys
import threading

import numpy as np
import pytest
import scene_util as su

from labelbot.service.core.known_objects import KnownObjects
from labelbot.service.dataset.objects_map import ObjectMap, map_path

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"


def _objects(*args) -> subprocess.CompletedProcess:
    return subprocess.run([str(LABELBOT), "objects", *map(str, args)], capture_output=True, text=True, timeout=120)


def _obj(name: str, x: float = 2.0):
    return su.box_on_floor(name, [0.3, 0.2, 0.25], x, 0.0, 0.0)


def _on_disk(root) -> dict[str, str]:
    data = json.loads(map_path(root, "robot", "default").read_text())
    return {o["id"]: o["name"] for o in data["objects"]}


def test_cli_edits_survive_the_running_service_s_next_save(tmp_path):
    known = KnownObjects(str(tmp_path), "robot", "default")      # the running service's copy
    known.teach(_obj("mug"))
    known.teach(_obj("cabinet", 3.0))
    r1 = _objects("--root", tmp_path, "rename", "mug", "blue mug", "--owner", "anna")
    r2 = _objects("--root", tmp_path, "remove", "cabinet")
    assert r1.returncode == 0 and r2.returncode == 0, (r1.stderr, r2.stderr)
    assert known.names() == ["blue mug"]                         # the service sees the edits at once
    known.teach(_obj("lamp", 4.0))                                # its next save
    assert _on_disk(tmp_path) == {"mug": "blue mug", "lamp": "lamp"}
    assert [o.id for o in known.others(None)] == ["mug", "lamp"]
    assert known.map.get("mug").owner == "anna"


def test_concurrent_writers_lose_nothing(tmp_path):
    """Four writers (each its own ObjectMap, as separate processes have) add 10 objects each at once."""
    start = threading.Barrier(4)
    errors: list[BaseException] = []

    def writer(k: int) -> None:
        m = ObjectMap.open(tmp_path, "robot", "default")
        start.wait()
        try:
            for j in range(10):
                m.add(f"thing {k} {j}", "", "", np.array([0.1, 0.1, 0.1]), np.eye(4))
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)
    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    names = sorted(_on_disk(tmp_path).values())
    assert names == sorted(f"thing {k} {j}" for k in range(4) for j in range(10))


@pytest.mark.parametrize("damage", ["garbage", "one bad entry"])
def test_a_damaged_map_is_kept_aside_and_nothing_is_lost_over_restarts(tmp_path, damage, caplog):
    first = KnownObjects(str(tmp_path), "robot", "default")
    first.teach(_obj("mug"))
    first.teach(_obj("cabinet", 3.0))
    path = map_path(tmp_path, "robot", "default")
    if damage == "garbage":
        path.write_text('{"format": "labelbot-object-map", "objects": [')
    else:
        data = json.loads(path.read_text())
        data["objects"][1]["dimensions_m"] = "big"
        path.write_text(json.dumps(data))
    damaged = path.read_bytes()
    second = KnownObjects(str(tmp_path), "robot", "default")       # a restart on the damaged file
    kept = sorted(tmp_path.glob("objects-robot-default.damaged-*.json"))
    assert len(kept) == 1 and kept[0].read_bytes() == damaged      # kept aside, byte for byte
    assert second.problem and kept[0].name in second.problem
    assert second.status()["object_map_problem"] == second.problem
    assert any(kept[0].name in r.getMessage() for r in caplog.records if r.levelname == "ERROR")
    carried = ["mug"] if damage == "one bad entry" else []
    assert [o.id for o in second.map] == carried                   # the readable objects go on
    second.teach(_obj("lamp", 4.0))
    third = KnownObjects(str(tmp_path), "robot", "default")        # the next restart
    assert [o.id for o in third.map] == carried + ["lamp"]         # what the last run taught is there
    assert third.problem is None
    assert len(list(tmp_path.glob("objects-robot-default.damaged-*.json"))) == 1


def test_the_cli_on_a_damaged_map_says_so_and_changes_nothing(tmp_path):
    path = map_path(tmp_path, "robot", "default")
    path.write_text("not json")
    for args in ([], ["rename", "mug", "cup"], ["remove", "mug"]):
        r = _objects("--root", tmp_path, *args)
        assert r.returncode == 2 and "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "is damaged" in r.stderr
    assert path.read_text() == "not json"


def test_a_running_service_shows_the_cli_s_rename(tmp_path):
    """`labelbot run` as a process holds the map; `objects rename` and `remove` beside it; `ctl status`
    shows the new text at once and the file keeps it."""
    import uuid

    import service_util as svc_util

    from labelbot.wire.bus import free_port
    robot = f"m{uuid.uuid4().hex[:8]}"
    root = tmp_path / "data"
    m = ObjectMap(map_path(root, robot, "default"), robot, "default")
    m.add("storage box", "", "", np.array([0.4, 0.3, 0.3]), np.eye(4))
    m.add("lamp", "", "", np.array([0.2, 0.2, 0.5]), np.eye(4))
    cfg = svc_util.replay_config(tmp_path, pathlib.Path(__file__).resolve().parents[1] / "data", robot, free_port())
    proc, env = svc_util.start(cfg, tmp_path, output=False)
    try:
        svc_util.wait_status(env, robot, lambda s: len(s.get("known_objects", [])) == 2, timeout_s=90)
        assert _objects("--root", root, "--robot", robot, "rename", "storage_box", "blue box").returncode == 0
        assert _objects("--root", root, "--robot", robot, "remove", "lamp").returncode == 0
        status = svc_util.wait_status(env, robot, lambda s: len(s.get("known_objects", [])) == 1, timeout_s=30)
        assert status["known_objects"] == [{"id": "storage_box", "name": "blue box"}]
    finally:
        proc.terminate()
        proc.wait(timeout=30)
    data = json.loads(map_path(root, robot, "default").read_text())
    assert [(o["id"], o["name"]) for o in data["objects"]] == [("storage_box", "blue box")]
