"""`labelbot relabel`: labels from a corrected trajectory, kept revisions and --undo, views outside
the trajectory, a malformed TUM file, and the live relabel from a nav_msgs/Path over zenoh.

The synthetic session: a box taught from a camera pose with SLAM error (so its world box carries
that error), three views rendered from the true camera poses but saved with erroneous SLAM poses.
The true trajectory must then give labels equal to the true projections."""
from __future__ import annotations

import hashlib
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import scene_util as su

from labelbot.service.dataset.relabel import corrections_from_trajectory, relabel_session
from labelbot.service.dataset.revisions import list_revisions, original_file, original_session, undo_last
from labelbot.service.dataset.session import SessionWriter, load_session
from labelbot.service.dataset.trajectory import Trajectory, TrajectoryError, format_tum, parse_tum
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.projection import project_box
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL, apply_T, invert_T, make_T, rot_z

INTR = su.intrinsics()
T_CB_C = make_T(R_CAMERABASE_OPTICAL, [0.0, 0.0, 0.0])   # the default [camera] T_camerabase_camera
STAMPS = [1_000_000_000, 2_000_000_000, 3_000_000_000, 4_000_000_000]   # labeling, then three views


def _error(dx: float, dy: float, yaw_deg: float) -> np.ndarray:
    return make_T(rot_z(np.radians(yaw_deg)), [dx, dy, 0.0])


ERRORS = [_error(0.03, -0.02, 1.0), _error(-0.04, 0.05, -1.5), _error(0.06, 0.01, 2.0), _error(-0.02, -0.06, 0.5)]


def _true_poses() -> list[np.ndarray]:
    return [su.camera_pose(0.5, 0.2, 1.0, 0.0, 0.4), su.camera_pose(0.6, 0.6, 1.0, -0.3, 0.35),
            su.camera_pose(0.7, -0.3, 1.0, 0.3, 0.35), su.camera_pose(0.4, 0.0, 1.1, 0.05, 0.4)]


@pytest.fixture()
def session(tmp_path) -> tuple[pathlib.Path, object]:
    """(session folder, the true object)."""
    import dataclasses

    from labelbot.service.geometry.cuboid import Cuboid
    true_poses = _true_poses()
    truth = su.box_on_floor("Red Cup", [0.3, 0.2, 0.25], 2.0, 0.2, 0.3, T_world_camera_at_label=true_poses[0])
    T_label_slam = ERRORS[0] @ true_poses[0]
    T_wo_saved = T_label_slam @ invert_T(true_poses[0]) @ truth.T_world_object   # fitted at the SLAM pose
    taught = dataclasses.replace(truth, cuboid_world=Cuboid(truth.dimensions_m, T_wo_saved, "default"),
                                 T_world_camera_at_label=T_label_slam,
                                 details={"stamp_ns_at_label": STAMPS[0]})
    with SessionWriter(tmp_path, INTR, [taught], session_id="s") as w:
        for k in (1, 2, 3):
            frame = su.render([truth], true_poses[k], INTR, stamp_ns=STAMPS[k])
            w.write_view(frame, ERRORS[k] @ true_poses[k])
    return tmp_path / "s", truth


def _tum(path: pathlib.Path, stamps, poses, frame="camerabase") -> pathlib.Path:
    to = invert_T(T_CB_C) if frame == "camerabase" else np.eye(4)
    path.write_text("# t x y z qx qy qz qw\n" + format_tum(Trajectory.from_poses(stamps, [T @ to for T in poses])))
    return path


def _relabel(*args):
    return subprocess.run([sys.executable, "-m", "labelbot.service.cli", "relabel", *map(str, args)],
                          capture_output=True, text=True, timeout=120)


def _true_corners(truth, T_world_camera):
    return apply_T(invert_T(T_world_camera) @ truth.T_world_object, box_corners(np.eye(4), truth.dimensions_m))


def _hashes(folder: pathlib.Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "revisions" not in p.parts}


