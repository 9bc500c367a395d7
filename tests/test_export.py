"""Exports read back by well-kept readers (pycocotools, supervision) and checked against our labels."""
from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import scene_util as su

from labelbot.service.cli import main as cli_main
from labelbot.service.dataset.export import ExportOptions, export_session
from labelbot.service.dataset.session import SessionWriter, load_session
from labelbot.wire.types import CameraIntrinsics

INTR = su.intrinsics(320, 240, 260.0)
QUIET = ExportOptions(progress=False)


def _objects():
    return [su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4, owner="Anna", place="kitchen"),
            su.box_on_floor("Chair", [0.5, 0.45, 0.8], 3.0, -0.6, -0.3),
            su.box_on_floor("Red  Mug", [0.25, 0.25, 0.2], 2.6, -0.1, 1.2, owner="Ben")]


def _poses():
    # Level cameras (camera y along gravity), so KITTI's yaw-only box is exact.
    return [su.camera_pose(0.0, 0.0, 0.7, 0.0), su.camera_pose(0.4, 0.3, 0.7, -0.15),
            su.camera_pose(0.2, -0.4, 0.7, 0.2)]


TILT_RAD = math.radians(20.0)


def _tilted_poses():
    # A robot's camera looks down at the floor: pitched 20° (camera y no longer along gravity).
    return [su.camera_pose(0.0, 0.0, 1.2, 0.0, TILT_RAD), su.camera_pose(0.4, 0.3, 1.2, -0.15, TILT_RAD),
            su.camera_pose(0.2, -0.4, 1.2, 0.2, TILT_RAD), su.camera_pose(0.6, 0.0, 1.1, 0.05, TILT_RAD)]


def _make_session(root, intr, poses=None, session_id="export-test"):
    objects = _objects()
    with SessionWriter(root, intr, objects, session_id=session_id) as w:
        for k, T in enumerate(_poses() if poses is None else poses):
            w.write_view(su.render(objects, T, intr, stamp_ns=k), T)
    return root / session_id


@pytest.fixture(scope="module")
def session_path(tmp_path_factory):
    return _make_session(tmp_path_factory.mktemp("sessions"), INTR)


@pytest.fixture(scope="module")
def tilted_session_path(tmp_path_factory):
    return _make_session(tmp_path_factory.mktemp("tilted"), INTR, _tilted_poses(), "tilted")


def _expected(session_path, min_visibility=0.1):
    """{view_id: [(name, [x0, y0, x1, y1] in pixel-edge coordinates)]} from our labels."""
    session = load_session(session_path)
    out = {}
    for view in session.views:
        boxes = []
        for e in view.labels()["objects"]:
            if e["box_2d_px"] is not None and e["visibility"] >= min_visibility:
                x0, y0, x1, y1 = (v + 0.5 for v in e["box_2d_px"])
                boxes.append((e["name"], [max(0, x0), max(0, y0), min(INTR.width, x1), min(INTR.height, y1)], e))
        out[view.id] = boxes
    assert sum(len(b) for b in out.values()) >= 6  # the scene really has boxes to export
    return session, out


def test_coco_loads_in_pycocotools_and_supervision(session_path, tmp_path):
    import supervision as sv
    from pycocotools.coco import COCO

    summary = export_session(session_path, "coco", tmp_path / "coco", QUIET)
    session, expected = _expected(session_path)
    coco = COCO(str(tmp_path / "coco" / "annotations" / "instances_train.json"))
    cats = {c["id"]: c["name"] for c in coco.loadCats(coco.getCatIds())}
    assert sorted(cats.values()) == ["Chair", "red mug"]  # "Red  Mug" is the same class as "red mug"
    assert summary.annotations == sum(len(b) for b in expected.values())
    for img in coco.loadImgs(coco.getImgIds()):
        anns = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        want = expected[img["labelbot_view_id"]]
        assert len(anns) == len(want)
        for ann, (name, (x0, y0, x1, y1), entry) in zip(anns, want):
            assert cats[ann["category_id"]].lower() == " ".join(name.split()).lower()
            np.testing.assert_allclose(ann["bbox"], [x0, y0, x1 - x0, y1 - y0], atol=1e-9)
            # the area of the instance mask (tests/test_masks.py checks the segmentation itself)
            assert ann["area"] == entry["mask_area_px"] > 0 and ann["iscrowd"] == 0
        image = cv2.imread(str(tmp_path / "coco" / "images" / img["file_name"]))
        assert image.shape == (img["height"], img["width"], 3)

    ds = sv.DetectionDataset.from_coco(str(tmp_path / "coco" / "images"),
                                       str(tmp_path / "coco" / "annotations" / "instances_train.json"))
    assert len(ds) == len(session.views)
    for path, _, det in ds:
        view_id = path.rsplit("/", 1)[-1].removesuffix(".png")
        np.testing.assert_allclose(det.xyxy, [b for _, b, _ in expected[view_id]], atol=1e-6)


