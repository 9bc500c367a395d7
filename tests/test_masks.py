"""Instance masks: against the simulator renderer's true object ids, the RLE and polygon encodings
read by pycocotools, the session files, the COCO and YOLO segment exports."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import scene_util as su

from labelbot.service.cli import main as cli_main
from labelbot.service.dataset.export import ExportOptions, export_session
from labelbot.service.dataset.instances import object_mask
from labelbot.service.dataset.session import SessionWriter, load_session
from labelbot.service.geometry.masks import (
    MASK_METHODS,
    MaskBox,
    instance_masks,
    mask_iou,
    mask_polygon,
    rle_decode,
    rle_encode,
)
from labelbot.wire.spatial import invert_T

INTR = su.intrinsics(320, 240, 260.0)
QUIET = ExportOptions(progress=False)


# ------------------------------------------------------------------ against the renderer's truth

def _sim_views(noise: bool, box_error_m: float, seed: int):
    """room_objects at half resolution: every stop's frame, true instance ids and the scene's boxes
    moved by ``box_error_m`` (a refined box's error) in a random horizontal direction."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld

    world = SimWorld(Scene.load("room_objects", overrides={"noise": noise}), seed)
    world.set_dialog_state("scan", 0.0)        # the person steps out of the way
    rng = np.random.default_rng(seed)
    t = 5.0
    for goal in [None, *world.stop_goals()]:
        if goal is not None:
            world.send_goal(goal, t)
            t += 40.0
        world.step(t)
        T_cw = invert_T(world.T_world_camera_true(t))
        boxes = []
        for o in world.objects:
            T = o.T_world_object.copy()
            a = rng.uniform(0, 2 * np.pi)
            T[:2, 3] += box_error_m * np.array([np.cos(a), np.sin(a)])
            boxes.append(MaskBox(T_cw @ T, o.dimensions_m))
        yield world.render(t), world.instance_image(t), world.object_visibility(t), boxes


@pytest.mark.parametrize("method, median_min, min_min", [("grabcut", 0.95, 0.8), ("depth", 0.80, 0.4)])
def test_masks_match_the_renderers_true_object_pixels(method, median_min, min_min):
    ious = []
    for seed in (0, 1):
        for frame, truth, seen, boxes in _sim_views(noise=True, box_error_m=0.01, seed=seed):
            ids = instance_masks(frame.depth_mm, frame.color_rgb, frame.intrinsics, boxes, method)
            assert ids.dtype == np.uint8 and ids.shape == truth.shape
            for k in range(len(boxes)):
                true = truth == k + 1
                if seen[k] >= 0.5 and true.sum() >= 400 and (frame.depth_mm[true] > 0).mean() > 0.5:
                    ious.append(mask_iou(ids == k + 1, true))
    assert len(ious) >= 20
    assert np.median(ious) >= median_min
    assert np.min(ious) > min_min


def test_colour_repairs_the_ragged_depth_edges():
    """GrabCut recovers the object's edge pixels that the depth image drops or smears."""
    better = []
    for frame, truth, seen, boxes in _sim_views(noise=True, box_error_m=0.0, seed=2):
        g = instance_masks(frame.depth_mm, frame.color_rgb, frame.intrinsics, boxes, "grabcut")
        d = instance_masks(frame.depth_mm, frame.color_rgb, frame.intrinsics, boxes, "depth")
        for k in range(len(boxes)):
            true = truth == k + 1
            if seen[k] >= 0.5 and true.sum() >= 400:
                better.append(mask_iou(g == k + 1, true) - mask_iou(d == k + 1, true))
    assert np.median(better) > 0.02


def test_pixels_of_another_box_and_the_floor_are_not_the_object():
    # the chair stands right behind the mug, seen from the front: its box must not take mug pixels
    mug = su.box_on_floor("mug", [0.3, 0.3, 0.25], 2.0, 0.0, 0.0)
    chair = su.box_on_floor("chair", [0.5, 0.5, 0.8], 2.45, 0.05, 0.0)
    T_wc = su.camera_pose(0.5, 0.0, 1.0, 0.0, 0.35)
    frame = su.render([mug, chair], T_wc, INTR)
    T_cw = invert_T(T_wc)
    boxes = [MaskBox(T_cw @ o.T_world_object, o.dimensions_m) for o in (mug, chair)]
    ids = instance_masks(frame.depth_mm, frame.color_rgb, INTR, boxes, "grabcut")
    # the truth of this ray caster: which box each pixel's ray hits first
    truth = _ray_cast_ids([mug, chair], T_wc)
    for k in (0, 1):
        assert mask_iou(ids == k + 1, truth == k + 1) > 0.95
    assert ((ids > 0) & (truth == 0)).sum() < 0.01 * (truth > 0).sum()    # no floor taken


def _ray_cast_ids(objects, T_wc):
    v, u = np.mgrid[0:INTR.height, 0:INTR.width]
    rays = np.stack([(u - INTR.cx) / INTR.fx, (v - INTR.cy) / INTR.fy, np.ones_like(u, float)], -1).reshape(-1, 3)
    dirs = rays @ T_wc[:3, :3].T
    best = np.full(len(dirs), np.inf)
    ids = np.zeros(len(dirs), np.uint8)
    for k, o in enumerate(objects):
        t, _ = su._ray_box(T_wc[:3, 3], dirs, o.T_world_object, o.dimensions_m / 2.0)
        nearer = t < best
        best[nearer], ids[nearer] = t[nearer], k + 1
    return ids.reshape(INTR.height, INTR.width)


def test_no_boxes_or_off_give_an_empty_image_and_a_bad_method_is_refused():
    frame = su.render([], su.camera_pose(0.0, 0.0, 1.0, 0.0, 0.3), INTR)
    assert not instance_masks(frame.depth_mm, frame.color_rgb, INTR, [], "grabcut").any()
    box = MaskBox(np.eye(4), np.ones(3))
    assert not instance_masks(frame.depth_mm, frame.color_rgb, INTR, [box], "off").any()
    with pytest.raises(ValueError, match="unknown mask method"):
        instance_masks(frame.depth_mm, frame.color_rgb, INTR, [box], "sam")


def test_config_offers_exactly_the_mask_methods():
    from labelbot.service.config.sections import DatasetConfig
    from labelbot.wire.setting import declared
    (masks,) = [s for f, s in declared(DatasetConfig) if f.name == "masks"]
    assert masks.choices == MASK_METHODS
    assert DatasetConfig().masks in MASK_METHODS


# ------------------------------------------------------------------ encodings

@pytest.mark.parametrize("shape", [(1, 1), (7, 5), (240, 320)])
def test_rle_is_cocos_uncompressed_rle(shape):
    from pycocotools import mask as cocomask
    rng = np.random.default_rng(sum(shape))
    for fill in (0.0, 1.0, 0.3):
        m = rng.random(shape) < fill
        m[0, 0] = bool(fill > 0.5)
        rle = rle_encode(m)
        assert rle["size"] == list(shape) and sum(rle["counts"]) == m.size
        coco = cocomask.frPyObjects(rle, *shape)
        np.testing.assert_array_equal(cocomask.decode(coco).astype(bool), m)
        assert int(cocomask.area(coco)) == int(m.sum())
        np.testing.assert_array_equal(rle_decode(json.loads(json.dumps(rle))), m)
    with pytest.raises(ValueError):
        rle_decode({"size": [2, 2], "counts": [1, 2]})


def test_polygon_traces_the_pixel_edges_of_the_largest_part():
    m = np.zeros((50, 60), bool)
    m[10:30, 5:25] = True         # 20 x 20
    m[40:42, 50:52] = True        # a small second part: left out
    poly = mask_polygon(m)
    assert poly is not None and poly.min(axis=0).tolist() == [5.0, 10.0] and poly.max(axis=0).tolist() == [25.0, 30.0]
    assert cv2.contourArea(poly.astype(np.float32)) == pytest.approx(400.0)
    assert mask_polygon(np.zeros((4, 4), bool)) is None


# ------------------------------------------------------------------ session files and exports

def _objects():
    return [su.box_on_floor("red mug", [0.3, 0.2, 0.25], 2.2, 0.3, 0.4),
            su.box_on_floor("Chair", [0.5, 0.45, 0.8], 3.0, -0.6, -0.3)]


def _poses():
    return [su.camera_pose(0.0, 0.0, 0.9, 0.0, 0.25), su.camera_pose(0.4, 0.3, 0.9, -0.15, 0.25)]


def _session(root, masks="grabcut", sid="masks"):
    objects = _objects()
    with SessionWriter(root, INTR, objects, session_id=sid) as w:
        w.masks = masks
        for k, T in enumerate(_poses()):
            w.write_view(su.render(objects, T, INTR, stamp_ns=k), T)
            assert ("masks" in w.last_timings) == (masks != "off")
    return root / sid


@pytest.fixture(scope="module")
def masked(tmp_path_factory):
    return _session(tmp_path_factory.mktemp("masked"))


@pytest.fixture(scope="module")
def unmasked(tmp_path_factory):
    return _session(tmp_path_factory.mktemp("unmasked"), masks="off", sid="nomasks")


def test_session_has_an_instance_png_and_an_rle_per_object(masked):
    session = load_session(masked)
    for view, T in zip(session.views, _poses()):
        labels = view.labels()
        assert labels["instances"] == "instances.png" and labels["mask_method"] == "grabcut"
        ids = view.instances()
        assert ids is not None and ids.dtype == np.uint8 and ids.shape == (INTR.height, INTR.width)
        truth = _ray_cast_ids(_objects(), T)
        for k, entry in enumerate(labels["objects"]):
            m = object_mask(entry, INTR.width, INTR.height)
            assert entry["instance_id"] == k + 1
            np.testing.assert_array_equal(m, ids == k + 1)
            assert entry["mask_area_px"] == int(m.sum()) > 100
            assert mask_iou(m, truth == k + 1) > 0.95


def test_session_without_masks_loads_and_exports_coco_without_segmentation(unmasked, tmp_path):
    from pycocotools.coco import COCO
    view = load_session(unmasked).views[0]
    assert view.instances() is None and "mask" not in view.labels()["objects"][0]
    export_session(unmasked, "coco", tmp_path / "coco", QUIET)
    coco = COCO(str(tmp_path / "coco" / "annotations" / "instances_train.json"))
    for ann in coco.dataset["annotations"]:
        assert ann["segmentation"] == [] and ann["area"] == pytest.approx(ann["bbox"][2] * ann["bbox"][3])


def test_coco_segmentation_round_trip_through_pycocotools(masked, tmp_path):
    from pycocotools.coco import COCO
    summary = export_session(masked, "coco", tmp_path / "coco", QUIET)
    coco = COCO(str(tmp_path / "coco" / "annotations" / "instances_train.json"))
    session = load_session(masked)
    by_view = {v.id: v for v in session.views}
    checked = 0
    for ann in coco.dataset["annotations"]:
        img = coco.imgs[ann["image_id"]]
        ids = by_view[img["labelbot_view_id"]].instances()
        k = [e["id"] for e in by_view[img["labelbot_view_id"]].labels()["objects"]].index(ann["labelbot"]["object_id"])
        got = coco.annToMask(ann).astype(bool)
        np.testing.assert_array_equal(got, ids == k + 1)
        assert ann["area"] == int(got.sum()) > 0
        checked += 1
    assert checked == summary.annotations >= 3


def test_yolo_segment_labels_are_class_then_normalised_polygon(masked, tmp_path):
    summary = export_session(masked, "yolo", tmp_path / "seg", ExportOptions(progress=False, task="segment"))
    assert summary.annotations >= 3
    session = load_session(masked)
    names = ["red mug", "Chair"]
    for view in session.views:
        text = (tmp_path / "seg" / "labels" / "train" / f"{view.id}.txt").read_text()
        assert text.endswith("\n")
        lines = text.splitlines()
        entries = view.labels()["objects"]
        ids = view.instances()
        assert len(lines) == len(entries)
        for line, (k, entry) in zip(lines, enumerate(entries)):
            fields = line.split(" ")
            assert fields[0] == str(names.index(entry["name"]))        # an int class index, then pairs
            xy = np.array([float(f) for f in fields[1:]])
            assert xy.size % 2 == 0 and xy.size >= 6
            assert all(len(f.split(".")[1]) == 6 for f in fields[1:])
            assert np.all((xy >= 0) & (xy <= 1))
            poly = xy.reshape(-1, 2) * [INTR.width, INTR.height]
            # the polygon is on pixel edges: rasterise it at 4x and sample the pixel centres
            canvas = np.zeros((INTR.height * 4, INTR.width * 4), np.uint8)
            cv2.fillPoly(canvas, [np.round(poly * 4).astype(np.int32)], 1)
            filled = canvas[2::4, 2::4].astype(bool)
            assert mask_iou(filled, ids == k + 1) > 0.97
    # the detection labels are unchanged by the option
    export_session(masked, "yolo", tmp_path / "det", QUIET)
    det = (tmp_path / "det" / "labels" / "train" / "000001.txt").read_text().splitlines()
    assert all(len(line.split()) == 5 for line in det)


def test_yolo_segment_of_a_session_without_masks_is_one_line_and_exit_2(unmasked, tmp_path, capsys):
    rc = cli_main(["export", str(unmasked), "--format", "yolo", "--task", "segment", "--out", str(tmp_path / "y"),
                   "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "no instance masks" in err and "Traceback" not in err
    rc = cli_main(["export", str(unmasked), "--format", "coco", "--task", "segment", "--out", str(tmp_path / "c"),
                   "--quiet"])
    assert rc == 2 and "yolo only" in capsys.readouterr().err


def test_a_damaged_mask_is_one_clear_error(masked, tmp_path, capsys):
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(masked, copy)
    path = copy / "views" / "000001" / "labels.json"
    labels = json.loads(path.read_text())
    labels["objects"][0]["mask"]["counts"] = [1, 2, 3]
    path.write_text(json.dumps(labels))
    rc = cli_main(["export", str(copy), "--format", "coco", "--out", str(tmp_path / "c"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "mask of" in err and "Traceback" not in err