def test_trajectory_interpolates_linearly_and_by_slerp_and_refuses_bad_lines():
    T0, T1 = make_T(rot_z(0.0), [0.0, 0.0, 0.0]), make_T(rot_z(np.radians(90)), [2.0, 0.0, 0.0])
    traj = Trajectory.from_poses([10, 20], [T0, T1])
    mid = traj.at(15)
    np.testing.assert_allclose(mid[:3, 3], [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(mid[:3, :3], rot_z(np.radians(45)), atol=1e-12)
    assert traj.at(9) is None and traj.at(21) is None
    np.testing.assert_allclose(parse_tum(format_tum(traj)).poses, traj.poses, atol=1e-8)
    for text, what in [("1 2 3\n", ":1: expected 8 numbers"),
                       ("0 0 0 0 0 0 0 1\n0.5 0 0 x 0 0 0 1\n", ":2: not a number"),
                       ("# c\n\n1 0 0 0 0 0 0 0\n", ":3: bad quaternion"),
                       ("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n", ":2: the same time"),
                       ("# only a comment\n", "no poses")]:
        with pytest.raises(TrajectoryError, match=what):
            parse_tum(text, "t.tum")


def test_relabel_with_the_true_trajectory_gives_the_true_projections(session, tmp_path):
    folder, truth = session
    saved = [v.labels() for v in load_session(folder).views]
    err = [np.abs(np.asarray(lab["objects"][0]["corners_camera_m"]) - _true_corners(truth, T)).max()
           for lab, T in zip(saved, _true_poses()[1:])]
    assert min(err) > 0.02                      # the SLAM error shows in the saved labels
    tum = _tum(tmp_path / "true.tum", STAMPS, _true_poses())
    out = _relabel(folder, "--trajectory", tum)
    assert out.returncode == 0, out.stderr
    assert "box of red_cup: from its corrected teaching pose (its labeling stamp)" in out.stdout
    for vid in ("000001", "000002", "000003"):
        assert f"view {vid}  red_cup: moved" in out.stdout
    assert "revision 1 keeps the previous labels" in out.stdout
    after = load_session(folder)
    np.testing.assert_allclose(after.objects[0].T_world_object, truth.T_world_object, atol=1e-9)
    for view, T in zip(after.views, _true_poses()[1:]):
        np.testing.assert_allclose(view.T_world_camera, T, atol=1e-9)
        lab = view.labels()["objects"][0]
        true_cam = _true_corners(truth, T)
        np.testing.assert_allclose(lab["corners_camera_m"], true_cam, atol=1e-6)
        np.testing.assert_allclose(lab["box_2d_px"], project_box(true_cam, INTR).box_2d_px, atol=1e-4)
        assert lab["points_in_box"] > 100
    revs = list_revisions(folder)
    assert [r.number for r in revs] == [1] and revs[0].reason.startswith("relabel --trajectory true.tum")
    # the first revision still holds the labels as saved
    orig = original_session(after)
    np.testing.assert_allclose(orig.views[0].labels()["objects"][0]["corners_camera_m"],
                               saved[0]["objects"][0]["corners_camera_m"])
    # relabeling again with the same trajectory changes nothing (the teaching pose is kept corrected)
    again = relabel_session(after, *_fix(after, tum)[:2], refine=False)
    for v in again.views:
        assert all(m.m < 1e-9 for m in v.moves)


def _fix(session, tum):
    from labelbot.service.dataset.trajectory import read_tum
    fix = corrections_from_trajectory(session, read_tum(tum), T_CB_C)
    return fix.poses, fix.boxes, fix


def test_undo_restores_every_file_and_a_second_undo_has_nothing(session, tmp_path):
    folder, _ = session
    first = _hashes(folder)
    tum = _tum(tmp_path / "cam.tum", STAMPS, _true_poses(), frame="camera")
    assert _relabel(folder, "--trajectory", tum, "--frame", "camera").returncode == 0
    changed = _hashes(folder)
    assert changed["dataset.json"] != first["dataset.json"]
    assert changed["views/000002/labels.json"] != first["views/000002/labels.json"]
    assert changed["views/000002/preview.jpg"] != first["views/000002/preview.jpg"]
    assert _relabel(folder, "--trajectory", tum, "--frame", "camera").returncode == 0   # revision 2
    assert [r.number for r in list_revisions(folder)] == [1, 2]
    for rel in ("dataset.json", "views/000002/labels.json"):       # as the scan wrote them
        assert hashlib.sha256(original_file(folder, rel).read_bytes()).hexdigest() == first[rel]
    untouched = next(rel for rel in first if rel.endswith("color.png"))
    assert original_file(folder, untouched) == folder / untouched
    out = _relabel(folder, "--undo")
    assert out.returncode == 0 and "before revision 2" in out.stdout
    assert _hashes(folder) == changed
    assert _relabel(folder, "--undo").returncode == 0
    assert _hashes(folder) == first
    out = _relabel(folder, "--undo")
    assert out.returncode == 1 and "no label revision to undo" in out.stderr
    assert not list(folder.rglob(".tmp-*"))


def test_views_outside_the_trajectory_are_left_alone_and_listed(session, tmp_path):
    folder, truth = session
    first = _hashes(folder)
    tum = _tum(tmp_path / "part.tum", STAMPS[:3], _true_poses()[:3])        # ends before view 000003
    out = _relabel(folder, "--trajectory", tum)
    assert out.returncode == 0, out.stderr
    assert "view 000003: outside the trajectory's time span, left as it is" in out.stdout
    assert "2 views relabeled" in out.stdout and "1 outside" in out.stdout
    now = _hashes(folder)
    for name in ("labels.json", "preview.jpg", "red_cup.ply"):
        assert now[f"views/000003/{name}"] == first[f"views/000003/{name}"]
    lab = load_session(folder).views[1].labels()["objects"][0]
    np.testing.assert_allclose(lab["corners_camera_m"], _true_corners(truth, _true_poses()[2]), atol=1e-6)
    # a trajectory before the session: nothing to do (exit 1), nothing written
    early = _tum(tmp_path / "early.tum", [1, 2], _true_poses()[:2])
    out = _relabel(folder, "--trajectory", early)
    assert out.returncode == 1 and "no view" in out.stderr
    # the teaching stamp outside the trajectory: the box is kept, and said so
    late = _tum(tmp_path / "late.tum", STAMPS[1:], _true_poses()[1:])
    out = _relabel(folder, "--trajectory", late, "--dry-run")
    assert out.returncode == 0 and "box of red_cup: kept: taught at t = 1.000 s" in out.stdout
    assert "dry run, nothing written" in out.stdout


def test_bad_input_is_one_line_and_exit_2(session, tmp_path):
    folder, _ = session
    bad = tmp_path / "bad.tum"
    bad.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n")
    first = _hashes(folder)
    for args, what in [((folder, "--trajectory", bad), f"{bad}:2: expected 8 numbers"),
                       ((tmp_path, "--trajectory", bad), "is not a labelbot session"),
                       ((folder, "--trajectory", tmp_path / "missing.tum"), "cannot read it"),
                       ((folder,), "--trajectory FILE is required")]:
        out = _relabel(*args)
        assert out.returncode == 2, (args, out.stderr)
        assert what in out.stderr and len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert _hashes(folder) == first and not list_revisions(folder)


def test_a_session_open_in_a_writer_is_refused(session, tmp_path):
    folder, _ = session
    tum = _tum(tmp_path / "true.tum", STAMPS, _true_poses())
    with SessionWriter(folder.parent, INTR, [], session_id="s"):
        out = _relabel(folder, "--trajectory", tum)
        assert out.returncode == 1 and "open in another writer" in out.stderr
    assert not list_revisions(folder)
    with pytest.raises(Exception, match="no label revision"):
        undo_last(folder)


def test_live_relabel_from_a_path_over_zenoh(session, tmp_path):
    """Two zenoh sessions on loopback: the service's LiveRelabel and a publisher of nav_msgs/Path."""
    from labelbot.service.adapters.live_relabel import LiveRelabel, LiveRelabelSettings
    from labelbot.service.config.loader import parse_config
    from labelbot.wire.bus import Bus, free_port
    from labelbot.wire.ros_msgs import path_to_cdr
    folder, truth = session
    cfg = parse_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
                        "keys": {"slam_trajectory": "rtabmap/mapPath"}})
    settings = LiveRelabelSettings(folder.parent, T_CB_C, refine=False)
    cb = [T @ invert_T(T_CB_C) for T in _true_poses()]
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0) as robot_bus:
        live = LiveRelabel(service_bus, settings).start()
        try:
            import time
            time.sleep(0.5)      # the subscriber reaches the publisher's session
            # the scan is still running (its writer holds the lock): skipped, untouched
            with SessionWriter(folder.parent, INTR, [], session_id="s"):
                robot_bus.publish("slam_trajectory", path_to_cdr(STAMPS, cb, STAMPS[-1]))
                assert live.wait_idle(1, 30.0)
            assert not list_revisions(folder)
            assert "a writer has it open" in live.outcomes[0].why
            # a correction below the thresholds: left as it is
            saved = [ERRORS[0] @ _true_poses()[0]] + [ERRORS[k] @ _true_poses()[k] for k in (1, 2, 3)]
            robot_bus.publish("slam_trajectory", path_to_cdr(STAMPS, [T @ invert_T(T_CB_C) for T in saved], 5))
            assert live.wait_idle(2, 30.0)
            assert not list_revisions(folder) and "left as is" in live.outcomes[0].why
            # the session has finished: relabeled in the background
            robot_bus.publish("slam_trajectory", path_to_cdr(STAMPS, cb, STAMPS[-1]))
            assert live.wait_idle(3, 60.0)
            assert live.outcomes[0].relabeled and live.outcomes[0].revision == 1
        finally:
            live.stop()
    revs = list_revisions(folder)
    assert len(revs) == 1 and revs[0].reason.startswith("live: corrected trajectory (4 poses")
    for view, T in zip(load_session(folder).views, _true_poses()[1:]):
        np.testing.assert_allclose(view.labels()["objects"][0]["corners_camera_m"], _true_corners(truth, T),
                                   atol=1e-6)
    json.loads((folder / "dataset.json").read_text())


