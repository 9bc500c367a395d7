"""The final box of a taught object from every saved view of its session (read only).

After the scan, :func:`fused_final_box` reads each view's depth image and the box pose the view was
labeled with (its ``labels.json``), keeps the views whose pose the refinement confirmed (the
labeling view and the ``refined`` ones of ``objects/<id>.json`` → ``refinement``; every view when
the session has no refinement records), carries the points near the box into the object frame and
refits the box once (a side face takes no points from a view the refinement found loose along its
normal: ``weak_xy`` of its record) (:func:`labelbot.service.geometry.snap.final_box`); where the object is small in
the image its faces are then moved to its colour outlines
(:func:`labelbot.service.geometry.silhouette.fit_to_outlines`). It writes nothing: the result is the
new box of every view, for a relabel of the session.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

import cv2
import numpy as np

from labelbot.service.dataset.session import DatasetError, Session
from labelbot.service.geometry.refine import box_cloud
from labelbot.service.geometry.silhouette import OutlineFit, OutlineSettings, OutlineView, fit_to_outlines
from labelbot.service.geometry.snap import FinalBox, ObjectView, SnapSettings, final_box
from labelbot.wire.images import try_read_image
from labelbot.wire.spatial import invert_T

# the depth points within this of the box (all sides) are read from each view
READ_MARGIN_M = 0.12
TRUSTED = ("reference", "refined")


@dataclass
class SessionFinalBox:
    """The refit of one object: ``dimensions_m`` and ``T_object_final`` (the final box frame in the
    taught object frame); view ``v`` of the session is relabeled with ``T_world_object(v) ·
    T_object_final`` where ``T_world_object(v)`` is the pose it was labeled with. ``view_ids``: the
    views whose points made the refit; ``box``: the depth refit; ``outline``: the move to the colour
    outlines (small objects; None when no view showed it small)."""

    object_id: str
    view_ids: list[str]
    box: FinalBox
    outline: OutlineFit | None
    skipped: dict[str, str]           # view id -> why its points were not used
    dimensions_m: np.ndarray
    T_object_final: np.ndarray
    # view id -> the final box in the object frame of that view's label: T_object_final moved by
    # the view's offset from the alignment (the views whose points made the refit)
    T_object_final_per_view: dict[str, np.ndarray] = field(default_factory=dict)
    # view id -> the pose that view was labeled with (the same views)
    T_world_object_labeled: dict[str, np.ndarray] = field(default_factory=dict)

    def final_poses(self) -> dict[str, np.ndarray]:
        """View id -> the final box's ``T_world_object`` in that view, for the views whose points
        made the refit: its labeled pose moved by its own offset."""
        return {vid: self.T_world_object_for(T, vid) for vid, T in self.T_world_object_labeled.items()}

    def T_world_object_for(self, T_world_object_labeled: np.ndarray, view_id: str | None = None) -> np.ndarray:
        """The final pose of a view labeled with ``T_world_object_labeled``: with ``view_id`` one
        of ``view_ids``, moved by that view's own offset (the other views, and None: the common box)."""
        T = self.T_object_final_per_view.get(view_id, self.T_object_final) if view_id else self.T_object_final
        return np.asarray(T_world_object_labeled, float) @ T


def _label_entry(labels: dict, object_id: str) -> dict | None:
    return next((o for o in labels.get("objects", []) if o.get("id") == object_id), None)


def fused_final_box(session: Session, object_id: str, settings: SnapSettings | None = None,
                    outline: OutlineSettings | None = None, records: dict | None = None) -> SessionFinalBox:
    """The box of ``object_id`` refit from the views of ``session`` that show it at a trusted pose,
    then, where it is small in the image, moved to its colour outlines.

    ``records``: the refinement records (view id -> record) that go with the views' labels; default
    the session's ``objects/<id>.json`` as it is now. A caller reading an earlier state of the session
    (``revisions.original_session``: the scan's labels) passes that state's records, so that a view
    is trusted by the record of the pose it was labeled with.

    Raises ``DatasetError`` when the object is not in the session. A view whose depth cannot be
    read or whose box is not in front of the camera is skipped (named in ``skipped``).
    """

    obj = next((o for o in session.objects if o.id == object_id), None)
    if obj is None:
        raise DatasetError(f"no object {object_id!r} in session {session.session_id}")
    details_path = session.path / "objects" / f"{object_id}.json"
    if records is None:
        records = {}
        if details_path.is_file():
            records = json.loads(details_path.read_text()).get("refinement", {}) or {}
    views, ids, skipped, depths = [], [], {}, {}
    for v in session.views:
        rec = records.get(v.id)
        if records and (rec is None or rec.get("used") not in TRUSTED):
            skipped[v.id] = f"box pose from SLAM ({(rec or {}).get('reason') or 'no refinement record'})"
            continue
        entry = _label_entry(v.labels(), object_id)
        if entry is None:
            skipped[v.id] = "not labeled in this view"
            continue
        depth = try_read_image(v.depth_path, flags=cv2.IMREAD_UNCHANGED)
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
        loose = tuple((float(u[0]), float(u[1])) for u in (rec or {}).get("weak_xy") or ())
        slam = (rec or {}).get("T_world_object_slam")
        views.append(ObjectView(pts, np.asarray(v.T_world_camera, float), T_wo, loose,
                                None if slam is None else np.asarray(slam, float)))
        ids.append(v.id)
        depths[v.id] = depth
    box = final_box(views, obj.dimensions_m, settings)
    dims, T_final = box.dimensions_m, box.T_prior_final
    per_view = dict(zip(ids, box.T_prior_final_per_view))
    fit: OutlineFit | None = None
    by_id = {v.id: v for v in session.views}
    outline_views = []
    for vid, ov in zip(ids, views):
        bgr = try_read_image(by_id[vid].color_path)
        if bgr is None:
            continue
        T_cb = invert_T(ov.T_world_camera) @ ov.T_world_object @ per_view[vid]
        outline_views.append(OutlineView(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depths[vid], session.camera, T_cb))
    if outline_views:
        fit = fit_to_outlines(outline_views, dims, outline)
        if not fit.reason:
            dims, T_final = fit.dimensions_m, T_final @ fit.T_box_fitted
            per_view = {vid: T @ fit.T_box_fitted for vid, T in per_view.items()}
    labeled = {vid: ov.T_world_object for vid, ov in zip(ids, views)}
    return SessionFinalBox(object_id, ids, box, fit, skipped, np.asarray(dims, float), T_final, per_view, labeled)
