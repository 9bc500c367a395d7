"""A dataset root exported as one dataset: every session of one robot and map (two written here by the
real SessionWriter: one teaching, one scan of known objects), a session index, one class per name
across sessions with stable ids, and each format read back as the single-session tests read it."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scene_util as su

from labelbot.service.cli import main as cli_main
from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.export import ExportOptions, export_session
from labelbot.service.dataset.export.root import merge_root
from labelbot.service.dataset.export.split import SplitSpec
from labelbot.service.dataset.session import SessionWriter, load_session

INTR = su.intrinsics(320, 240, 260.0)
# every view in train: these tests check the merge itself (tests/test_export_split.py checks the split)
QUIET = ExportOptions(progress=False, split=SplitSpec((1.0, 0.0)))
FIRST, SECOND = "20261215T010000Z-red_mug", "20261215T020000Z-known_objects"


def _mug():
    return su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4, owner="Anna", place="kitchen")


def _chair():
    return su.box_on_floor("Chair", [0.5, 0.45, 0.8], 3.0, -0.6, -0.3)


def _known(obj):
    """As the object map hands a known object to a later session: its box, no feature points."""
    return dataclasses.replace(obj, feature_points_camera={}, T_world_camera_at_label=np.eye(4))


def _write(root, session_id, objects, poses, teaches=True, robot="robot", map_id="default"):
    with SessionWriter(root, INTR, objects, session_id=session_id, teaches=teaches, robot=robot,
                       map_id=map_id) as w:
        for k, T in enumerate(poses):
            w.write_view(su.render(objects, T, INTR, stamp_ns=k + 1), T)
    return root / session_id


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """Session 1 teaches the red mug (the chair known from before); session 2 scans the known objects,
    the mug renamed "Red Mug" meanwhile (its id stays red_mug)."""
    root = tmp_path_factory.mktemp("root")
    mug, chair = _mug(), _chair()
    chair = dataclasses.replace(chair, id="chair")
    _write(root, FIRST, [dataclasses.replace(mug, id="red_mug"), _known(chair)],
           [su.camera_pose(0.0, 0.0, 0.7, 0.0), su.camera_pose(0.4, 0.3, 0.7, -0.15)])
    renamed = dataclasses.replace(_known(mug), id="red_mug", name="Red Mug")
    _write(root, SECOND, [renamed, _known(chair)],
           [su.camera_pose(0.2, -0.4, 0.7, 0.2), su.camera_pose(0.0, 0.0, 0.7, 0.05),
            su.camera_pose(0.4, 0.3, 0.7, -0.1)], teaches=False)
    return root


def _expected(root, min_visibility=0.1):
    """{exported view id: [(object id, [x0, y0, x1, y1] pixel edges)]} from every session's own labels."""
    out = {}
    for sid in (FIRST, SECOND):
        for view in load_session(root / sid).views:
            boxes = []
            for e in view.labels()["objects"]:
                if e["box_2d_px"] is not None and e["visibility"] >= min_visibility:
                    x0, y0, x1, y1 = (v + 0.5 for v in e["box_2d_px"])
                    boxes.append((e["id"], [max(0, x0), max(0, y0), min(INTR.width, x1), min(INTR.height, y1)]))
            out[f"{sid}_{view.id}"] = boxes
    assert sum(len(b) for b in out.values()) >= 6
    return out


def test_what_each_session_says_it_teaches(root):
    first, second = load_session(root / FIRST), load_session(root / SECOND)
    assert first.index["taught"] == "red_mug" and first.taught is first.objects[0]
    assert second.index["taught"] is None and second.taught is None
    assert (second.index["robot"], second.index["map"]) == ("robot", "default")
    # a session written before the field teaches objects[0]
    index = json.loads((root / FIRST / "dataset.json").read_text())
    index.pop("taught")
    old = load_session(root / FIRST)
    old.index = index
    assert old.taught is old.objects[0]


def test_coco_of_a_root_has_every_session_one_class_per_name_and_a_session_index(root, tmp_path):
    from pycocotools.coco import COCO
    summary = export_session(root, "coco", tmp_path / "coco", QUIET)
    expected = _expected(root)
    coco = COCO(str(tmp_path / "coco" / "annotations" / "instances_train.json"))
    cats = {c["id"]: c["name"] for c in coco.loadCats(coco.getCatIds())}
    assert sorted(cats.values()) == ["Chair", "Red Mug"]      # the newest name of red_mug, in every view
    imgs = coco.loadImgs(coco.getImgIds())
    assert sorted(i["labelbot_view_id"] for i in imgs) == sorted(expected) and summary.images == 5
    assert summary.annotations == sum(len(b) for b in expected.values())
    for img in imgs:
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        want = expected[img["labelbot_view_id"]]
        assert [cats[a["category_id"]] for a in anns] == [{"red_mug": "Red Mug", "chair": "Chair"}[i] for i, _ in want]
        for ann, (_, (x0, y0, x1, y1)) in zip(anns, want):
            np.testing.assert_allclose(ann["bbox"], [x0, y0, x1 - x0, y1 - y0], atol=1e-9)
        assert (tmp_path / "coco" / "images" / img["file_name"]).is_file()
    index = json.loads((tmp_path / "coco" / "sessions.json").read_text())
    assert (index["robot"], index["map"]) == ("robot", "default")
    assert [o["id"] for o in index["objects"]] == ["red_mug", "chair"]
    assert [(s["id"], s["taught"]) for s in index["sessions"]] == [(FIRST, "red_mug"), (SECOND, None)]
    assert index["sessions"][1]["views"][0] == {"id": f"{SECOND}_000001", "view_id": "000001", "split": "train"}
    assert [c["name"] for c in index["classes"]] == ["Red Mug", "Chair"]


