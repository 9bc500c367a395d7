"""The object map: one JSON file per robot and SLAM map, atomic, edited by `labelbot objects`, and
read again by `labelbot run` after a restart (real processes, the replay example's drivers)."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys

import numpy as np
import pytest

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.objects_map import ObjectMap, map_path
from labelbot.wire.bus import free_port

BIN = pathlib.Path(sys.executable).with_name("labelbot")


def _T(x: float, y: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, 0.2]
    return T


def test_add_replace_rename_remove_survive_a_reload(tmp_path):
    m = ObjectMap.open(tmp_path, "rb1", "lab")
    a = m.add("storage box", "park", "room 104", [0.4, 0.3, 0.28], _T(1, 1), session="s1")
    b = m.add("Storage Box", "kim", "", [0.5, 0.3, 0.2], _T(2, 1), session="s2")   # keep both: a new id
    assert (a.id, b.id) == ("storage_box", "storage_box-2")
    assert [o.id for o in m.named("storage_box")] == ["storage_box", "storage_box-2"]
    m.add("storage box", "park", "", [0.41, 0.3, 0.28], _T(1.1, 1), session="s3", replace="storage_box")
    m.rename("storage_box-2", "tool box", place="shelf")
    again = ObjectMap.load(map_path(tmp_path, "rb1", "lab"))
    assert [(o.id, o.name) for o in again] == [("storage_box", "storage box"), ("storage_box-2", "tool box")]
    first = again.get("storage_box")
    assert first.session == "s3" and [h["what"] for h in first.history] == ["taught", "replaced"]
    assert first.history[1]["previous"]["session"] == "s1"
    np.testing.assert_allclose(first.T_world_object[:3, 3], [1.1, 1, 0.2])
    again.remove("storage_box")
    assert [o.id for o in ObjectMap.load(again.path)] == ["storage_box-2"]
    assert not list(tmp_path.glob(".tmp-*")), "atomic writes leave no temp files"
    with pytest.raises(KeyError, match="no object with id 'nope'"):
        again.get("nope")


def test_maps_are_per_robot_and_map_and_a_damaged_one_is_one_error(tmp_path):
    ObjectMap.open(tmp_path, "rb1", "lab").add("cup", "", "", [0.1, 0.1, 0.1], _T(0, 0))
    assert len(ObjectMap.open(tmp_path, "rb1", "kitchen")) == 0
    assert len(ObjectMap.open(tmp_path, "rb2", "lab")) == 0
    path = map_path(tmp_path, "rb1", "lab")
    path.write_text('{"format": "labelbot-object-map", "version": 1, "objects": [{"id": "x"}]}')
    with pytest.raises(DatasetError, match=r"objects\[0\]\.name"):
        ObjectMap.load(path)


def _cli(env, *args):
    return subprocess.run([str(BIN), "objects", *args], env=env, capture_output=True, text=True, timeout=60)


def test_objects_cli_lists_edits_and_refuses_bad_input(tmp_path):
    ObjectMap.open(tmp_path, "robot", "default").add("red mug", "anna", "kitchen", [0.1, 0.1, 0.12], _T(1, 2))
    env = dict(os.environ)
    out = _cli(env, "--root", str(tmp_path), "--json")
    assert out.returncode == 0, out.stderr
    assert [o["id"] for o in json.loads(out.stdout)["objects"]] == ["red_mug"]
    assert "red_mug" in _cli(env, "--root", str(tmp_path)).stdout
    assert _cli(env, "--root", str(tmp_path), "rename", "red_mug", "blue mug").returncode == 0
    assert json.loads(_cli(env, "--root", str(tmp_path), "--json").stdout)["objects"][0]["name"] == "blue mug"
    missing = _cli(env, "--root", str(tmp_path), "remove", "nope")
    assert missing.returncode == 1 and missing.stderr.count("\n") == 1 and "no object with id 'nope'" in missing.stderr
    assert _cli(env, "--root", str(tmp_path), "remove").returncode == 2
    assert _cli(env, "--root", str(tmp_path), "remove", "red_mug").returncode == 0
    assert json.loads(_cli(env, "--root", str(tmp_path), "--json").stdout)["objects"] == []
    map_path(tmp_path, "robot", "default").write_text("{not json")
    bad = _cli(env, "--root", str(tmp_path))
    assert bad.returncode == 2 and "not valid JSON" in bad.stderr and bad.stderr.count("\n") == 1


def test_the_object_map_survives_a_restart_of_labelbot_run(tmp_path, data_dir):
    """`labelbot run` reads the map when it starts: an object in it is known (status), an edit made
    with `labelbot objects` while it is stopped is what the next run knows."""
    from service_util import wait_status
    root = tmp_path / "data"
    ObjectMap.open(root, f"t{os.getpid()}", "lab").add("storage box", "park", "room 104", [0.4, 0.3, 0.28], _T(1, 1))
    robot = f"t{os.getpid()}"
    cfg = tmp_path / "labelbot.toml"
    example = (pathlib.Path(__file__).parents[1] / "deploy" / "examples" / "replay.toml").read_text()
    example = example.replace('name = "robot"', f'name = "{robot}"').replace(
        "port = 7447", f"port = {free_port()}").replace(
        'folder = "tests/data/rgbd_slambook2"', f'folder = "{(data_dir / "rgbd_slambook2").as_posix()}"').replace(
        'root = "labelbot-data"', f'root = "{root.as_posix()}"\nmap = "lab"')
    cfg.write_text(example)
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))

    def one_run() -> list[dict]:
        proc = subprocess.Popen([str(BIN), "run", "--config", str(cfg)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
        try:
            st = wait_status(env, robot, lambda s: "known_objects" in s)
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.wait(timeout=60)
        assert proc.returncode == 0, proc.stdout.read() if proc.stdout else ""
        return st["known_objects"]

    assert one_run() == [{"id": "storage_box", "name": "storage box"}]
    out = subprocess.run([str(BIN), "objects", "--config", str(cfg), "rename", "storage_box", "blue box"],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert one_run() == [{"id": "storage_box", "name": "blue box"}]
