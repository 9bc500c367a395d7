"""Objectron-style 9-keypoint boxes: one ``objectron.json`` per session and the images in ``images/``.

Objectron's box frame has y up and z towards the box front; its keypoint 0 is the centre and
keypoints 1..8 are the unit-box vertices with (x, y, z) signs ordered x slowest, z fastest:
1 (−,−,−) 2 (−,−,+) 3 (−,+,−) 4 (−,+,+) 5 (+,−,−) 6 (+,−,+) 7 (+,+,−) 8 (+,+,+).
From our object frame (x length, y width, z up): x_o = x, y_o = z, z_o = −y, so
``scale = [length, height, width]``, ``rotation = R_camera_object · R_ours_objectron`` and
keypoint k is our corner ``OBJECTRON_TO_OURS[k]`` (0 = centre):
1→3, 2→0, 3→7, 4→4, 5→2, 6→1, 7→6, 8→5.
3D keypoints are in our camera optical frame (x right, y down, z forward; metres), not ARKit's.
``keypoints_2d`` are (u+0.5)/W, (v+0.5)/H, depth z in metres; ``keypoints_2d_px`` our pixels
(null behind the camera).

``annotations.pbdata`` is the same in Objectron's own protobuf ``Sequence`` (objectron_schema.py),
in ARKit's conventions: the world has y up (x_a = −y, y_a = z, z_a = −x of our z-up world), the
camera x right, y up, z backwards (= our optical frame with y and z negated).
``objects[i]``: ``id`` = i, ``category`` = the class name, ``type`` BOUNDING_BOX, ``method``
ANNOTATION, ``rotation`` (3×3 row-major), ``translation``, ``scale`` of the box in that world and
the 9 unit-box ``keypoints`` (box = rotation · scale · keypoint + translation).
``frame_annotations[k]``: ``frame_id`` = k (the k-th exported view), ``timestamp`` in seconds,
``camera``: ``transform`` = T_world_camera (4×4 row-major, ARKit frames), ``view_matrix`` its
inverse, ``intrinsics`` = K with the principal point +0.5 px (pixel-edge origin, as
``point_2d``), ``image_resolution_width/height``, ``projection_matrix`` the OpenGL projection of K
(near 0.05 m, far 100 m; point_2d = ((1 + ndc_x)/2, (1 − ndc_y)/2)), ``tracking_state`` NORMAL;
``annotations``: per kept object ``object_id``, ``visibility`` and 9 ``keypoints`` with ``id``
0..8, ``point_3d`` in the ARKit camera frame (metres, z < 0 in front) and ``point_2d`` =
((u+0.5)/W, (v+0.5)/H, depth = distance along the optical axis in metres).
"""
from __future__ import annotations

import pathlib

import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from labelbot.service.dataset.export.common import (
    ExportOptions,
    ExportSummary,
    class_index,
    class_names,
    iter_views,
    kept_objects,
    place_image,
)
from labelbot.service.dataset.export.objectron_schema import objectron_classes
from labelbot.service.dataset.session import Session
from labelbot.service.geometry.cuboid import CORNER_SIGNS
from labelbot.service.geometry.lens import project_points

# p_arkit_world = R_ARWORLD_WORLD @ p_world (ARKit's world: y up; ours: z up).
R_ARWORLD_WORLD = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
# p_arkit_camera = R_ARCAMERA_OPTICAL @ p_optical (ARKit camera: x right, y up, z backwards).
R_ARCAMERA_OPTICAL = np.diag([1.0, -1.0, -1.0])
PROJECTION_NEAR_M, PROJECTION_FAR_M = 0.05, 100.0
PBDATA_NAME = "annotations.pbdata"
UNIT_KEYPOINTS = np.array([[0.0, 0.0, 0.0]] + [[sx, sy, sz] for sx in (-0.5, 0.5) for sy in (-0.5, 0.5)
                                               for sz in (-0.5, 0.5)])