def test_yolo_kitti_objectron_mcap_and_ply_of_a_root(root, tmp_path):
    import supervision as sv
    from mcap.reader import make_reader
    expected = _expected(root)
    out = tmp_path / "yolo"
    export_session(root, "yolo", out, QUIET)
    ds = sv.DetectionDataset.from_yolo(str(out / "images" / "train"), str(out / "labels" / "train"),
                                       str(out / "data.yaml"))
    assert ds.classes == ["Red Mug", "Chair"] and len(ds) == 5
    for path, _, det in ds:
        want = expected[path.rsplit("/", 1)[-1].removesuffix(".png")]
        np.testing.assert_allclose(det.xyxy, [b for _, b in want], atol=1e-3)
        assert det.class_id.tolist() == [0 if i == "red_mug" else 1 for i, _ in want]
    kitti = export_session(root, "kitti", tmp_path / "kitti", QUIET)
    frames = dict(line.split() for line in (tmp_path / "kitti" / "frames.txt").read_text().splitlines())
    assert sorted(frames.values()) == sorted(expected)
    for frame, view_id in frames.items():
        lines = (tmp_path / "kitti" / "label_2" / f"{frame}.txt").read_text().splitlines()
        assert [ln.split()[0] for ln in lines] == [{"red_mug": "Red_Mug", "chair": "Chair"}[i]
                                                   for i, _ in expected[view_id]]
    assert kitti.annotations == sum(len(b) for b in expected.values())
    export_session(root, "objectron", tmp_path / "o", QUIET)
    doc = json.loads((tmp_path / "o" / "objectron.json").read_text())
    assert sorted(v["view_id"] for v in doc["views"]) == sorted(expected)
    export_session(root, "mcap", tmp_path / "m", QUIET)
    mcap_file = next((tmp_path / "m").glob("*.mcap"))
    with open(mcap_file, "rb") as f:
        images = [m for _, ch, m in make_reader(f).iter_messages() if ch.topic == "/camera/image"]
    assert len(images) == 5
    export_session(root, "ply", tmp_path / "p", QUIET)
    assert sorted(p.stem for p in (tmp_path / "p").glob("*.ply")) == sorted(expected)
    assert all(json.loads((tmp_path / d / "sessions.json").read_text())["sessions"]
               for d in ("yolo", "kitti", "o", "m", "p"))


def test_session_choice_robots_maps_and_cameras(root, tmp_path):
    only = merge_root(root, (SECOND,))
    assert [v.id for v in only.views] == [f"{SECOND}_00000{k}" for k in (1, 2, 3)]
    with pytest.raises(DatasetError, match="no session nope under"):
        merge_root(root, ("nope",))
    other = tmp_path / "other"
    other.mkdir()
    for name in (FIRST, SECOND):
        (other / name).symlink_to(root / name, target_is_directory=True)
    _write(other, "20261215T030000Z-crate", [_mug()], [su.camera_pose(0.0, 0.0, 0.7, 0.0)], map_id="lab")
    with pytest.raises(DatasetError, match=r"several robots or maps \(robot/default: 2 sessions, robot/lab: 1"):
        merge_root(other)
    assert len(merge_root(other, robot_map=("robot", "lab")).views) == 1
    assert len(merge_root(other, robot_map=("robot", "default")).views) == 5
    small = tmp_path / "small"
    (small / FIRST).parent.mkdir()
    (small / FIRST).symlink_to(root / FIRST, target_is_directory=True)
    with SessionWriter(small, su.intrinsics(160, 120, 130.0), [_mug()], session_id="z-half") as w:
        w.write_view(su.render([_mug()], su.camera_pose(0, 0, 0.7, 0), su.intrinsics(160, 120, 130.0)),
                     su.camera_pose(0, 0, 0.7, 0))
    with pytest.raises(DatasetError, match="different cameras .*320x240 vs 160x120.*--session"):
        merge_root(small)


def test_cli_export_of_a_root(root, tmp_path, capsys):
    assert cli_main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "a"), "--session", FIRST]) == 0
    err = capsys.readouterr().err
    assert "exported 2 images (train 2, val 0)" in err and "the val split is empty" in err
    index = json.loads((tmp_path / "a" / "sessions.json").read_text())
    assert [s["id"] for s in index["sessions"]] == [FIRST]
    assert cli_main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "b"), "--session", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("labelbot export: no session x under")
    assert not (tmp_path / "b").exists() or not any((tmp_path / "b").iterdir())
    assert cli_main(["export", str(root / FIRST), "--format", "coco", "--out", str(tmp_path / "c"),
                     "--session", FIRST]) == 2
    assert "is one session" in capsys.readouterr().err
    assert cli_main(["export", str(root), "--format", "coco", "--out", str(tmp_path / "d"), "--map", "robot"]) == 2
    assert "--map must be ROBOT/MAP" in capsys.readouterr().err


def test_a_scan_of_known_objects_exports_alone_like_any_session(root, tmp_path):
    from pycocotools.coco import COCO
    summary = export_session(root / SECOND, "coco", tmp_path / "k", QUIET)
    coco = COCO(str(tmp_path / "k" / "annotations" / "instances_train.json"))
    assert summary.images == 3
    index = json.loads((tmp_path / "k" / "sessions.json").read_text())
    assert [s["id"] for s in index["sessions"]] == [SECOND] and index["split"]["by"] == "session"
    assert sorted(c["name"] for c in coco.loadCats(coco.getCatIds())) == ["Chair", "Red Mug"]
    assert sorted(i["labelbot_view_id"] for i in coco.loadImgs(coco.getImgIds())) == ["000001", "000002", "000003"]
