"""The dataset stays complete as the world grows, end to end on the service's side: a carton taught in one
session, a recycling bin in a later session of the same map (the service's KnownObjects, the real
SessionWriter); the background completion (core.completion) then labels the bin in the carton's views
where it is visible and not where a wall hides it, as a revision that --undo restores; a root export
has no image with a half-visible known object unlabeled; remove / rename are carried into the labels;
the object map follows the box the labels use (map_sync) and a known copy of it moves with it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import scene_util as su

from labelbot.service.cli import main as cli_main
from labelbot.service.core.completion import DatasetCompletion
from labelbot.service.core.known_objects import KnownObjects
from labelbot.service.dataset.export import ExportOptions, export_session
from labelbot.service.dataset.export.split import SplitSpec
from labelbot.service.dataset.objects_map import ObjectMap
from labelbot.service.dataset.relabel import ObjectBox, relabel_session, write_relabeled
from labelbot.service.dataset.revisions import list_revisions, undo_last
from labelbot.service.dataset.session import SessionWriter, load_session

INTR = su.intrinsics(320, 240, 260.0)
CARTON = su.box_on_floor("carton", [0.4, 0.3, 0.3], 2.2, 0.4, 0.3)
BIN = su.box_on_floor("recycling bin", [0.4, 0.4, 0.6], 2.6, -1.0, 0.0)
WALL = su.box_on_floor("wall", [0.1, 0.9, 1.3], 1.3, -0.95, 0.0)      # in the room, not an object taught
# the carton's views: the bin in plain view (0.90, 1.00, 0.63 of it seen) or behind the wall (0)
CARTON_POSES = [(0, 0.3, 0.0), (0, -1.0, 0.0), (0.5, 1.0, -0.5), (-0.3, -0.6, -0.1), (0.3, 0.0, -0.2),
                (0.0, -1.3, 0.05)]
BIN_POSES = [(0.8, -1.0, 0.0), (1.6, -0.2, -0.6)]


def _pose(p):
    return su.camera_pose(p[0], p[1], 0.7, p[2])


def true_share(obj, T):
    """The share of an object's pixels the rendered room shows (the renderer's truth)."""
    alone = su.render([obj], T, INTR).depth_mm.astype(float)
    floor = su.render([], T, INTR).depth_mm.astype(float)
    full = su.render([CARTON, BIN, WALL], T, INTR).depth_mm.astype(float)
    on = (alone > 0) & (np.abs(alone - floor) > 5)
    return float((np.abs(full[on] - alone[on]) < 10).mean()) if on.any() else 0.0


def _teach(root, known, obj, poses):
    taught = known.teach(obj)
    others = list(known.others(taught.id))
    with SessionWriter(root, INTR, [taught, *others], robot="robot", map_id="default") as w:
        known.session_opened(taught.id, str(w.path))
        for k, p in enumerate(poses):
            w.write_view(su.render([CARTON, BIN, WALL], _pose(p), INTR, stamp_ns=k + 1), _pose(p))
        return w.path


@pytest.fixture()
def world(tmp_path):
    root = tmp_path / "data"
    known = KnownObjects(str(root), "robot", "default")
    first = _teach(root, known, CARTON, CARTON_POSES)
    second = _teach(root, known, BIN, BIN_POSES)
    return root, first, second


def _labeled(session_dir, oid):
    return {v.id: any(e["id"] == oid for e in v.labels()["objects"]) for v in load_session(session_dir).views}


def test_a_later_object_is_labeled_in_earlier_views_where_visible_and_not_where_hidden(world, tmp_path):
    root, first, second = world
    assert not any(_labeled(first, "recycling_bin").values())       # the bin was not known yet
    completion = DatasetCompletion(root, "robot", "default", poll_s=0.05).start()
    try:
        assert completion.wait_idle(timeout_s=120)
    finally:
        completion.stop()
    labeled = _labeled(first, "recycling_bin")
    for view, p in zip(load_session(first).views, CARTON_POSES):
        share = true_share(BIN, _pose(p))
        if share >= 0.5:
            assert labeled[view.id], f"view {view.id}: the bin is {share:.0%} visible and unlabeled"
        if share == 0.0:
            assert not labeled[view.id], f"view {view.id}: the bin is hidden and labeled"
    assert sum(labeled.values()) == 3
    revs = list_revisions(first)
    assert len(revs) == 1 and revs[0].reason.startswith("complete: the labels follow the object map (added recycling_bin")
    assert [o.id for o in load_session(first).objects] == ["carton", "recycling_bin"]
    assert not list_revisions(second)                                  # it knew the carton already
    # the masks were made again with the bin: its pixels in the instance image
    view = next(v for v in load_session(first).views if labeled[v.id])
    k = [e["id"] for e in view.labels()["objects"]].index("recycling_bin")
    assert (view.instances() == k + 1).sum() > 200
    # a root export: no image holds a known object at least half visible and unlabeled
    out = tmp_path / "coco"
    export_session(root, "coco", out, ExportOptions(progress=False, split=SplitSpec((1.0, 0.0))))
    coco = json.loads((out / "annotations" / "instances_train.json").read_text())
    names = {c["id"]: c["name"] for c in coco["categories"]}
    for img in coco["images"]:
        sid, vid = img["labelbot_view_id"].rsplit("_", 1)
        p = (CARTON_POSES if sid == first.name else BIN_POSES)[int(vid) - 1]
        shown = {o.name for o in (CARTON, BIN) if true_share(o, _pose(p)) >= 0.5}
        have = {names[a["category_id"]] for a in coco["annotations"] if a["image_id"] == img["id"]}
        assert shown <= have, f"{img['labelbot_view_id']}: {shown - have} unlabeled"
    undo_last(first)                                                   # --undo restores the carton's own labels
    assert not any(_labeled(first, "recycling_bin").values())
    assert [o.id for o in load_session(first).objects] == ["carton"]


def test_remove_and_rename_are_carried_into_every_session(world, capsys):
    root, first, second = world
    args = ["objects", "--root", str(root), "--robot", "robot", "--map", "default"]
    assert cli_main([*args, "rename", "carton", "moving box", "--owner", "park"]) == 0
    err = capsys.readouterr().err
    assert f"{first.name}: revision 1 (added recycling_bin; renamed carton)" in err
    for folder in (first, second):
        names = {e["name"] for v in load_session(folder).views for e in v.labels()["objects"] if e["id"] == "carton"}
        assert names == {"moving box"}
        assert next(o for o in load_session(folder).objects if o.id == "carton").owner == "park"
    assert cli_main([*args, "remove", "recycling_bin"]) == 0
    for folder in (first, second):
        assert not any(_labeled(folder, "recycling_bin").values())
        assert "recycling_bin" not in [o.id for o in load_session(folder).objects]
    assert not (second / "objects" / "recycling_bin.json").exists()
    assert json.loads((root / "objects-robot-default.json").read_text())["removed"][0]["id"] == "recycling_bin"
    undo_last(second)                                                  # the bin's own session gets it back
    assert all(_labeled(second, "recycling_bin").values()) and (second / "objects" / "recycling_bin.json").is_file()


def test_the_map_holds_the_box_the_labels_use_and_known_copies_follow(world):
    root, first, second = world
    session = load_session(first)
    carton = session.taught
    T = carton.T_world_object.copy()
    T[0, 3] += 0.012                                                   # as a final refit moves it
    dims = carton.dimensions_m + [0.01, 0.0, -0.005]
    write_relabeled(relabel_session(session, boxes={"carton": ObjectBox(T, dims)}, refine=False),
                    "final refit: the box from every saved view")
    entry = ObjectMap.load(root / "objects-robot-default.json").get("carton")
    np.testing.assert_allclose(entry.dimensions_m, dims, atol=1e-6)
    np.testing.assert_allclose(entry.T_world_object, T, atol=1e-6)
    assert entry.history[-1]["what"] == "box" and entry.history[-1]["reason"].startswith("revision 1: final refit")
    assert cli_main(["objects", "--root", str(root)]) == 0
    # the bin's session labeled the carton with its first box: it moves with the map's
    completion = DatasetCompletion(root, "robot", "default", poll_s=0.05).start()
    try:
        assert completion.wait_idle(timeout_s=120)
    finally:
        completion.stop()
    copy = next(o for o in load_session(second).objects if o.id == "carton")
    np.testing.assert_allclose(copy.T_world_object, T, atol=1e-6)
    for v in load_session(second).views:
        for e in v.labels()["objects"]:
            if e["id"] == "carton":
                np.testing.assert_allclose(e["dimensions_m"], dims, atol=1e-6)
    assert list_revisions(second)[-1].reason.endswith("(new box of carton)")


def test_undo_gives_the_map_the_box_of_the_labels_it_restores(world):
    root, first, _ = world
    session = load_session(first)
    before = session.taught.dimensions_m.copy()
    write_relabeled(relabel_session(session, boxes={"carton": ObjectBox(session.taught.T_world_object,
                                                                        before + 0.02)}, refine=False), "refit")
    assert ObjectMap.load(root / "objects-robot-default.json").get("carton").dimensions_m[0] == pytest.approx(
        before[0] + 0.02)
    assert cli_main(["relabel", str(first), "--undo"]) == 0
    entry = ObjectMap.load(root / "objects-robot-default.json").get("carton")
    np.testing.assert_allclose(entry.dimensions_m, before, atol=1e-6)
    assert entry.history[-1]["reason"] == "undo of revision 1"


def test_a_root_export_says_when_a_session_is_not_complete_and_objects_complete_does_it(world, tmp_path, capsys):
    root, first, _ = world
    summary = export_session(root, "yolo", tmp_path / "y", ExportOptions(progress=False))
    assert any(n.startswith(f"session {first.name} does not label recycling_bin yet") for n in summary.notes)
    assert cli_main(["objects", "--root", str(root), "complete"]) == 0
    assert f"{first.name}: revision 1 (added recycling_bin)" in capsys.readouterr().err
    summary = export_session(root, "yolo", tmp_path / "y2", ExportOptions(progress=False))
    assert not any("does not label" in n for n in summary.notes)


def test_an_object_whose_scan_still_runs_waits_for_its_final_box(world):
    from labelbot.service.dataset.complete import complete_root
    from labelbot.service.dataset.session import lock_session, unlock_session
    root, first, second = world
    fd = lock_session(second)                  # the bin's scan is still being written
    try:
        done, left = complete_root(root, "robot", "default")
    finally:
        unlock_session(second, fd)
    assert done == [] and left == [f"{second.name}: session {second} is open in another writer"]
    assert not any(_labeled(first, "recycling_bin").values())
    done, left = complete_root(root, "robot", "default")
    assert [c.session for c in done] == [first.name] and not left
