"""A scan of known objects with no object taught: `labelbot ctl scan [--objects ID ...]` against a real
`labelbot run` process, and the simulated room end to end (the person's idle gesture, real zenoh),
its views checked against the simulator's truth."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import service_util as su

from labelbot.service.dataset.objects_map import ObjectMap
from labelbot.service.dataset.session import load_session
from labelbot.wire.bus import free_port
from labelbot.wire.instances import demo_robot_name

BIN = pathlib.Path(sys.executable).with_name("labelbot")


@pytest.fixture()
def running(tmp_path, data_dir):
    """`labelbot run` (replayed frames, no base) that knows two objects."""
    robot = f"k{os.getpid()}"
    known = ObjectMap.open(tmp_path / "data", robot, "default")
    for name, x in (("storage bin", 1.0), ("cabinet", 3.0)):
        T = np.eye(4)
        T[:3, 3] = [x, 0.0, 0.2]
        known.add(name, "park", "", np.array([0.4, 0.3, 0.4]), T)
    cfg = su.replay_config(tmp_path, data_dir, robot, free_port())
    proc, env = su.start(cfg, tmp_path, output=False)
    yield proc, robot, env, tmp_path / "data"
    if proc.poll() is None:
        su.ctl(env, robot, "shutdown")
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def test_ctl_scan_of_known_objects_refuses_unknown_ids_in_one_line(running):
    proc, robot, env, root = running
    st = su.wait_status(env, robot, lambda s: s["state"] == "idle" and s.get("known_objects"))
    assert [o["id"] for o in st["known_objects"]] == ["storage_bin", "cabinet"]
    rc, out, err = su.ctl(env, robot, "scan", "--objects", "cabinet", "sofa")
    assert (rc, out) == (1, "")
    assert err.strip().splitlines() == ["labelbot ctl: scan refused: no known object sofa (known: storage_bin, cabinet)"]
    rc, out, err = su.ctl(env, robot, "scan", "--objects", "sofa", "--json")
    assert rc == 1 and json.loads(out)["exit_code"] == 1
    rc, _, err = su.ctl(env, robot, "abort", "--objects", "cabinet")
    assert rc == 2 and "--objects is for scan" in err
    # known ids: the scan starts; this robot has no base ([base] driver = "none"), so it stops with the
    # reason, nothing scanned
    rc, out, err = su.ctl(env, robot, "scan", "--objects", "cabinet")
    assert rc == 0, err
    st = su.wait_status(env, robot, lambda s: "drives the base" in (s.get("last_error") or ""))
    assert st["state"] == "idle" and "this robot has none ([base] driver)" in st["last_error"]
    assert not [p for p in root.iterdir() if p.name.endswith("known_objects")]


def test_ctl_scan_with_an_empty_object_map_is_refused_before_it_asks():
    from labelbot.service.commands.ctl import Refused, _check_scan
    with pytest.raises(Refused, match=r"^the robot knows no objects yet: teach one first \(state idle\)$"):
        _check_scan({"state": "idle", "known_objects": []})
    with pytest.raises(Refused, match="starts from idle, not in state ready"):
        _check_scan({"state": "ready", "known_objects": [{"id": "a"}]}, ("a",))
    _check_scan({"state": "ready", "known_objects": []})          # the taught box: as before
    _check_scan({"state": "idle", "known_objects": [{"id": "a", "name": "A"}]}, ("a",))


def _shown(view: dict) -> float:
    return (view["true_visibility"] or 0.0) * (1.0 - view["true_truncation"])


def _footprint_distance(xy, truth_object) -> float:
    """Distance on the floor from xy to the true box's footprint, by dense sampling of its outline."""
    T = np.asarray(truth_object["T_world_object"], float)
    half = np.asarray(truth_object["dimensions_m"], float)[:2] / 2
    s = np.linspace(-1.0, 1.0, 401)
    outline = np.concatenate([np.column_stack([s * half[0], np.full_like(s, sign * half[1])]) for sign in (-1, 1)]
                             + [np.column_stack([np.full_like(s, sign * half[0]), s * half[1]]) for sign in (-1, 1)])
    world = outline @ T[:2, :2].T + T[:2, 3]
    local = np.linalg.solve(T[:2, :2], np.asarray(xy, float) - T[:2, 3])
    if np.all(np.abs(local) <= half):
        return 0.0
    return float(np.min(np.linalg.norm(world - np.asarray(xy, float), axis=1)))


