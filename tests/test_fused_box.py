"""The final box of a saved session (service/dataset/fused_box.py): a real session written by
SessionWriter from ray-cast views (tests/scene_util), labeled with a taught box 1-2 cm off."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scene_util as su

from labelbot.service.dataset.fused_box import fused_final_box
from labelbot.service.dataset.labeling import label_view
from labelbot.service.dataset.session import DatasetError, SessionWriter, load_session
from labelbot.service.geometry.cuboid import Cuboid, box_corners
from labelbot.service.geometry.evaluation import corner_errors
from labelbot.wire.spatial import apply_T, invert_T, make_T, rot_z

INTR = su.intrinsics(320, 240, 260.0)


def _session(tmp_path, records: dict[str, str | dict] | None = None):
    truth = su.box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    T_taught = truth.T_world_object @ make_T(rot_z(np.radians(2.0)), [0.012, -0.009, -0.005])
    taught = dataclasses.replace(truth, cuboid_world=Cuboid(np.array([0.42, 0.30, 0.29]), T_taught, "default"))
    poses = []
    with SessionWriter(tmp_path, INTR, [taught], session_id="s") as w:
        for k, ang in enumerate(np.radians([0.0, 90.0, 180.0, 270.0])):
            T_wc = su.camera_pose(1.0 - 1.4 * np.cos(ang), 0.5 - 1.4 * np.sin(ang), 1.0, ang, 0.5)
            frame = su.render([truth], T_wc, INTR, stamp_ns=k)
            vid = w.write_view(frame, T_wc, label_view([taught], frame, T_wc))
            if records:
                rec = records.get(vid, "refined")
                w.record_refinement("crate", vid, rec if isinstance(rec, dict) else {"used": rec, "reason": ""}, T_wc)
            poses.append(T_wc)
    return load_session(tmp_path / "s"), truth, taught, poses


def _err(T_wc, T_wo, dims, truth) -> float:
    est = apply_T(invert_T(T_wc) @ T_wo, box_corners(np.eye(4), dims))
    true = apply_T(invert_T(T_wc) @ truth.T_world_object, box_corners(np.eye(4), truth.dimensions_m))
    return float(np.mean(corner_errors(est, true)))


def test_the_saved_views_give_the_true_box(tmp_path):
    session, truth, taught, poses = _session(tmp_path)
    final = fused_final_box(session, "crate")
    assert final.view_ids == ["000001", "000002", "000003", "000004"] and final.skipped == {}
    assert np.allclose(final.dimensions_m, truth.dimensions_m, atol=0.004), final.dimensions_m
    for T_wc in poses:
        assert _err(T_wc, taught.T_world_object, taught.dimensions_m, truth) > 0.01
        assert _err(T_wc, final.T_world_object_for(taught.T_world_object), final.dimensions_m, truth) < 0.004
    assert final.outline is not None and final.outline.outlines == {}   # a large box: the depth decides


def test_views_at_the_slam_pose_are_left_out(tmp_path):
    session, truth, _, _ = _session(tmp_path, {"000001": "reference", "000003": "slam"})
    final = fused_final_box(session, "crate")
    assert final.view_ids == ["000001", "000002", "000004"] and set(final.skipped) == {"000003"}
    assert np.allclose(final.dimensions_m, truth.dimensions_m, atol=0.005)


def test_records_given_by_the_caller_decide_which_views_are_trusted(tmp_path):
    # the session's file says view 3 was refined (as a later revision might); the caller reading the
    # scan's labels passes the scan's records, which kept view 3 at its SLAM pose
    session, truth, _, _ = _session(tmp_path, {"000001": "reference"})
    scan = {"000001": {"used": "reference"}, "000002": {"used": "refined"}, "000003": {"used": "slam", "reason": "x"},
            "000004": {"used": "refined"}}
    assert fused_final_box(session, "crate").view_ids == ["000001", "000002", "000003", "000004"]
    final = fused_final_box(session, "crate", records=scan)
    assert final.view_ids == ["000001", "000002", "000004"] and set(final.skipped) == {"000003"}


def test_a_view_kept_at_slam_along_a_face_normal_gives_that_face_no_points(tmp_path):
    # the records say views 2-4 were kept at the SLAM pose along the box's length (world direction
    # of its x axis): the +x / -x faces then come from the labeling view alone, the y faces from all
    yaw = np.radians(22.0)
    weak = {"used": "refined", "reason": "", "weak_xy": [[float(np.cos(yaw)), float(np.sin(yaw))]]}
    session, _, _, _ = _session(tmp_path / "a", {"000001": "reference", "000002": weak, "000003": weak,
                                                 "000004": weak})
    loose = fused_final_box(session, "crate")
    plain, _, _, _ = _session(tmp_path / "b", {"000001": "reference"})
    full = fused_final_box(plain, "crate")
    assert loose.view_ids == full.view_ids == ["000001", "000002", "000003", "000004"]
    assert full.box.snap.faces["+x"] == "points"           # view 3 (opposite the first) sees it
    assert loose.box.snap.faces["+x"] != "points", loose.box.snap.faces
    assert loose.box.snap.faces["+y"] == full.box.snap.faces["+y"] == "points"


def test_views_with_their_own_pose_errors_are_aligned(tmp_path):
    """Each view saved with its own camera pose error (1-1.4 cm, what the refinement leaves): the
    views' points disagree by that much, so one box common to all views is off in each by its
    error; the alignment finds each view's offset from the faces and edges it sees and labels
    each view with the box where its own points put it."""
    truth = su.box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, np.radians(20.0))
    T_taught = truth.T_world_object @ make_T(rot_z(np.radians(2.0)), [0.012, -0.009, -0.005])
    taught = dataclasses.replace(truth, cuboid_world=Cuboid(np.array([0.42, 0.30, 0.29]), T_taught, "default"))
    errors = np.array([[0.0, 0.0, 0.0], [-0.010, 0.008, 0.0], [0.012, 0.006, 0.0], [-0.004, -0.012, 0.0]])
    saved, true_poses = [], []
    with SessionWriter(tmp_path, INTR, [taught], session_id="s") as w:
        for k, (ang, e) in enumerate(zip(np.radians([0.0, 90.0, 180.0, 270.0]), errors)):
            T_wc = su.camera_pose(1.0 - 1.4 * np.cos(ang), 0.5 - 1.4 * np.sin(ang), 1.0, ang, 0.5)
            frame = su.render([truth], T_wc, INTR, stamp_ns=k)
            T_saved = make_T(T_wc[:3, :3], T_wc[:3, 3] + e)
            w.write_view(frame, T_saved, label_view([taught], frame, T_saved))
            saved.append(T_saved)
            true_poses.append(T_wc)
    session = load_session(tmp_path / "s")
    final = fused_final_box(session, "crate")
    assert final.box.alignment is not None and final.box.alignment.reason == ""
    assert np.allclose(final.dimensions_m, truth.dimensions_m, atol=0.005), final.dimensions_m
    true_box = box_corners(np.eye(4), truth.dimensions_m)

    def err(T_saved, T_true, T_wo, dims):
        est = apply_T(invert_T(T_saved) @ T_wo, box_corners(np.eye(4), dims))
        return float(np.mean(corner_errors(est, apply_T(invert_T(T_true) @ truth.T_world_object, true_box))))
    common = [err(Ts, Tt, final.T_world_object_for(taught.T_world_object), final.dimensions_m)
              for Ts, Tt in zip(saved, true_poses)]
    aligned = [err(Ts, Tt, final.T_world_object_for(taught.T_world_object, v.id), final.dimensions_m)
               for Ts, Tt, v in zip(saved, true_poses, session.views)]
    assert max(aligned) < 0.004, aligned
    assert max(common) > 0.008, common       # the box common to all views is off by each view's error
    # each view's offset (on the box's axes) is its error less the views' mean error (the gauge:
    # the views are right on average)
    offsets = np.array(final.box.alignment.offsets_m)[:, :2]
    expected = ((errors - errors.mean(axis=0)) @ truth.T_world_object[:3, :3])[:, :2]
    assert np.allclose(offsets, expected, atol=0.003), (offsets, expected)
    # the service's final refit writes those labels (each view where its offset puts the box)
    from labelbot.service.dataset.final_refit import refit_session
    refit_session(session.path, refine=True)
    after = load_session(session.path)
    for view, T_true in zip(after.views, true_poses):
        [obj] = view.labels()["objects"]
        true = apply_T(invert_T(T_true) @ truth.T_world_object, true_box)
        assert float(np.mean(corner_errors(np.asarray(obj["corners_camera_m"], float), true))) < 0.004
    details = json.loads((session.path / "objects" / "crate.json").read_text())
    assert set(details["final_refit"]["alignment"]["offsets_m"]) == {v.id for v in after.views}


def test_an_unknown_object_is_named(tmp_path):
    session, *_ = _session(tmp_path)
    with pytest.raises(DatasetError, match="no object 'mug'"):
        fused_final_box(session, "mug")


def test_the_final_refit_relabels_the_session_as_one_revision(tmp_path):
    """What the writer does when a scan ends (service/dataset/final_refit.py): the refit box in every
    view's labels and in dataset.json, the scan's labels kept as a revision that --undo restores."""
    from labelbot.service.dataset.final_refit import REASON, refit_session
    from labelbot.service.dataset.revisions import list_revisions, undo_last

    session, truth, taught, poses = _session(tmp_path)
    before = [v.labels() for v in session.views]
    result = refit_session(session.path, refine=False)
    assert result is not None and result.views_used == ("000001", "000002", "000003", "000004")
    assert np.allclose(result.dimensions_after_m, truth.dimensions_m, atol=0.004)
    [rev] = list_revisions(session.path)
    assert rev.reason == REASON and rev.files["dataset.json"] and rev.files["views/000001/labels.json"]
    after = load_session(session.path)
    assert np.allclose(after.objects[0].dimensions_m, result.dimensions_after_m)
    for view, T_wc, old in zip(after.views, poses, before):
        [obj] = view.labels()["objects"]
        corners = np.asarray(obj["corners_camera_m"], float)
        true = apply_T(invert_T(T_wc) @ truth.T_world_object, box_corners(np.eye(4), truth.dimensions_m))
        assert float(np.mean(corner_errors(corners, true))) < 0.004
        assert float(np.mean(corner_errors(np.asarray(old["objects"][0]["corners_camera_m"]), true))) > 0.01
    undo_last(session.path)
    assert [v.labels() for v in load_session(session.path).views] == before


def test_a_scan_of_known_objects_has_nothing_to_refit(tmp_path):
    from labelbot.service.dataset.final_refit import refit_session
    truth = su.box_on_floor("crate", [0.40, 0.30, 0.28], 1.0, 0.5, 0.0)
    with SessionWriter(tmp_path, INTR, [truth], session_id="k", teaches=False) as w:
        T_wc = su.camera_pose(-0.4, 0.5, 1.0, 0.0, 0.5)
        frame = su.render([truth], T_wc, INTR, stamp_ns=1)
        w.write_view(frame, T_wc, label_view([truth], frame, T_wc))
    assert refit_session(tmp_path / "k", refine=False) is None
