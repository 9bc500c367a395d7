"""The scan's plan end to end (`labelbot demo`: the real service over zenoh against the simulator).

Coverage (the default): every planned stop in free space by the simulator's truth, every side face covered,
the grid made of the camera's depth and the robot's published map. A listed stop inside the box: the simulated
base aborts it as Nav2 would, the scan moves on to the next stop, scan.json and the person say so.
"""
from __future__ import annotations

import json

import pytest

from labelbot.drivers.sim.navigation import SimNavigator, room_map
from labelbot.drivers.sim.scene import Scene
from labelbot.wire.instances import demo_robot_name

HALF = {"camera": {"resolution_scale": 0.5}}


@pytest.mark.slow
def test_coverage_sees_every_side_from_safe_stops(tmp_path):
    from labelbot.service.demo.run import run_demo
    result = run_demo("tiny", seed=0, out_dir=tmp_path, overrides=HALF, progress=None, max_sim_s=200)
    assert result.events[-1]["state"] == "done"
    scan = json.loads((result.session_dir / "scan.json").read_text())
    assert scan["plan"] == "coverage" and scan["goals_refused"] == [] and scan["finished"]
    assert "the robot's map" in scan["floor_grid"] and "the camera's depth" in scan["floor_grid"]
    box = scan["coverage"]["objects"]["box"]
    assert box["complete"] and box["sides_covered"] == 4, box
    nav = SimNavigator(room_map(Scene.load("tiny")), 0.25)
    assert scan["stops"] and all(nav.refusal(x, y) is None for x, y, _ in scan["stops"])
    (session,) = result.report["scan"]["sessions"]
    assert session["stops_in_obstacle"] == [] and session["sides_covered_true"] == 4
    assert result.views == len(scan["stops"]) + 1 <= 1 + 8
    assert "faces seen, truth" in result.text


@pytest.mark.slow
def test_a_stop_inside_the_box_is_refused_and_the_scan_moves_on(tmp_path):
    from labelbot.service.demo.run import run_demo
    said: list[str] = []
    stops = [[2.5, 1.5, 180.0], [1.4, 2.4, -35.0]]          # the first in the box itself
    result = run_demo("tiny", plan="list", seed=0, out_dir=tmp_path, progress=said.append, max_sim_s=200,
                      overrides={**HALF, "robot": {"stops": stops}}, publish_map=False)
    assert result.events[-1]["state"] == "done" and result.views == 2 and result.views_lost == 0
    scan = json.loads((result.session_dir / "scan.json").read_text())
    (refused,) = scan["goals_refused"]
    assert refused["stop"] == 1 and refused["reason"].startswith("aborted: ") and "obstacle" in refused["reason"]
    assert scan["saved_stops"] == [0, 2] and scan["views_planned"] == 2
    assert "no map published" in scan["floor_grid"]
    assert any("base refused 1 of 2 stops" in line for line in said), said
    (session,) = result.report["scan"]["sessions"]
    assert session["stops_in_obstacle"] == [1]


@pytest.mark.slow
def test_a_scan_of_known_objects_plans_them_all_at_once(tmp_path):
    """room_objects, the robot given its five objects: one coverage plan over all their faces, every stop
    free by the truth, each object in scan.json's coverage."""
    from labelbot.service.dataset.objects_map import ObjectMap
    from labelbot.service.demo.run import run_demo
    robot = demo_robot_name()                        # the demo's robot: its object map
    known = ObjectMap.open(tmp_path, robot, "default")
    for o in Scene.load("room_objects").object_truths():
        known.add(o.name, "park", "room 104", o.dimensions_m, o.T_world_object)
    result = run_demo("room_objects", seed=0, out_dir=tmp_path, progress=None, max_sim_s=400, robot=robot,
                      overrides={"noise": False, "person": {"teach": False, "then_scan_known": True}})
    assert result.events[-1]["state"] == "done"
    scan = json.loads((result.session_dir / "scan.json").read_text())
    assert scan["plan"] == "coverage" and scan["known_objects_scan"] and scan["goals_refused"] == []
    assert set(scan["coverage"]["objects"]) == {o.id for o in known}
    nav = SimNavigator(room_map(Scene.load("room_objects")), 0.25)
    assert all(nav.refusal(x, y) is None for x, y, _ in scan["stops"])
    covered = {oid: c["sides_covered"] for oid, c in scan["coverage"]["objects"].items()}
    assert covered["storage_bin"] == 4 and sum(covered.values()) >= 12, covered
