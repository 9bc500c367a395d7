"""SLAM lost during a save and during a drive, in the simulated world over real zenoh: the scan
carries on where it was (the goal in flight is sent again, the capture is taken again at the halt)
and every view is taken at a planned stop with a valid pose. Before, a loss in a save ended in
'timeout in scan' with 1 of 3 views, and a loss mid-drive saved a view where the robot had stopped
(the object out of frame)."""
from __future__ import annotations

import json

import pytest

from labelbot.service.demo.run import run_demo

FAST = {"camera": {"resolution_scale": 0.5}}


# the tiny scene, seed 0: the first save (the labeling spot) runs 20.7-23.4 s of simulated time
# while the base already drives to stop 1 (reached ~28.9 s)
@pytest.mark.parametrize("lost", [(21.0, 22.5), (25.0, 26.5)], ids=["in-a-save", "mid-drive"])
def test_scan_carries_on_after_slam_was_lost(tmp_path, lost):
    result = run_demo("tiny", plan="list", seed=0, out_dir=tmp_path, progress=None, max_sim_s=150,
                      overrides={**FAST, "slam": {"lost_between": list(lost)}}, teach="corners")
    states = [e["state"] for e in result.events]
    assert "paused" in states                    # the loss was seen
    assert result.views == 3 and states[-1] == "done"
    for view in result.report["objects"][0]["views"]:
        assert view["visibility"] > 0.5 and view["iou_2d"] > 0.6, view   # taken at a planned stop
    summary = json.loads((result.session_dir / "scan.json").read_text())
    assert (summary["views_planned"], summary["views_saved"], summary["views_lost"]) == (3, 3, 0)
