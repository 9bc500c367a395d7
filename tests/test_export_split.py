"""Splits that do not leak, read back with the real readers: a dataset root of five sessions (written by the
real SessionWriter) exported with --split; no session is in two splits, YOLO's val is its own folder
(supervision reads each), COCO has one annotation file per split (pycocotools), KITTI and Objectron
their split lists; --min-view-change drops near-duplicates; --split-from reproduces a split and its
class ids as the dataset grows; the card's counts are the dataset's."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scene_util as su

from labelbot.service.cli import main as cli_main
from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.export import ExportOptions, export_session
from labelbot.service.dataset.export.split import (
    SplitSpec,
    ViewInfo,
    drop_near_duplicates,
    parse_fractions,
    parse_pair,
    plan_split,
)
from labelbot.service.dataset.session import SessionWriter, load_session

INTR = su.intrinsics(320, 240, 260.0)


def _known(obj):
    return dataclasses.replace(obj, feature_points_camera={}, T_world_camera_at_label=np.eye(4))


def _objects():
    mug = dataclasses.replace(su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4), id="red_mug")
    chair = dataclasses.replace(su.box_on_floor("Chair", [0.5, 0.45, 0.8], 3.0, -0.6, -0.3), id="chair")
    return mug, chair


def _write(root, sid, objects, poses, teaches=True):
    with SessionWriter(root, INTR, objects, session_id=sid, teaches=teaches, robot="robot", map_id="default") as w:
        for k, T in enumerate(poses):
            w.write_view(su.render(objects, T, INTR, stamp_ns=k + 1), T)


SESSIONS = [f"20261215T0{k}0000Z-s{k}" for k in range(1, 6)]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Five sessions of one map: the mug taught in 1 and 3, the chair in 2 and 4, a known-object scan in 5;
    session 1 has two near-duplicate views (1 cm, 0.6 deg apart)."""
    root = tmp_path_factory.mktemp("split-root")
    mug, chair = _objects()
    poses = [su.camera_pose(0.0, 0.0, 0.7, 0.0), su.camera_pose(0.01, 0.0, 0.7, 0.01),
             su.camera_pose(0.4, 0.3, 0.7, -0.15)]
    _write(root, SESSIONS[0], [mug, _known(chair)], poses)
    _write(root, SESSIONS[1], [chair, _known(mug)], [su.camera_pose(0.2, -0.4, 0.7, 0.2), su.camera_pose(0.0, 0.1, 0.7, 0.0)])
    _write(root, SESSIONS[2], [mug, _known(chair)], [su.camera_pose(0.6, 0.2, 0.7, 0.05)])
    _write(root, SESSIONS[3], [chair, _known(mug)], [su.camera_pose(0.3, -0.2, 0.7, 0.1), su.camera_pose(1.0, 0.0, 0.7, 0.0)])
    _write(root, SESSIONS[4], [_known(mug), _known(chair)], [su.camera_pose(0.5, 0.5, 0.7, -0.2)], teaches=False)
    return root


def _index(out):
    return json.loads((out / "sessions.json").read_text())


def _splits_of_sessions(index):
    return {s["id"]: {v["split"] for v in s["views"]} for s in index["sessions"]}


def test_parse_and_refuse():
    assert parse_fractions("0.7,0.2,0.1") == (0.7, 0.2, 0.1)
    for bad, why in (("0.8", "TRAIN,VAL"), ("0.5,0.2", "add up to 1"), ("a,b", "such as 0.8,0.2"),
                     ("1.2,-0.2", "within 0..1"), ("0,1", "train fraction")):
        with pytest.raises(DatasetError, match=why):
            parse_fractions(bad)
    assert parse_pair("0.05,5", "--min-view-change") == (0.05, 5.0)
    with pytest.raises(DatasetError, match="METRES,DEGREES"):
        parse_pair("0.05", "--min-view-change")
    with pytest.raises(DatasetError, match="--split-by"):
        SplitSpec(by="random")


def _ring(n, session="s", radius=2.0):
    """Views on a circle around the origin, facing it (optical axis = camera z)."""
    out = []
    for k in range(n):
        a = 2 * np.pi * k / n
        T = su.camera_pose(radius * np.cos(a), radius * np.sin(a), 0.7, a + np.pi)
        out.append(ViewInfo(f"{session}_{k:03d}", session, T, "obj"))
    return out