def test_a_live_relabel_with_refinement_refits_the_taught_box_again(session):
    """With refinement and [geometry] final_refit on, a teaching session relabeled from a corrected
    trajectory is refit from its relabeled views (the box and each view's alignment, as at the scan's
    end) as a second revision; --undo of that gives back the relabel's labels."""
    from labelbot.service.adapters.live_relabel import LiveRelabel, LiveRelabelSettings
    from labelbot.service.dataset.trajectory import Trajectory
    folder, truth = session
    traj = Trajectory.from_poses(STAMPS, [T @ invert_T(T_CB_C) for T in _true_poses()])
    outcome = LiveRelabel(None, LiveRelabelSettings(folder.parent, T_CB_C)).relabel_one(folder, traj)
    assert outcome is not None and outcome.relabeled and outcome.revision == 1
    assert "; refit as revision 2" in outcome.why, outcome.why
    revs = list_revisions(folder)
    assert [r.number for r in revs] == [1, 2] and revs[1].reason.startswith("final refit")
    details = json.loads((folder / "objects" / f"{load_session(folder).objects[0].id}.json").read_text())
    assert details["final_refit"]["alignment"] is not None
    for view, T in zip(load_session(folder).views, _true_poses()[1:]):
        corners = np.asarray(view.labels()["objects"][0]["corners_camera_m"], float)
        assert float(np.mean(np.linalg.norm(corners - _true_corners(truth, T), axis=1))) < 0.01
    # without final_refit: the relabel alone
    undo_last(folder)
    undo_last(folder)
    plain = LiveRelabel(None, LiveRelabelSettings(folder.parent, T_CB_C, final_refit=False)).relabel_one(folder, traj)
    assert plain is not None and "refit" not in plain.why and len(list_revisions(folder)) == 1