def test_yolo_loads_in_supervision(session_path, tmp_path):
    import supervision as sv

    out = tmp_path / "yolo"
    export_session(session_path, "yolo", out, QUIET)
    _, expected = _expected(session_path)
    ds = sv.DetectionDataset.from_yolo(str(out / "images" / "train"), str(out / "labels" / "train"),
                                       str(out / "data.yaml"))
    assert ds.classes == ["red mug", "Chair"]
    assert len(ds) == len(expected)
    for path, image, det in ds:
        view_id = path.rsplit("/", 1)[-1].removesuffix(".png")
        want = expected[view_id]
        assert image.shape == (INTR.height, INTR.width, 3)
        # six decimals of a normalised coordinate: 320 px × 5e-7 ≈ 2e-4 px
        np.testing.assert_allclose(det.xyxy, [b for _, b, _ in want], atol=1e-3)
        assert det.class_id.tolist() == [0 if "mug" in n.lower() else 1 for n, _, _ in want]
    yaml_text = (out / "data.yaml").read_text()
    # one session split by session: every view in train, the val split empty (not the train folder)
    assert "train: images/train" in yaml_text and "val: images/val" in yaml_text
    assert (out / "images" / "val").is_dir() and not any((out / "images" / "val").iterdir())


def _read_kitti_calib(path):
    calib = {}
    for line in path.read_text().splitlines():
        key, values = line.split(":", 1)
        calib[key] = np.array([float(v) for v in values.split()])
    return calib["P2"].reshape(3, 4), calib["R0_rect"].reshape(3, 3)


def _kitti_corners(h, w, l, x, y, z, ry):
    """As in the KITTI object devkit (computeBox3D): bottom-centre origin, y down, yaw about y."""
    xc = [l / 2, l / 2, -l / 2, -l / 2, l / 2, l / 2, -l / 2, -l / 2]
    yc = [0, 0, 0, 0, -h, -h, -h, -h]
    zc = [w / 2, -w / 2, -w / 2, w / 2, w / 2, -w / 2, -w / 2, w / 2]
    R = np.array([[math.cos(ry), 0, math.sin(ry)], [0, 1, 0], [-math.sin(ry), 0, math.cos(ry)]])
    return (R @ np.array([xc, yc, zc])).T + np.array([x, y, z])


def _box_iou(a, b):
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - iw * ih
    return iw * ih / union