# Columns: the Objectron axes expressed in our object frame (p_ours = R_OURS_OBJECTRON @ p_objectron).
R_OURS_OBJECTRON = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _objectron_to_ours() -> tuple[int, ...]:
    order = [0]
    for k in range(8):
        signs_o = np.array([1 if k & 4 else -1, 1 if k & 2 else -1, 1 if k & 1 else -1])
        ours = R_OURS_OBJECTRON @ signs_o
        order.append(1 + int(np.flatnonzero(np.all(CORNER_SIGNS == ours, axis=1))[0]))
    return tuple(order)


# Index into [centre, our corner 0..7] for each Objectron keypoint 0..8.
OBJECTRON_TO_OURS_KEYPOINT = _objectron_to_ours()
OBJECTRON_TO_OURS = tuple(-1 if i == 0 else i - 1 for i in OBJECTRON_TO_OURS_KEYPOINT)  # -1 = centre


def objectron_keypoints_3d(T_camera_object: np.ndarray, dimensions_m: npt.ArrayLike) -> np.ndarray:
    """The 9 keypoints ``(9, 3)`` in the camera frame, Objectron order."""
    T = np.asarray(T_camera_object, dtype=np.float64)
    local = np.vstack([np.zeros(3), CORNER_SIGNS * (np.asarray(dimensions_m, float) / 2.0)])
    ours = local @ T[:3, :3].T + T[:3, 3]
    return ours[list(OBJECTRON_TO_OURS_KEYPOINT)]


def arkit_camera_transform(T_world_camera: np.ndarray) -> np.ndarray:
    """ARKit's ``camera.transform``: the ARKit camera's pose in ARKit's (y-up) world."""
    T = np.eye(4)
    T[:3, :3] = R_ARWORLD_WORLD @ np.asarray(T_world_camera, float)[:3, :3] @ R_ARCAMERA_OPTICAL.T
    T[:3, 3] = R_ARWORLD_WORLD @ np.asarray(T_world_camera, float)[:3, 3]
    return T


def gl_projection(K: np.ndarray, width: int, height: int, near_m: float = PROJECTION_NEAR_M,
                  far_m: float = PROJECTION_FAR_M) -> np.ndarray:
    """The OpenGL projection (ARKit camera frame → clip space) of pinhole K (our pixel centres)."""
    fx, fy = float(K[0, 0]), float(K[1, 1])
    cx, cy = float(K[0, 2]) + 0.5, float(K[1, 2]) + 0.5          # pixel-edge origin
    return np.array([[2 * fx / width, 0.0, 1.0 - 2 * cx / width, 0.0],
                     [0.0, 2 * fy / height, 2 * cy / height - 1.0, 0.0],
                     [0.0, 0.0, -(far_m + near_m) / (far_m - near_m), -2 * far_m * near_m / (far_m - near_m)],
                     [0.0, 0.0, -1.0, 0.0]])


def _sequence_bytes(session: Session, views: list[dict], names: list[str]) -> bytes:

    classes = objectron_classes()
    seq = classes["Sequence"]()
    object_ids = {obj.id: i for i, obj in enumerate(session.objects)}
    for i, obj in enumerate(session.objects):
        T = np.asarray(obj.T_world_object, float)
        o = seq.objects.add(id=i, category=names[class_index(names, obj.name)], type=1, method=1)  # BOUNDING_BOX, ANNOTATION
        o.rotation.extend((R_ARWORLD_WORLD @ T[:3, :3] @ R_OURS_OBJECTRON).ravel().tolist())
        o.translation.extend((R_ARWORLD_WORLD @ T[:3, 3]).tolist())
        dims = obj.dimensions_m
        o.scale.extend([float(dims[0]), float(dims[2]), float(dims[1])])
        for kp in UNIT_KEYPOINTS:
            o.keypoints.add(x=float(kp[0]), y=float(kp[1]), z=float(kp[2]))
    cam = session.camera
    K_edge = np.asarray(cam.K, float).copy()
    K_edge[:2, 2] += 0.5
    projection = gl_projection(cam.K, cam.width, cam.height)
    for k, view in enumerate(views):
        frame = seq.frame_annotations.add(frame_id=k, timestamp=float(view["stamp_ns"]) * 1e-9)
        transform = arkit_camera_transform(np.asarray(view["T_world_camera"], float))
        c = frame.camera
        c.tracking_state = 3                                                     # NORMAL
        c.transform.extend(transform.ravel().tolist())
        c.view_matrix.extend(np.linalg.inv(transform).ravel().tolist())
        c.intrinsics.extend(K_edge.ravel().tolist())
        c.projection_matrix.extend(projection.ravel().tolist())
        c.image_resolution_width, c.image_resolution_height = cam.width, cam.height
        for obj in view["objects"]:
            ann = frame.annotations.add(object_id=object_ids.get(obj["id"], -1),
                                        visibility=float(obj.get("visibility") or 0.0))
            kp3 = np.asarray(obj["keypoints_3d"], float) @ R_ARCAMERA_OPTICAL.T
            for j, (p3, p2) in enumerate(zip(kp3, obj["keypoints_2d"])):
                kp = ann.keypoints.add(id=j)
                kp.point_3d.x, kp.point_3d.y, kp.point_3d.z = (float(v) for v in p3)
                if p2 is not None:
                    kp.point_2d.x, kp.point_2d.y, kp.point_2d.depth = (float(v) for v in p2)
    return bytes(seq.SerializeToString())


