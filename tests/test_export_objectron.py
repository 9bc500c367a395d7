"""Objectron export: the protobuf ``Sequence`` decoded with a protobuf build of Objectron's schema and
checked against our labels, the box scored by 3D IoU.

The 3D IoU here is an independent exact method, not Objectron's code: the intersection of two
convex boxes is the intersection of their facet half-spaces (scipy's HalfspaceIntersection around
a Chebyshev centre found by linear programming), its volume the convex hull's. Objectron's own
IoU (Sutherland–Hodgman clipping of each box's faces by the other, then the hull volume) computes
the same exact quantity.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from test_export import INTR, QUIET, _make_session, _tilted_poses

from labelbot.service.dataset.export import export_session
from labelbot.service.dataset.export.objectron import OBJECTRON_TO_OURS_KEYPOINT, PBDATA_NAME
from labelbot.service.dataset.export.objectron_schema import objectron_classes
from labelbot.service.dataset.session import load_session

# ARKit camera (x right, y up, z backwards) from our optical frame (x right, y down, z forward).
R_ARCAM_OPT = np.diag([1.0, -1.0, -1.0])
# ARKit world (y up) from ours (z up): x_a = -y, y_a = z, z_a = -x.
R_ARWORLD_WORLD = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
UNIT = np.array([[0, 0, 0]] + [[sx, sy, sz] for sx in (-.5, .5) for sy in (-.5, .5) for sz in (-.5, .5)])


def iou_3d(vertices_a: np.ndarray, vertices_b: np.ndarray) -> float:
    """Exact IoU of two convex polytopes given by their vertices."""
    hull_a, hull_b = ConvexHull(vertices_a), ConvexHull(vertices_b)
    halfspaces = np.vstack([hull_a.equations, hull_b.equations])    # A x + b <= 0
    A, b = halfspaces[:, :3], halfspaces[:, 3]
    norms = np.linalg.norm(A, axis=1)
    # Chebyshev centre: max r with A x + r |A| <= -b
    res = linprog(np.r_[0, 0, 0, -1.0], A_ub=np.c_[A, norms], b_ub=-b, bounds=[(None, None)] * 3 + [(0, None)])
    if not res.success or res.x[3] <= 1e-12:
        return 0.0
    inter = ConvexHull(HalfspaceIntersection(halfspaces, res.x[:3]).intersections).volume
    return inter / (hull_a.volume + hull_b.volume - inter)


def test_iou_3d_of_known_boxes():
    cube = UNIT[1:]
    assert iou_3d(cube, cube) == pytest.approx(1.0)
    assert iou_3d(cube, cube + [0.5, 0, 0]) == pytest.approx(1 / 3)
    assert iou_3d(cube, cube + [2.0, 0, 0]) == 0.0


@pytest.fixture(scope="module")
def tilted(tmp_path_factory):
    return _make_session(tmp_path_factory.mktemp("otilted"), INTR, _tilted_poses(), "tilted")


def test_objectron_pbdata_is_objectrons_sequence(tilted, tmp_path):
    summary = export_session(tilted, "objectron", tmp_path / "o", QUIET)
    raw = (tmp_path / "o" / PBDATA_NAME).read_bytes()
    seq = objectron_classes()["Sequence"].FromString(raw)
    doc = json.loads((tmp_path / "o" / "objectron.json").read_text())
    session = load_session(tilted)

    # objects: the session's boxes in ARKit's y-up world, Objectron's unit keypoints
    assert [o.id for o in seq.objects] == list(range(len(session.objects)))
    assert [o.category for o in seq.objects] == ["red mug", "Chair", "red mug"]
    for o, ours in zip(seq.objects, session.objects):
        assert o.type == 1 and o.method == 1 and len(o.keypoints) == 9
        np.testing.assert_allclose([[k.x, k.y, k.z] for k in o.keypoints], UNIT)
        R = np.array(o.rotation).reshape(3, 3)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
        np.testing.assert_allclose(R[:, 1], [0, 1, 0], atol=1e-6)      # box y up = ARKit world y up
        L, W, H = ours.dimensions_m
        np.testing.assert_allclose(o.scale, [L, H, W], rtol=1e-6)

    assert len(seq.frame_annotations) == len(session.views) == len(doc["views"])
    ious, n = [], 0
    for k, (frame, view) in enumerate(zip(seq.frame_annotations, session.views)):
        assert frame.frame_id == k and frame.timestamp == pytest.approx(view.stamp_ns * 1e-9)
        cam = frame.camera
        assert (cam.image_resolution_width, cam.image_resolution_height) == (INTR.width, INTR.height)
        transform = np.array(cam.transform).reshape(4, 4)
        view_matrix = np.array(cam.view_matrix).reshape(4, 4)
        np.testing.assert_allclose(transform[:3, :3], R_ARWORLD_WORLD @ view.T_world_camera[:3, :3] @ R_ARCAM_OPT,
                                   atol=1e-6)
        np.testing.assert_allclose(transform[:3, 3], R_ARWORLD_WORLD @ view.T_world_camera[:3, 3], atol=1e-6)
        np.testing.assert_allclose(view_matrix @ transform, np.eye(4), atol=1e-5)
        np.testing.assert_allclose(transform[:3, 1] @ [0, 1, 0], np.cos(np.radians(20)), atol=1e-6)  # 20° tilt
        K = np.array(cam.intrinsics).reshape(3, 3)
        np.testing.assert_allclose(K[:2, 2], INTR.K[:2, 2] + 0.5, atol=1e-4)
        proj = np.array(cam.projection_matrix).reshape(4, 4)
        labels = {e["id"]: e for e in view.labels()["objects"]}
        assert len(frame.annotations) == len(doc["views"][k]["objects"]) >= 2
        for ann in frame.annotations:
            entry = labels[session.objects[ann.object_id].id]
            assert [kp.id for kp in ann.keypoints] == list(range(9))
            assert ann.visibility == pytest.approx(entry["visibility"], abs=1e-6)
            p3 = np.array([[kp.point_3d.x, kp.point_3d.y, kp.point_3d.z] for kp in ann.keypoints])
            p2 = np.array([[kp.point_2d.x, kp.point_2d.y, kp.point_2d.depth] for kp in ann.keypoints])
            assert np.all(p3[:, 2] < 0)                                   # in front of an ARKit camera
            # our corners, in Objectron's keypoint order, in the ARKit camera frame
            ours_opt = np.vstack([np.mean(entry["corners_camera_m"], axis=0), entry["corners_camera_m"]])
            ours_opt = ours_opt[list(OBJECTRON_TO_OURS_KEYPOINT)]
            np.testing.assert_allclose(p3, ours_opt @ R_ARCAM_OPT.T, atol=1e-5)
            iou = iou_3d(p3[1:], ours_opt[1:] @ R_ARCAM_OPT.T)
            ious.append(iou)
            # the sequence's world box through the frame's view matrix gives the same keypoints
            o = seq.objects[ann.object_id]
            world = (UNIT * np.array(o.scale)) @ np.array(o.rotation).reshape(3, 3).T + np.array(o.translation)
            cam_pts = (view_matrix @ np.c_[world, np.ones(9)].T).T[:, :3]
            np.testing.assert_allclose(cam_pts, p3, atol=1e-4)
            # point_2d: normalised from the top-left edge; depth along the optical axis
            corners_px = np.vstack([[np.nan, np.nan], entry["corners_px"]])[list(OBJECTRON_TO_OURS_KEYPOINT)]
            np.testing.assert_allclose(p2[1:, 0], (corners_px[1:, 0] + 0.5) / INTR.width, atol=1e-6)
            np.testing.assert_allclose(p2[1:, 1], (corners_px[1:, 1] + 0.5) / INTR.height, atol=1e-6)
            np.testing.assert_allclose(p2[:, 2], -p3[:, 2], atol=1e-6)
            # intrinsics and the OpenGL projection agree with point_2d
            uvw = (K @ (p3 @ R_ARCAM_OPT.T).T).T
            np.testing.assert_allclose(uvw[:, :2] / uvw[:, 2:] / [INTR.width, INTR.height], p2[:, :2], atol=1e-5)
            clip = (proj @ np.c_[p3, np.ones(9)].T).T
            ndc = clip[:, :3] / clip[:, 3:]
            np.testing.assert_allclose(np.c_[(1 + ndc[:, 0]) / 2, (1 - ndc[:, 1]) / 2], p2[:, :2], atol=1e-5)
            n += 1
    assert n == summary.annotations >= 8
    assert min(ious) == pytest.approx(1.0, abs=1e-5)
