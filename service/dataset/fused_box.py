"""The final box of a taught object from every saved view of its session (read only).

After the scan, :func:`fused_final_box` reads each view's depth image and the box pose the view was
labeled with (its ``labels.json``), keeps the views whose pose the refinement confirmed (the
labeling view and the ``refined`` ones of ``objects/<id>.json`` → ``refinement``; every view when
the session has no refinement records), carries the points near the box into the object frame and
refits the box once (:func:`labelbot.service.geometry.snap.final_box`). It writes nothing: the
result is the new box per view, for a relabel of the session.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from labelbot.service.dataset.session import DatasetError, Session
from labelbot.service.geometry.refine import box_cloud
from labelbot.service.geometry.snap import FinalBox, ObjectView, SnapSettings, final_box

# the depth points within this of the box (all sides) are read from each view
READ_MARGIN_M = 0.12
TRUSTED = ("reference", "refined")


@dataclass
class SessionFinalBox:
    """The refit (``box``) and the views it was made from, in the order of ``box.T_world_object_per_view``."""

    object_id: str
    view_ids: list[str]
    box: FinalBox
    skipped: dict[str, str]           # view id -> why its points were not used


def _label_entry(labels: dict, object_id: str) -> dict | None:
    return next((o for o in labels.get("objects", []) if o.get("id") == object_id), None)


def fused_final_box(session: Session, object_id: str, settings: SnapSettings | None = None) -> SessionFinalBox:
    """The box of ``object_id`` refit from the views of ``session`` that show it at a trusted pose.

    Raises ``DatasetError`` when the object is not in the session. A view whose depth cannot be
    read or whose box is not in front of the camera is skipped (named in ``skipped``).
    """
    import cv2

    obj = next((o for o in session.objects if o.id == object_id), None)
    if obj is None:
        raise DatasetError(f"no object {object_id!r} in session {session.session_id}")
    details_path = session.path / "objects" / f"{object_id}.json"
    records: dict = {}
    if details_path.is_file():
        records = json.loads(details_path.read_text()).get("refinement", {}) or {}
    views, ids, skipped = [], [], {}
    for v in session.views:
        rec = records.get(v.id)
        if records and (rec is None or rec.get("used") not in TRUSTED):
            skipped[v.id] = f"box pose from SLAM ({(rec or {}).get('reason') or 'no refinement record'})"
            continue
        entry = _label_entry(v.labels(), object_id)
        if entry is None:
            skipped[v.id] = "not labeled in this view"
            continue
        depth = cv2.imread(str(v.depth_path), cv2.IMREAD_UNCHANGED)
        if depth is None:
            skipped[v.id] = "depth.png unreadable"
            continue
        # the pose the view was labeled with (its T_camera_object; the entry's T_world_object is the
        # object's taught pose, not the refined one)
        T_wo = np.asarray(v.T_world_camera, float) @ np.asarray(entry["T_camera_object"], float)
        pts = box_cloud(depth, session.camera, v.T_world_camera, T_wo, entry["dimensions_m"], READ_MARGIN_M)
        if pts is None or len(pts) == 0:
            skipped[v.id] = "box not in front of the camera"
            continue
        views.append(ObjectView(pts, np.asarray(v.T_world_camera, float), T_wo))
        ids.append(v.id)
    return SessionFinalBox(object_id, ids, final_box(views, obj.dimensions_m, settings), skipped)