def _check_kitti(out, session_path, intr, ious=None):
    session = load_session(session_path)
    frames = dict(line.split() for line in (out / "frames.txt").read_text().splitlines())
    assert len(frames) == len(session.views)
    checked = 0
    for frame in frames:
        view = session.views[int(frame)]
        P2, R0 = _read_kitti_calib(out / "calib" / f"{frame}.txt")
        np.testing.assert_allclose(R0, np.eye(3))
        # P2 = K · [R | 0]: R is the levelled frame, its y axis (down) along gravity
        R = np.linalg.inv(intr.K) @ P2[:, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(P2[:, 3], 0.0)
        np.testing.assert_allclose(R[:, 1], view.T_world_camera[:3, :3].T @ [0, 0, -1], atol=1e-9)
        assert abs(R[0, 1]) < 1e-9  # no roll: the image's x axis stays horizontal for these poses
        assert cv2.imread(str(out / "image_2" / f"{frame}.png")).shape == (intr.height, intr.width, 3)
        ours = [e for e in view.labels()["objects"] if e["box_2d_px"] is not None and e["visibility"] >= 0.1]
        lines = (out / "label_2" / f"{frame}.txt").read_text().splitlines()
        assert len(lines) == len(ours)
        for line, entry in zip(lines, ours):
            f = line.split()
            assert len(f) == 15
            typ, trunc, occ = f[0], float(f[1]), int(f[2])
            alpha, bbox = float(f[3]), np.array(f[4:8], float)
            h, w, l, x, y, z, ry = (float(v) for v in f[8:15])
            assert typ == ("red_mug" if "mug" in entry["name"].lower() else "Chair")
            np.testing.assert_allclose([l, w, h], entry["dimensions_m"], atol=1e-4)
            assert occ in (0, 1, 2) and trunc == pytest.approx(entry["truncation"], abs=1e-4)
            assert alpha == pytest.approx(math.remainder(ry - math.atan2(x, z), 2 * math.pi), abs=2e-4)
            corners = _kitti_corners(h, w, l, x, y, z, ry)
            # Same solid as our box (corner order differs): compare as sets, in the camera frame.
            ours_c = np.asarray(entry["corners_camera_m"])
            d = np.linalg.norm((corners @ R.T)[:, None, :] - ours_c[None, :, :], axis=2)
            assert d.min(axis=1).max() < 1e-3
            px = (P2 @ np.hstack([corners, np.ones((8, 1))]).T).T
            px = px[:, :2] / px[:, 2:3]
            proj_box = [px[:, 0].min(), px[:, 1].min(), px[:, 0].max(), px[:, 1].max()]
            clipped = [max(0, proj_box[0]), max(0, proj_box[1]), min(intr.width - 1, proj_box[2]),
                       min(intr.height - 1, proj_box[3])]
            np.testing.assert_allclose(bbox, clipped, atol=0.02)
            iou = _box_iou(clipped, bbox)
            assert iou >= 0.95, (frame, entry["id"], iou)
            if ious is not None:
                ious.append(iou)
            checked += 1
    return checked


def test_kitti_box_projects_onto_its_2d_box(session_path, tmp_path):
    summary = export_session(session_path, "kitti", tmp_path / "kitti", QUIET)
    assert _check_kitti(tmp_path / "kitti", session_path, INTR) == summary.annotations >= 6


def test_kitti_exact_under_a_tilted_camera(tilted_session_path, tmp_path):
    """The devkit's own geometry (corners from h w l x y z ry, projected with P2) covers the 2D box."""
    summary = export_session(tilted_session_path, "kitti", tmp_path / "kitti", QUIET)
    ious = []
    assert _check_kitti(tmp_path / "kitti", tilted_session_path, INTR, ious) == summary.annotations >= 8
    assert min(ious) > 0.999
    P2, _ = _read_kitti_calib(tmp_path / "kitti" / "calib" / "000000.txt")
    assert not np.allclose(P2[:, :3], INTR.K)  # the tilt is in P2


def test_kitti_with_lens_distortion_undistorts_images(tmp_path):
    intr = CameraIntrinsics(160, 120, su.intrinsics(160, 120, 130.0).K, np.array([0.08, -0.02, 0, 0, 0.0]))
    small = su.intrinsics(160, 120, 130.0)
    objects = _objects()
    with SessionWriter(tmp_path / "s", intr, objects, session_id="d") as w:
        for T in _poses()[:2]:
            # the renderer is pinhole; the frame claims distortion so the export must undistort
            frame = su.render(objects, T, small)
            w.write_view(type(frame)(0, frame.color_rgb, frame.depth_mm, intr), T)
    summary = export_session(tmp_path / "s" / "d", "kitti", tmp_path / "k", QUIET)
    assert summary.annotations >= 3
    assert _check_kitti(tmp_path / "k", tmp_path / "s" / "d", intr) == summary.annotations
    raw = cv2.imread(str(tmp_path / "s" / "d" / "views" / "000001" / "color.png"))
    exported = cv2.imread(str(tmp_path / "k" / "image_2" / "000000.png"))
    np.testing.assert_array_equal(exported, cv2.undistort(raw, intr.K, intr.distortion))


def test_objectron_keypoints_follow_objectron_vertex_order(session_path, tmp_path):
    from labelbot.service.geometry.lens import project_points

    export_session(session_path, "objectron", tmp_path / "o", QUIET)
    doc = json.loads((tmp_path / "o" / "objectron.json").read_text())
    _, expected = _expected(session_path)
    unit = np.array([[0, 0, 0]] + [[sx, sy, sz] for sx in (-.5, .5) for sy in (-.5, .5) for sz in (-.5, .5)])
    n = 0
    for view in doc["views"]:
        assert (tmp_path / "o" / view["image"]).is_file()
        assert len(view["objects"]) == len(expected[view["view_id"]])
        for obj, (_, _, entry) in zip(view["objects"], expected[view["view_id"]]):
            kp = np.array(obj["keypoints_3d"])
            R, t, s = np.array(obj["rotation"]), np.array(obj["translation"]), np.array(obj["scale"])
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
            np.testing.assert_allclose((kp - t) @ R / s, unit, atol=1e-9)   # Objectron's unit box
            np.testing.assert_allclose(R[:, 1], np.asarray(entry["T_camera_object"])[:3, 2], atol=1e-9)  # y_o up
            np.testing.assert_allclose(kp[0], np.mean(entry["corners_camera_m"], axis=0), atol=1e-9)
            np.testing.assert_allclose(obj["keypoints_2d_px"], project_points(kp, INTR), atol=1e-6)
            k2 = np.array(obj["keypoints_2d"])
            np.testing.assert_allclose(k2[:, 0], (np.array(obj["keypoints_2d_px"])[:, 0] + 0.5) / INTR.width)
            n += 1
    assert n >= 6


def test_cli_export_refuses_non_empty_out_and_stays_quiet_off_a_terminal(session_path, tmp_path, capsys):
    out = tmp_path / "cli"
    assert cli_main(["export", str(session_path), "--format", "coco", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "exported 3 images" in err and "%|" not in err  # no progress bar when stderr is no TTY
    assert cli_main(["export", str(session_path), "--format", "coco", "--out", str(out)]) == 2
    assert "not empty" in capsys.readouterr().err
    assert cli_main(["export", str(session_path), "--format", "yolo", "--out", str(out), "--force",
                     "--quiet"]) == 0   # an empty split is said even with --quiet: one line
    assert capsys.readouterr().err.startswith("labelbot export: the val split is empty: 3 views in 1 session group")
    assert cli_main(["export", str(session_path), "--format", "yolo", "--out", str(out), "--force",
                     "--quiet", "--split", "1,0"]) == 0
    assert capsys.readouterr().err == ""
    assert cli_main(["export", str(tmp_path / "missing"), "--format", "kitti", "--out", str(tmp_path / "k")]) == 2
    assert "dataset.json is missing" in capsys.readouterr().err