def export_objectron(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:
    cam = session.camera
    images_dir = out_dir / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    views, n_ann = [], 0
    for view, data in iter_views(session, options, "objectron"):
        file_name = f"images/{view.id}.png"
        place_image(view.color_path, out_dir / file_name, options.link)
        objects = []
        for entry in kept_objects(data, options):
            T = np.asarray(entry["T_camera_object"], dtype=np.float64)
            kp3 = objectron_keypoints_3d(T, entry["dimensions_m"])
            front = kp3[:, 2] > 1e-6
            px = np.full((9, 2), np.nan)
            if front.any():
                px[front] = project_points(kp3[front], cam)
            norm = np.column_stack([(px[:, 0] + 0.5) / cam.width, (px[:, 1] + 0.5) / cam.height, kp3[:, 2]])
            dims = np.asarray(entry["dimensions_m"], float)
            objects.append({
                "id": entry["id"], "name": entry["name"], "owner": entry.get("owner", ""),
                "place": entry.get("place", ""),
                "keypoints_3d": kp3.tolist(),
                "keypoints_2d_px": [p.tolist() if f else None for p, f in zip(px, front)],
                "keypoints_2d": [p.tolist() if f else None for p, f in zip(norm, front)],
                "rotation": (T[:3, :3] @ R_OURS_OBJECTRON).tolist(),
                "translation": T[:3, 3].tolist(),
                "scale": [float(dims[0]), float(dims[2]), float(dims[1])],
                "visibility": entry.get("visibility"), "truncation": entry.get("truncation"),
            })
        n_ann += len(objects)
        views.append({"view_id": view.id, "split": options.split_of(view.id),
                      "image": file_name, "width": cam.width, "height": cam.height,
                      "stamp_ns": data.get("stamp_ns", view.stamp_ns),
                      "T_world_camera": np.asarray(view.T_world_camera).tolist(), "objects": objects})
    doc = {
        "format": "labelbot-objectron", "version": 1, "session_id": session.session_id,
        "keypoint_order": ["centre"] + [f"objectron vertex {k} = our corner {OBJECTRON_TO_OURS[k]}" for k in range(1, 9)],
        "camera_frame": "optical: x right, y down, z forward (metres)",
        "camera": {"width": cam.width, "height": cam.height, "K": cam.K.tolist(), "distortion": cam.distortion.tolist()},
        "views": views,
    }
    atomic_write_json(out_dir / "objectron.json", doc, indent=None)
    atomic_write_bytes(out_dir / PBDATA_NAME, _sequence_bytes(session, views, class_names(session, options)))
    (out_dir / "index").mkdir(exist_ok=True)     # Objectron's split lists: one name per line
    for split in options.split_names():
        atomic_write_text(out_dir / "index" / f"{split}.txt",
                          "".join(v["view_id"] + "\n" for v in views if v["split"] == split))
    return ExportSummary("objectron", out_dir, len(views), n_ann)