def test_demo_relabels_with_the_sims_true_trajectory(tmp_path):
    """tiny at half resolution, paper SLAM error, refinement off, a corrected trajectory without
    residual error (= the true one): the live relabel brings every label to the truth's projection up
    to the box fit; the demo's trajectory file relabels the same through the CLI after an undo."""
    from labelbot.service.demo.report import evaluate_session, load_truth
    from labelbot.service.demo.run import run_demo
    result = run_demo("tiny", plan="list", seed=2, out_dir=tmp_path, progress=None, max_sim_s=150,
                      overrides={"camera": {"resolution_scale": 0.5},
                                 "slam": {"corrected_sigma_m": 0.0, "corrected_sigma_yaw_deg": 0.0}},
                      config={"geometry": {"refine": False}}, teach="corners")
    section = result.report["relabel"]
    assert section["trajectories"] == 1
    views = section["objects"][0]["views"]
    assert len(views) == 3
    for v in views:
        assert v["slam_error_m"][1] < 1e-6                 # the views now have the true poses
        assert v["corner_error_m"][1] < 0.02 and v["iou_2d"][1] > 0.9
    assert max(v["slam_error_m"][0] for v in views) > 0.01   # the scan's SLAM error was there
    assert "the relabel from the corrected trajectory, 1 published)" in result.text
    session = result.session_dir
    assert len(list_revisions(session)) == 1
    live = [v.labels() for v in load_session(session).views]
    assert _relabel(session, "--undo").returncode == 0
    out = _relabel(session, "--trajectory", tmp_path / "corrected_trajectory.tum", "--no-refine")
    assert out.returncode == 0, out.stderr
    for lab, view in zip(live, load_session(session).views):   # the same up to the file's 9 decimals
        np.testing.assert_allclose(view.labels()["objects"][0]["corners_camera_m"], lab["objects"][0]["corners_camera_m"],
                                   atol=1e-6)
    after = evaluate_session(session, load_truth(tmp_path / "sim_truth.json"))
    assert all(v["corner_error_m"] < 0.02 for v in after["objects"][0]["views"])