def test_viewpoint_groups_keep_near_cameras_together_and_nothing_leaks():
    views = _ring(24, "a") + _ring(24, "b", radius=2.05)        # two passes, 5 cm apart
    plan = plan_split(views, SplitSpec((0.6, 0.2, 0.2), "viewpoint", 3, viewpoint_near=(0.3, 20.0)))
    T = {v.name: v.T_world_camera for v in views}
    for a in views:                       # no camera within 0.3 m / 20 deg of one in another split
        for b in views:
            near = np.linalg.norm(T[a.name][:3, 3] - T[b.name][:3, 3]) <= 0.3
            if near and plan.of(a.name) != plan.of(b.name):
                pytest.fail(f"{a.name} ({plan.of(a.name)}) is near {b.name} ({plan.of(b.name)})")
    assert not plan.empty() and len(plan.groups) == 24            # each ring position with its twin
    counts = plan.counts()
    assert counts["train"] > counts["val"] > 0 and counts["test"] > 0
    again = plan_split(views, SplitSpec((0.6, 0.2, 0.2), "viewpoint", 3, viewpoint_near=(0.3, 20.0)))
    assert again.views == plan.views                              # a seed gives one split
    other = plan_split(views, SplitSpec((0.6, 0.2, 0.2), "viewpoint", 4, viewpoint_near=(0.3, 20.0)))
    assert other.views != plan.views


def test_min_view_change_drops_near_duplicates_of_the_same_session_only():
    base = su.camera_pose(0.0, 0.0, 0.7, 0.0)
    nudged = su.camera_pose(0.02, 0.0, 0.7, 0.02)
    views = [ViewInfo("a1", "a", base, "o"), ViewInfo("a2", "a", nudged, "o"), ViewInfo("b1", "b", nudged, "o"),
             ViewInfo("a3", "a", su.camera_pose(0.5, 0.0, 0.7, 0.0), "o")]
    kept, dropped = drop_near_duplicates(views, 0.05, 5.0)
    assert [v.name for v in kept] == ["a1", "b1", "a3"] and dropped == ["a2"]
    kept, dropped = drop_near_duplicates(views, 0.05, 0.5)         # turned 1.1 deg: not a duplicate now
    assert dropped == []


def test_root_split_by_session_yolo_coco_kitti_objectron_read_back(root, tmp_path):
    import supervision as sv
    from pycocotools.coco import COCO
    opts = ExportOptions(progress=False, split=SplitSpec((0.6, 0.4), "session", 1))
    out = tmp_path / "yolo"
    summary = export_session(root, "yolo", out, opts)
    index = _index(out)
    assert all(len(s) == 1 for s in _splits_of_sessions(index).values())     # no session in two splits
    assert summary.splits["val"] > 0 and summary.splits["train"] > summary.splits["val"] and not summary.notes
    yaml_text = (out / "data.yaml").read_text()
    assert "train: images/train" in yaml_text and "val: images/val" in yaml_text
    seen = {}
    for split in ("train", "val"):
        ds = sv.DetectionDataset.from_yolo(str(out / "images" / split), str(out / "labels" / split),
                                           str(out / "data.yaml"))
        assert ds.classes == ["red mug", "Chair"]
        for path, _, det in ds:
            seen[path.rsplit("/", 1)[-1].removesuffix(".png")] = split
            assert len(det) >= 1
    assert seen == {v["id"]: v["split"] for s in index["sessions"] for v in s["views"]}
    coco_out = tmp_path / "coco"
    export_session(root, "coco", coco_out, opts)
    assert _index(coco_out)["split"] == index["split"]                        # the same split again
    for split in ("train", "val"):
        coco = COCO(str(coco_out / "annotations" / f"instances_{split}.json"))
        names = {i["labelbot_view_id"] for i in coco.loadImgs(coco.getImgIds())}
        assert names == {n for n, s in seen.items() if s == split}
        assert all((coco_out / "images" / i["file_name"]).is_file() for i in coco.loadImgs(coco.getImgIds()))
    kitti = tmp_path / "kitti"
    export_session(root, "kitti", kitti, opts)
    frames = dict(line.split() for line in (kitti / "frames.txt").read_text().splitlines())
    for split in ("train", "val"):
        listed = (kitti / "ImageSets" / f"{split}.txt").read_text().split()
        assert {frames[f] for f in listed} == {n for n, s in seen.items() if s == split}
    obj = tmp_path / "objectron"
    export_session(root, "objectron", obj, opts)
    doc = json.loads((obj / "objectron.json").read_text())
    assert {v["view_id"]: v["split"] for v in doc["views"]} == seen
    assert set((obj / "index" / "val.txt").read_text().split()) == {n for n, s in seen.items() if s == "val"}


def test_split_by_object_keeps_each_taught_object_in_one_split(root, tmp_path):
    out = tmp_path / "o"
    export_session(root, "coco", out, ExportOptions(progress=False, split=SplitSpec((0.5, 0.5), "object", 0)))
    index = _index(out)
    by_session = _splits_of_sessions(index)
    taught = {s["id"]: s["taught"] for s in index["sessions"]}
    for oid in ("red_mug", "chair"):
        assert len(set().union(*(by_session[s] for s, t in taught.items() if t == oid))) == 1
    assert {v for s in by_session.values() for v in s} == {"train", "val"}


