"""The demo report's pointing error both ways: against the intended feature points and against where
the simulated finger touched (sim_truth.json ``label.touched_points_world``), the estimator's share."""
from __future__ import annotations

import numpy as np
import scene_util as su

from labelbot.service.dataset.session import SessionWriter
from labelbot.service.demo.report import evaluate_sessions
from labelbot.wire.spatial import apply_T

INTR = su.intrinsics(160, 120, 130.0)


def _world(obj, offset):
    return {k: (apply_T(obj.T_world_camera_at_label, np.asarray(v)[None])[0] + offset).tolist()
            for k, v in obj.feature_points_camera.items()}


def _report(tmp_path, label):
    box = su.box_on_floor("storage_bin", [0.46, 0.34, 0.3], 2.0, 0.0, 0.0)
    with SessionWriter(tmp_path, INTR, [box], session_id="s1", teaches=True):
        pass
    truth = {"target": "storage_bin", "views": [],
             "objects": [{"name": "storage_bin", "T_world_object": box.T_world_object.tolist(),
                          "dimensions_m": box.dimensions_m.tolist()}],
             "label": dict(label(box), T_world_camera=box.T_world_camera_at_label.tolist())}
    return evaluate_sessions([tmp_path / "s1"], truth, ["storage_bin"])["objects"][0]["pointing_error_m"]


def test_the_touched_point_takes_the_persons_own_error_out(tmp_path):
    # the intended corners lie 1 cm along world -x of the registered points, the touched points 5 mm
    # along world -y of them: 1 cm against the corner, 5 mm against the touch
    pe = _report(tmp_path, lambda b: {"feature_points_world": _world(b, [-0.01, 0.0, 0.0]),
                                      "touched_points_world": _world(b, [0.0, -0.005, 0.0])})
    assert pe["touched_n"] == 6
    assert abs(np.linalg.norm(pe["touched_mean_abs_xyz_m"]) - 0.005) < 1e-5
    assert abs(np.linalg.norm(pe["mean_abs_xyz_m"]) - 0.01) < 1e-5    # against the intended corner: 1 cm
    assert abs(pe["mean_norm_m"] - 0.01) < 1e-5


def test_a_truth_without_touched_points_reports_only_the_intended_corner(tmp_path):
    pe = _report(tmp_path, lambda b: {"feature_points_world": _world(b, [0.0, 0.0, 0.0])})
    assert "touched_mean_abs_xyz_m" not in pe
    assert pe["mean_norm_m"] < 1e-6
