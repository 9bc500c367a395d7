"""Continuous capture end to end: `labelbot demo` on the small scene with ``[scan] capture =
"continuous"`` (the real service over zenoh, the simulated base driving slowly, motion blur on):
more views than the halts give, the moving ones marked and posed at their stamps, their labels
within the noise of the truth. Half resolution keeps it short (the geometry is the same)."""
from __future__ import annotations

import json

import numpy as np

from labelbot.service.config.sections import ScanConfig
from labelbot.service.core.capture import SPEED_ALLOWANCE
from labelbot.service.dataset.session import load_session
from labelbot.service.demo.run import run_demo

HALF = {"camera": {"resolution_scale": 0.5}}
SCAN = ScanConfig()
HALTS_VIEWS = 3          # the small scene's halts: the labeling spot + 2 stops (tests/test_demo_e2e.py)


def test_a_continuous_scan_saves_more_views_with_labels_near_the_truth(tmp_path):
    # stall_s: a halt waits (wall clock) for the moving views still being written; a loaded machine is slow
    result = run_demo("tiny", plan="list", seed=0, out_dir=tmp_path, overrides=HALF, progress=None, max_sim_s=300,
                      config={"scan": {"capture": "continuous"}}, stall_s=120, teach="corners")
    scan = json.loads((result.session_dir / "scan.json").read_text())
    assert scan["capture"] == "continuous" and scan["views_lost"] == 0
    assert scan["saved_stops"] == [0, 1, 2]                  # the halts are all still there
    assert result.views == HALTS_VIEWS + scan["views_moving"] and scan["views_moving"] >= 2
    frames = scan["moving_frames"]
    assert frames["taken"] == scan["views_moving"]
    assert frames["considered"] == frames["taken"] + sum(v for k, v in frames.items() if k.startswith("rejected"))

    session = load_session(result.session_dir)
    index = json.loads((result.session_dir / "dataset.json").read_text())
    moving = {v["id"] for v in index["views"] if "capture" in v}
    assert len(moving) == scan["views_moving"]
    for v in index["views"]:
        if v["id"] in moving:
            c = v["capture"]
            assert c["mode"] == "moving" and (c["linear_mps"], c["angular_radps"]) != (0.0, 0.0)
            assert abs(c["linear_mps"]) <= SCAN.capture_speed_mps * SPEED_ALLOWANCE
            assert abs(c["angular_radps"]) <= np.radians(SCAN.capture_yaw_rate_degps) * SPEED_ALLOWANCE
            labels = session.views[[w.id for w in session.views].index(v["id"])].labels()
            assert labels["capture"] == v["capture"]
    obj = result.report["objects"][0]
    iou = {v["id"]: v["iou_2d"] for v in obj["views"]}
    moving_iou = [iou[i] for i in moving if iou.get(i) is not None]
    assert len(moving_iou) == len(moving)
    # the paper's SLAM noise moves boxes by a few cm (test_demo_e2e: mean 2D IoU > 0.75 at the halts)
    assert np.mean(moving_iou) > 0.7