def test_a_known_object_moves_with_its_own_teaching_session(session, tmp_path):
    """Session t2 teaches a second box and also labels the cup, known from session s: the cup's box
    comes from s's corrected teaching pose; with s gone (or its stamp outside) it is kept and said so."""
    import dataclasses
    import shutil

    from labelbot.service.geometry.cuboid import Cuboid
    folder, cup_truth = session
    true_poses = _true_poses()
    saved_cup = load_session(folder).objects[0]
    known = dataclasses.replace(saved_cup, feature_points_camera={}, T_world_camera_at_label=np.eye(4),
                                details={"from_object_map": True, "taught_in_session": "s"})
    crate = su.box_on_floor("Crate", [0.4, 0.3, 0.3], 2.2, -0.5, 0.0, T_world_camera_at_label=true_poses[3])
    T_label_slam = ERRORS[3] @ true_poses[3]
    taught = dataclasses.replace(crate, T_world_camera_at_label=T_label_slam, details={"stamp_ns_at_label": STAMPS[3]},
                                 cuboid_world=Cuboid(crate.dimensions_m, T_label_slam @ invert_T(true_poses[3])
                                                     @ crate.T_world_object, "default"))
    with SessionWriter(folder.parent, INTR, [taught, known], session_id="t2") as w:
        frame = su.render([crate, cup_truth], true_poses[3], INTR, stamp_ns=STAMPS[3] + 1)
        w.write_view(frame, ERRORS[3] @ true_poses[3])
    second = load_session(folder.parent / "t2")
    traj = Trajectory.from_poses([*STAMPS, STAMPS[3] + 2], [T @ invert_T(T_CB_C) for T in [*true_poses, true_poses[3]]])
    fix = corrections_from_trajectory(second, traj, T_CB_C)
    np.testing.assert_allclose(fix.boxes["crate"].T_world_object, crate.T_world_object, atol=1e-9)
    np.testing.assert_allclose(fix.boxes["red_cup"].T_world_object, cup_truth.T_world_object, atol=1e-9)
    assert "red_cup: from its teaching session s: from its corrected teaching pose" in fix.notes[1]
    relabeled = relabel_session(second, fix.poses, fix.boxes, refine=False)
    labels = {o["id"]: o for o in relabeled.views[0].labels["objects"]}
    for oid, truth in (("crate", crate), ("red_cup", cup_truth)):
        np.testing.assert_allclose(labels[oid]["corners_camera_m"], _true_corners(truth, true_poses[3]), atol=1e-6)
    shutil.rmtree(folder)
    fix = corrections_from_trajectory(load_session(folder.parent / "t2"), traj, T_CB_C)
    assert "red_cup" not in fix.boxes and "red_cup: kept: its teaching session s is not next to this one" in fix.notes