def test_min_view_change_and_a_later_export_keeps_the_split_and_class_ids(root, tmp_path):
    first = tmp_path / "first"
    assert cli_main(["export", str(root), "--format", "yolo", "--out", str(first), "--quiet", "--split", "0.6,0.4",
                     "--seed", "5", "--min-view-change", "0.05,5", "--session", SESSIONS[1],
                     "--session", SESSIONS[3], "--session", SESSIONS[4]]) == 0
    index = _index(first)
    # the chair's sessions alone: the classes are still the map's, in the order taught (ids stable)
    assert [c["name"] for c in index["classes"]] == ["red mug", "Chair"]
    before = {v["id"]: v["split"] for s in index["sessions"] for v in s["views"]}
    later = tmp_path / "later"
    assert cli_main(["export", str(root), "--format", "coco", "--out", str(later), "--quiet", "--split", "0.6,0.4",
                     "--min-view-change", "0.05,5", "--split-from", str(first / "sessions.json")]) == 0
    grown = _index(later)
    after = {v["id"]: v["split"] for s in grown["sessions"] for v in s["views"]}
    assert all(after[k] == v for k, v in before.items())            # every earlier view keeps its split
    assert f"{SESSIONS[0]}_000002" in grown["split"]["dropped_near_duplicates"] and f"{SESSIONS[0]}_000002" not in after
    assert [c["name"] for c in grown["classes"]] == ["red mug", "Chair"]
    assert grown["split"]["kept_from_previous"] == 3


def test_an_empty_split_is_one_clear_line(root, tmp_path, capsys):
    assert cli_main(["export", str(root / SESSIONS[0]), "--format", "kitti", "--out", str(tmp_path / "k"),
                     "--split", "0.7,0.2,0.1"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("labelbot export: the val split is empty: 3 views in 1 session group cannot fill 3")
    assert err[1].startswith("labelbot export: the test split is empty") and "exported 3 images" in err[2]
    assert (tmp_path / "k" / "ImageSets" / "val.txt").read_text() == ""
    assert cli_main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "c"), "--split", "0.8"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_the_cards_counts_are_the_datasets(root, tmp_path):
    out = tmp_path / "card"
    assert cli_main(["dataset", str(root), "--out", str(out), "--json"]) == 0
    card = json.loads((out / "card.json").read_text())
    views = [v for s in SESSIONS for v in load_session(root / s).views]
    labeled = {"red_mug": 0, "chair": 0}
    for v in views:
        for e in v.labels()["objects"]:
            labeled[e["id"]] += e["box_2d_px"] is not None
    assert card["views"] == len(views) and card["instances"] == sum(labeled.values())
    assert {o["id"]: o["views"] for o in card["objects"]} == labeled
    assert [s["id"] for s in card["sessions"]] == SESSIONS and [s["views"] for s in card["sessions"]] == [3, 2, 1, 2, 1]
    for what in ("overview", "red_mug:views", "red_mug:sheet", "chair:views", "chair:sheet"):
        assert (out / card["figures"][what]).stat().st_size > 5000
    text = (out / "DATASET_CARD.md").read_text()
    assert "| 0 | red mug |" in text and "## What each scan reports (scan.json)" in text
    exported = tmp_path / "exp"
    summary = export_session(root, "yolo", exported, ExportOptions(progress=False, min_visibility=0.3))
    ecard = json.loads((exported / "card.json").read_text())
    assert ecard["instances"] == summary.annotations and ecard["views"] == summary.images
    assert ecard["split"]["counts"] == summary.splits and "seed **0**" in (exported / "DATASET_CARD.md").read_text()


def test_the_progress_bar_shows_on_a_terminal_only(monkeypatch, capsys):
    import sys

    from labelbot.service.dataset import progress
    assert list(progress.progress(range(3), "x")) == [0, 1, 2] and "x:" not in capsys.readouterr().err
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert progress.shown() and not progress.shown(False)     # --json / --quiet turn it off


def test_the_card_gives_each_faces_coverage_from_scan_json():
    from labelbot.service.dataset.card_markdown import _coverage_lines
    coverage = {"target": 0.9, "max_incidence_deg": 60.0, "views": [{"stop": 0}],
                "objects": {"box": {"faces": {"+x": 0.25, "-x": 0.125, "+y": 0.0, "-y": 1.0, "+z": 0.0},
                                    "sides_covered": 1, "sides": 4, "complete": False}}}
    lines = _coverage_lines(coverage)
    assert lines[0] == "  - faces seen of box: +x 0.25, -x 0.12, +y 0.00, -y 1.00, +z 0.00 (1 of 4 sides covered)"
    assert lines[1].startswith("  - coverage: target 0.9") and "views" not in lines[1]
