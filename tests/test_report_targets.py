"""The demo report of a room: each taught object's pointing error against its own target's truth
(sim_truth.json ``labels``), none for a scan of known objects, the sessions' targets in order."""
from __future__ import annotations

import dataclasses

import numpy as np
import scene_util as su

from labelbot.service.dataset.session import SessionWriter
from labelbot.service.demo.report import evaluate_sessions, format_report, session_targets
from labelbot.wire.spatial import apply_T

INTR = su.intrinsics(160, 120, 130.0)


def _truth_of(obj, offset_m=0.0):
    world = {k: (apply_T(obj.T_world_camera_at_label, np.asarray(v)[None])[0] + offset_m).tolist()
             for k, v in obj.feature_points_camera.items()}
    return {"T_world_camera": obj.T_world_camera_at_label.tolist(), "feature_points_world": world}


def test_pointing_is_measured_per_target_and_not_for_a_scan_of_known_objects(tmp_path):
    bin_, cab = su.box_on_floor("storage_bin", [0.46, 0.34, 0.3], 2.0, 0.0, 0.0), \
        su.box_on_floor("cabinet", [0.6, 0.42, 0.8], 3.0, 1.5, 0.3)
    known = [dataclasses.replace(o, feature_points_camera={}, T_world_camera_at_label=np.eye(4)) for o in (bin_, cab)]
    folders = []
    for sid, objects, teaches in (("s1-bin", [bin_], True), ("s2-cabinet", [cab, known[0]], True),
                                  ("s3-known", known, False)):
        with SessionWriter(tmp_path, INTR, objects, session_id=sid, teaches=teaches):
            pass
        folders.append(tmp_path / sid)
    assert session_targets(folders, ["storage_bin", "cabinet"]) == ["storage_bin", "cabinet", None]
    truth = {"target": "storage_bin", "views": [],
             "objects": [{"name": o.name, "T_world_object": o.T_world_object.tolist(),
                          "dimensions_m": o.dimensions_m.tolist()} for o in (bin_, cab)],
             "label": _truth_of(bin_),
             "labels": {"storage_bin": _truth_of(bin_), "cabinet": _truth_of(cab, offset_m=0.01)}}
    report = evaluate_sessions(folders, truth, session_targets(folders, ["storage_bin", "cabinet"]))
    by = {o["true_name"]: o for o in report["objects"]}
    assert by["storage_bin"]["pointing_error_m"]["mean_norm_m"] < 1e-6
    # the cabinet against its own truth (moved 1 cm on each axis here), not the storage bin's
    assert abs(by["cabinet"]["pointing_error_m"]["mean_norm_m"] - np.sqrt(3) * 0.01) < 1e-4
    assert format_report(report).count("pointing error") == 2