@pytest.mark.parametrize("phase", ["keeping", "writing"])
def test_a_full_disk_during_a_relabel_leaves_the_labels_restorable(session, tmp_path, monkeypatch, phase):
    """The disk fills up while the previous labels are kept (nothing changes, no revision) or while the
    new ones are written (the revision is complete: undo restores every file)."""
    from labelbot.service.dataset import revisions
    from labelbot.service.dataset.atomic import DatasetError
    from labelbot.service.dataset.relabel import write_relabeled
    from labelbot.service.dataset.trajectory import read_tum
    folder, _ = session
    first = _hashes(folder)
    s = load_session(folder)
    fix = corrections_from_trajectory(s, read_tum(_tum(tmp_path / "t.tum", STAMPS, _true_poses())), T_CB_C)
    relabeled = relabel_session(s, fix.poses, fix.boxes, refine=False)
    n_kept = sum((folder / rel).is_file() for rel in relabeled.files())
    fail_at = 3 if phase == "keeping" else n_kept + 3
    calls = {"n": 0}
    real = revisions.atomic_write_bytes

    def full_disk(path, data):
        calls["n"] += 1
        if calls["n"] == fail_at:
            raise DatasetError(f"no space left on the disk writing {path}")
        real(path, data)
    monkeypatch.setattr(revisions, "atomic_write_bytes", full_disk)
    with pytest.raises(DatasetError, match="no space left"):
        write_relabeled(relabeled, "test")
    monkeypatch.setattr(revisions, "atomic_write_bytes", real)
    if phase == "keeping":
        assert _hashes(folder) == first and not list_revisions(folder)
    else:
        assert _hashes(folder) != first and len(list_revisions(folder)) == 1
        undo_last(folder)
        assert _hashes(folder) == first
    assert not list(folder.rglob(".tmp-*")) and not (folder / ".lock").exists()


def test_the_sims_corrected_trajectory_is_the_truth_with_a_small_residual():
    """paper_workspace driven through its stops over 10 seeds: the corrected trajectory's error at
    each halt has about the configured residual (0.5 cm, 0.1 deg), far below the SLAM reports'."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.wire.spatial import rotation_angle_deg
    pos, yaw, slam = [], [], []
    for seed in range(10):
        w = SimWorld(Scene.load("paper_workspace"), seed)
        t = 0.0
        for goal in w.stop_goals():
            w.send_goal(goal, t)
            t += 0.2
            while not w.base_state(t).halted:
                t += 0.05
            true = w.T_world_base_true(t) @ w.T_base_camerabase
            stamps, poses = w.slam.corrected_trajectory(t)
            assert stamps[0] == 0 and len(stamps) == len(poses) == int(np.floor(t * 10 + 1e-9)) + 1
            T = poses[-1]
            truth_at = w.T_world_base_true(stamps[-1] / 1e9) @ w.T_base_camerabase
            pos.append(np.linalg.norm(T[:3, 3] - truth_at[:3, 3]))
            yaw.append(rotation_angle_deg(T[:3, :3], truth_at[:3, :3]))
            slam.append(np.linalg.norm(w.slam_pose(t).T_world_camerabase[:3, 3] - true[:3, 3]))
    # two horizontal components of std 5 mm: mean distance about 5 mm * sqrt(pi / 2) = 6.3 mm
    assert 0.003 < np.mean(pos) < 0.010 and 0.03 < np.mean(yaw) < 0.2
    assert np.mean(slam) > 5 * np.mean(pos)
    quiet = SimWorld(Scene.load("tiny", {"noise": False}), 0)
    _, poses = quiet.slam.corrected_trajectory(1.0)
    np.testing.assert_allclose(poses[-1], quiet.T_world_base_true(1.0) @ quiet.T_base_camerabase, atol=1e-12)
