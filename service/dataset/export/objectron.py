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
"""
from __future__ import annotations

import pathlib

import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.atomic import atomic_write_json
from labelbot.service.dataset.export.common import ExportOptions, ExportSummary, iter_views, kept_objects, place_image
from labelbot.service.dataset.session import Session
from labelbot.service.geometry.cuboid import CORNER_SIGNS
from labelbot.service.geometry.lens import project_points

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
        views.append({"view_id": view.id, "image": file_name, "width": cam.width, "height": cam.height,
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
    return ExportSummary("objectron", out_dir, len(views), n_ann)
