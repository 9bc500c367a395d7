"""The whole product in the simulated world: `labelbot demo` on the small scene, checked against
sim_truth.json. Noise off must give near-exact labels; with the paper's noise the thresholds are
what that noise honestly allows. Half resolution keeps the suite fast (the geometry is the same)."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from labelbot.service.dataset.session import load_session
from labelbot.service.demo.run import run_demo
from labelbot.wire.instances import demo_robot_name

HALF = {"camera": {"resolution_scale": 0.5}}


def _check_layout(result):
    out = result.out_dir
    truth = json.loads((out / "sim_truth.json").read_text())
    session = load_session(result.session_dir)
    assert [v.id for v in session.views] == [v["id"] for v in truth["views"]]
    truth_views = {v["id"]: v for v in truth["views"]}
    for view in session.views:
        for name in ("color.png", "preview.jpg", "depth.png", "labels.json", "instances.png"):  # cloud: on demand
            assert view.file(name).is_file(), name
        assert (result.session_dir / truth_views[view.id]["instances"]).is_file()
    assert (out / "report.json").is_file() and (out / "report.txt").is_file()
    assert (out / "contact_sheet.jpg").stat().st_size > 10_000
    return truth, session


def test_noise_free_scene_gives_near_exact_labels(tmp_path):
    result = run_demo("tiny", plan="list", seed=1, out_dir=tmp_path, overrides={**HALF, "noise": False},
                      progress=None, teach="corners", max_sim_s=150)
    assert result.views == 3                                   # the labeling spot + 2 stops
    truth, session = _check_layout(result)
    obj = result.report["objects"][0]
    assert (obj["name"], session.objects[0].owner) == ("box", "lab")  # "start box space lab end"
    # the remaining bias is the finger's thickness: the fingertip landmark sits ~1 cm off the contact
    assert np.abs(obj["dimension_error_m"]).max() < 0.012
    assert obj["pointing_error_m"]["mean_norm_m"] < 0.015
    for v in obj["views"]:
        assert v["corner_error_m"] < 0.015
        assert v["iou_3d"] > 0.85
        assert v["iou_2d"] > 0.92
        assert v["slam_error_m"] < 1e-6
    # at each scan stop the robot waits for the base's settle window only: the capture is a frame
    # from that window and the next goal goes out at once (the view is written while it drives)
    wait = result.report["halt_wait_s"]
    assert wait["n"] == 2
    assert wait["settle_s"]["mean"] == pytest.approx(0.5, abs=0.1)
    assert wait["capture_s"]["max"] < 0.1
    assert "robot at a halt, 2 stops" in result.text


def test_paper_noise_scene_gives_labels_within_the_noise(tmp_path):
    result = run_demo("tiny", plan="list", seed=0, out_dir=tmp_path, overrides=HALF,
                      progress=None, teach="corners", max_sim_s=150)
    _check_layout(result)
    obj = result.report["objects"][0]
    # pointing noise 8 mm and Kinect depth noise: the paper reports < 1.5 cm pointing, < 2 cm dimensions
    assert obj["pointing_error_m"]["mean_norm_m"] < 0.03
    # sim_truth.json keeps where the finger touched each confirmed point: off the intended corners by
    # the person's own error, and the estimate nearer the touch than the corner (the estimator's share)
    truth = json.loads((result.out_dir / "sim_truth.json").read_text())["label"]
    touched, intended = truth["touched_points_world"], truth["feature_points_world"]
    assert set(touched) == set(intended)
    assert np.mean([np.linalg.norm(np.subtract(touched[k], intended[k])) for k in touched]) > 0.003
    pe = obj["pointing_error_m"]
    assert pe["touched_n"] == 6 and sum(pe["touched_mean_abs_xyz_m"]) < sum(pe["mean_abs_xyz_m"])
    assert touched["P0"][2] >= intended["P0"][2] - 1e-9        # P0 stands on the floor: not touched below it
    assert np.abs(obj["dimension_error_m"]).max() < 0.03
    # SLAM error of the paper's size moves the boxes by a few cm per view; the per-view refinement
    # against the object's own points takes most of that out
    assert obj["iou_2d"]["mean"] > 0.75
    assert obj["iou_3d"]["mean"] > 0.55
    assert obj["corner_error_m"]["mean"] < 0.06
    # the instance masks against the renderer's true pixels of the object (sim_truth.json names them)
    assert obj["mask_iou"]["n"] == len(obj["views"]) and obj["mask_iou_half_shown"]["median"] >= 0.85


def test_demo_is_deterministic_for_a_seed(tmp_path):
    a = run_demo("tiny", plan="list", seed=3, out_dir=tmp_path / "a", overrides={**HALF, "noise": False},
                      progress=None, teach="corners", max_sim_s=150)
    b = run_demo("tiny", plan="list", seed=3, out_dir=tmp_path / "b", overrides={**HALF, "noise": False},
                      progress=None, teach="corners", max_sim_s=150)
    la = [v["corner_error_m"] for v in a.report["objects"][0]["views"]]
    lb = [v["corner_error_m"] for v in b.report["objects"][0]["views"]]
    # identical up to floating-point summation order (multi-threaded ICP / BLAS)
    np.testing.assert_allclose(la, lb, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.report["objects"][0]["dimensions_m"], b.report["objects"][0]["dimensions_m"],
                               rtol=0, atol=1e-12)


def test_ctl_finds_the_demo_service_without_flags(tmp_path, monkeypatch):
    """Plain `labelbot ctl status` answers from the demo when it is the only service reachable. When other
    services are reachable too (a parallel test's demo, a benchmark), it refuses and lists them, this demo
    among them (exit 5, issue 28); ``--robot`` then picks it."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "run"))
    states = []
    thread = threading.Thread(target=lambda: states.append(
        run_demo("tiny", plan="list", seed=1, out_dir=tmp_path / "out", overrides={**HALF, "noise": False},
                 progress=None, teach="corners", max_sim_s=150)))
    thread.start()
    labelbot = pathlib.Path(sys.executable).with_name("labelbot")
    robot = demo_robot_name()
    seen = None
    last: tuple[int, str] = (0, "")
    flags: list[str] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and thread.is_alive():
        out = subprocess.run([str(labelbot), "ctl", "status", "--json", *flags], capture_output=True, text=True,
                             env=dict(os.environ), timeout=30)
        last = (out.returncode, out.stderr.strip()[-300:])
        if out.returncode == 5 and not flags and f"robot '{robot}'" in out.stderr:
            flags = ["--robot", robot]           # several reachable, this one among them
            continue
        if out.returncode == 0:
            seen = json.loads(out.stdout)
            assert seen["instance"]["robot"] == robot
            if seen["state"] not in ("idle",):
                break
        time.sleep(0.5)
    thread.join(timeout=120)
    assert seen is not None, f"labelbot ctl never reached the demo's service: {last}"
    assert seen["drivers"] == {k: "alive" for k in ("camera", "hands", "speech", "slam", "base")}
    assert states and states[0].views == 3


def _shown(view: dict) -> float:
    """How much of the object the view shows: the renderer's unoccluded share of its in-image pixels
    times the share of its true 2D box inside the image."""
    return (view["true_visibility"] or 0.0) * (1.0 - view["true_truncation"])


def test_two_objects_taught_one_after_another_and_every_known_object_labeled(tmp_path):
    """room_objects: the person teaches the storage bin, then the cabinet from the last scan stop;
    the cabinet's views also label the storage bin (and no truly hidden object), ids stable,
    per-object report with visibility. The scene is at half resolution with four stops (~2 min)."""
    result = run_demo("room_objects", plan="list", seed=0, out_dir=tmp_path, overrides={"noise": False},
                      progress=None, teach="corners", max_sim_s=400)
    report = result.report
    names = {o["true_name"] for o in report["objects"]}
    assert {"storage_bin", "cabinet"} <= names
    assert len(report["sessions"]) == 2 and report["hidden_labeled"] == []
    from labelbot.service.dataset.objects_map import ObjectMap
    known = ObjectMap.open(tmp_path, demo_robot_name(), "default")  # the demo's robot
    assert [o.id for o in known] == ["storage_bin", "cabinet"]
    second = load_session(report["sessions"][1])
    assert [o.id for o in second.objects] == ["cabinet", "storage_bin"]
    truth = json.loads((tmp_path / "sim_truth.json").read_text())
    assert all(len(v["objects"]) == 5 for v in truth["views"])
    for o in report["objects"]:
        good = [v for v in o["views"] if _shown(v) >= 0.5]
        assert good, o["true_name"]
        assert np.median([v["iou_2d"] for v in good]) > 0.85, o["true_name"]
        assert np.median([v["mask_iou"] for v in good]) >= 0.85, o["true_name"]
        assert o["visibility_mae"] is not None and o["visibility_mae"] < 0.15, o["true_name"]


def test_the_simulated_person_answers_a_name_clash_with_replace(tmp_path):
    """tiny, with a 'box' already in the object map (far out of view): the person's right fist,
    confirmed by the left fist, replaces it; the map keeps one box (its id) with the new pose."""
    from labelbot.service.dataset.objects_map import ObjectMap
    known = ObjectMap.open(tmp_path, demo_robot_name(), "default")  # the demo's robot
    far = np.eye(4)
    far[:3, 3] = [30.0, 30.0, 0.1]
    known.add("box", "lab", "", np.array([0.2, 0.2, 0.2]), far)
    result = run_demo("tiny", plan="list", seed=1, out_dir=tmp_path, overrides={**HALF, "noise": False,
                                                                   "person": {"on_clash": "replace"}},
                      progress=None, max_sim_s=200, teach="corners")
    assert "clash" in [e["state"] for e in result.events]
    after = ObjectMap.open(tmp_path, demo_robot_name(), "default")  # the demo's robot
    assert [o.id for o in after] == ["box"]
    assert np.linalg.norm(after.get("box").T_world_object[:3, 3] - far[:3, 3]) > 10.0
    assert [h["what"] for h in after.get("box").history][:2] == ["taught", "replaced"]
