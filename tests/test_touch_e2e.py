"""One touch per object through the whole product: `labelbot demo`'s default ([dialog] teach = "touch")
on the simulated robot, the real service over zenoh, checked against sim_truth.json."""
from __future__ import annotations

import json

import numpy as np
import pytest

from labelbot.service.dataset.session import load_session
from labelbot.service.demo.run import run_demo

HALF = {"camera": {"resolution_scale": 0.5}}


def states(result) -> list[str]:
    return [e["state"] for e in result.events]


def seconds(result, a: str, b: tuple[str, ...]) -> float:
    """Simulated seconds from the first entry of state ``a`` to the first of ``b`` after it."""
    t_a = next(e["sim_s"] for e in result.events if e["state"] == a)
    return next(e["sim_s"] for e in result.events if e["state"] in b and e["sim_s"] >= t_a) - t_a


def until_scan(seen: list[str]) -> list[str]:
    """The states before the scan began (its first view is saved at once: "scan" may not be seen)."""
    return seen[:min(seen.index(s) for s in ("scan", "save") if s in seen)]


def test_one_touch_and_a_thumb_up_teach_the_box(tmp_path):
    result = run_demo("tiny", seed=0, out_dir=tmp_path, overrides=HALF, progress=None, max_sim_s=200)
    seen = states(result)
    assert until_scan(seen) == ["idle", "touch", "proposing", "proposal", "more"]   # the label completes in idle
    assert "P0" not in seen
    # the person's time from the name's end (the touch prompt) to the scan's start
    assert seconds(result, "touch", ("scan", "save")) <= 12.0
    session = load_session(result.session_dir)
    obj = session.taught
    assert obj is not None
    details = json.loads((result.session_dir / "objects" / f"{obj.id}.json").read_text())
    assert details["taught_by"] == "touch" and details["proposal"]["confidence"] >= 0.5
    truth = json.loads((tmp_path / "sim_truth.json").read_text())
    answers = truth["labels"]["box"]["answers"]
    assert [a["accepted"] for a in answers] == [True] and answers[0]["iou_2d"] >= 0.8
    views = result.report["objects"][0]["views"]
    assert np.median([v["iou_2d"] for v in views]) >= 0.9
    assert np.median([v["corner_error_m"] for v in views]) <= 0.02
    np.testing.assert_allclose(obj.dimensions_m, [0.40, 0.30, 0.25], atol=0.03)


def test_a_box_the_person_does_not_accept_brings_the_corners(tmp_path):
    """The person accepts nothing (2D IoU 1.0 or more, never): each proposal is answered with a fist,
    and the service then asks for the six corners; the session is taught by them."""
    result = run_demo("tiny", seed=0, out_dir=tmp_path, overrides={**HALF, "person": {"touch_accept_iou": 1.0}},
                      progress=None, max_sim_s=300)
    seen = states(result)
    first = seen.index("proposal")
    assert seen[first + 1] == "P0"                      # the service asks for the corners at once
    assert seen[first + 1:first + 7] == ["P0", "P1", "P2", "P3", "Aux1", "Aux2"]
    # (the 3 degree check may send the person round the six points again: "rejected", then P0 ...)
    assert "save" in seen and seen.index("more") > first + 6
    obj = load_session(result.session_dir).taught
    assert obj is not None
    details = json.loads((result.session_dir / "objects" / f"{obj.id}.json").read_text())
    assert "taught_by" not in details                  # the six points' box, not the proposal's
    truth = json.loads((tmp_path / "sim_truth.json").read_text())
    answers = truth["labels"]["box"]["answers"]
    assert answers and not any(a["accepted"] for a in answers)


@pytest.mark.slow
def test_two_objects_on_one_table_in_one_go_and_one_scan(tmp_path):
    """room_objects: the storage bin and the cabinet, each named and touched, accepted, then one scan
    (stops around both) whose every view labels both."""
    result = run_demo("room_objects", seed=0, out_dir=tmp_path, overrides={"noise": False}, progress=None,
                      max_sim_s=400)
    seen = states(result)
    assert "save" in seen and seen.count("more") == 2 and "P0" not in seen
    assert len(result.report.get("sessions", [result.session_dir])) == 1
    session = load_session(result.session_dir)
    assert sorted(o.id for o in session.objects) == ["cabinet", "storage_bin"]
    names = {o["true_name"]: o for o in result.report["objects"]}
    assert set(names) == {"storage_bin", "cabinet"}
    for o in names.values():
        assert np.median([v["iou_2d"] for v in o["views"]]) >= 0.85, o["true_name"]