def test_the_person_asks_for_a_scan_of_the_known_room_and_its_views_match_the_truth(tmp_path):
    """room_objects, the robot given the five objects (their true boxes in the object map): the person's
    right thumb up with the held left fist in idle scans them all, one stop each, no object taught."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.service.demo.run import run_demo
    robot = demo_robot_name()                        # the demo's robot: its object map
    known = ObjectMap.open(tmp_path, robot, "default")
    for o in Scene.load("room_objects").object_truths():
        known.add(o.name, "park", "room 104", o.dimensions_m, o.T_world_object)
    result = run_demo("room_objects", plan="list", seed=0, out_dir=tmp_path, progress=None, max_sim_s=200, robot=robot,
                      overrides={"noise": False, "person": {"teach": False, "then_scan_known": True}},
                      config={"scan": {"known_count": 1, "clearance_m": 0.35}}, teach="corners")
    states = [e["state"] for e in result.events]
    assert states[:2] == ["idle", "scan"] and "name" not in states and states[-1] == "done"
    session = load_session(result.session_dir)
    assert session.index["taught"] is None and session.taught is None
    assert [o.id for o in session.objects] == [o.id for o in known]
    assert all(not o.feature_points_camera for o in session.objects)
    scan = json.loads((result.session_dir / "scan.json").read_text())
    assert scan["known_objects_scan"] and scan["finished"] and scan["views_planned"] == 5
    assert len(session.views) == 5 == result.views
    truth = json.loads((tmp_path / "sim_truth.json").read_text())
    for x, y, _ in scan["stops"]:
        assert 0.35 <= x <= 4.0 - 0.35 and 0.35 <= y <= 3.6 - 0.35
        for o in truth["objects"]:
            assert _footprint_distance((x, y), o) > 0.35, (x, y, o["name"])
    report = result.report
    assert report["hidden_labeled"] == []
    seen = {o["true_name"] for o in report["objects"]}
    assert seen == {"storage_bin", "cabinet", "table", "tea_box", "crate"}
    for o in report["objects"]:
        assert o["pointing_error_m"] is None            # nobody pointed
        good = [v for v in o["views"] if _shown(v) >= 0.5]
        assert good, o["true_name"]
        assert min(v["iou_2d"] for v in good) > 0.9, o["true_name"]
    assert "pointing error" not in result.text


def test_after_teaching_the_person_asks_for_a_scan_of_what_the_robot_now_knows(tmp_path):
    """tiny: the box is taught (3 views), then the person comes back and asks with the idle gesture;
    the robot plans two stops around the box from its last stop and labels it there."""
    from labelbot.service.demo.run import run_demo
    result = run_demo("tiny", plan="list", seed=1, out_dir=tmp_path, progress=None, max_sim_s=300,
                      overrides={"camera": {"resolution_scale": 0.5}, "noise": False,
                                 "person": {"then_scan_known": True}},
                      config={"scan": {"known_count": 2}}, teach="corners")
    report = result.report
    first, second = (load_session(p) for p in report["sessions"])
    assert first.taught is not None and first.taught.id == "box" and len(first.views) == 3
    assert second.taught is None and [o.id for o in second.objects] == ["box"] and len(second.views) == 2
    assert result.session_dir == second.path
    (box,) = report["objects"]
    assert box["pointing_error_m"]["mean_norm_m"] < 0.015         # from the session that taught it
    known_views = [v for v in box["views"] if v["session"] == second.path.name]
    assert len(known_views) == 2 and min(v["iou_2d"] for v in known_views) > 0.9
    truth = json.loads((tmp_path / "sim_truth.json").read_text())
    for x, y, _ in json.loads((second.path / "scan.json").read_text())["stops"]:
        assert _footprint_distance((x, y), truth["objects"][0]) > 0.35


def test_one_rule_says_when_a_scan_may_start():
    """The dialog, the service's remote control and `ctl scan` all ask dialogs.scanning.scan_refusal."""
    from labelbot.dialogs.scanning import scan_refusal
    assert scan_refusal("ready", [], ()) is None and scan_refusal("idle", ["a", "b"], ()) is None
    assert scan_refusal("idle", ["a"], ("a",)) is None
    assert scan_refusal("idle", [], ()).kind == "no_objects"
    r = scan_refusal("idle", ["a"], ("z", "a"))
    assert (r.kind, r.ids) == ("unknown", ("z",)) and r.spoken() == "I know no object z (I know a)."
    assert scan_refusal("ready", ["a"], ("a",)).kind == "not_idle"
    assert [scan_refusal(s, ["a"]).kind for s in ("scan", "save", "paused", "P2", "name")] == \
        ["running", "running", "paused", "no_box", "no_box"]
