"""Relabel a saved session: new camera poses and/or new object boxes -> new labels, as a revision.

Three parts, kept apart:

* :func:`relabel_session` (the core, writes nothing): given a loaded session, a new
  ``T_world_camera`` per view and/or a new box per object (:class:`ObjectBox`), it labels every
  chosen view again from its saved color and depth exactly as the writer does (per-view refinement,
  projection, visibility, truncation, crops: :class:`~labelbot.service.dataset.view_labeler.ViewLabeler`,
  :func:`~labelbot.service.dataset.session.view_labels_json`) and says how far each label moved;
* :func:`corrections_from_trajectory`: a corrected SLAM trajectory -> those inputs (each view's pose
  at its stamp; each object's box re-derived from its corrected teaching pose);
* :func:`write_relabeled`: the new files as one revision (``revisions.rewrite_labels``), so
  ``labelbot relabel --undo`` restores the previous ones.

Frames: ``T_world_camera = T_world_camerabase @ T_camerabase_camera`` (docs/conventions.md). An
object's box was fitted in the camera frame at its teaching pose ``T_world_camera_at_label``, so a
corrected teaching pose ``T'`` moves it to ``T' @ inv(T_world_camera_at_label) @ T_world_object``.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import logging
import pathlib
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.instances import INSTANCES_FILE, encode_instances, view_instances
from labelbot.service.dataset.map_sync import sync_quietly
from labelbot.service.dataset.preview import draw_preview
from labelbot.service.dataset.progress import progress
from labelbot.service.dataset.revisions import rewrite_labels
from labelbot.service.dataset.session import (
    INDEX,
    Session,
    SessionView,
    encode_preview,
    load_session,
    object_ply_bytes,
    view_labels_json,
)
from labelbot.service.dataset.session import jsonable as _jsonable
from labelbot.service.dataset.view_labeler import ViewLabeler
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.wire.images import try_read_image
from labelbot.wire.spatial import invert_T, rotation_angle_deg
from labelbot.wire.types import RGBDFrame

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject, ViewLabels
    from labelbot.service.dataset.revisions import Revision
    from labelbot.service.dataset.trajectory import Trajectory
    from labelbot.service.geometry.refine import ViewRefinement

log = logging.getLogger("labelbot.service")

FRAMES = ("camerabase", "camera")   # what a trajectory's poses are: T_world_camerabase or T_world_camera


@dataclass(frozen=True)
class ObjectBox:
    """A new box of one object: its pose and size in the world, and (when known) the corrected
    camera pose it was taught from (``T_world_camera_at_label`` in dataset.json)."""

    T_world_object: np.ndarray
    dimensions_m: np.ndarray
    T_world_camera_at_label: np.ndarray | None = None


@dataclass(frozen=True)
class LabelMove:
    """How far one object's label moved in one view: the mean shift of its corners in the image
    (pixels, over the corners in front of the camera both times; None if none) and in the camera
    frame (metres). ``change`` is "moved", "new" (not labeled before) or "gone" (no longer labeled)."""

    object_id: str
    px: float | None
    m: float
    change: str = "moved"


@dataclass
class RelabeledView:
    view: SessionView
    T_world_camera: np.ndarray
    labels: dict
    files: dict[str, bytes | None]          # path relative to the session -> new bytes (None: remove)
    moves: list[LabelMove]
    refinement: dict | None = None          # the taught object's refinement record (refinement on)


@dataclass
class Relabeled:
    """The new labels of a session (nothing written yet)."""

    session: Session
    views: list[RelabeledView]
    index: dict                             # the new dataset.json
    details: dict[str, dict] = field(default_factory=dict)   # objects/<id>.json that change

    def files(self) -> dict[str, bytes | None]:
        out: dict[str, bytes | None] = {}
        for v in self.views:
            out.update(v.files)
        for oid, data in self.details.items():
            out[f"objects/{oid}.json"] = _json_bytes(data)
        out[INDEX] = _json_bytes(self.index)
        return out


def _json_bytes(data: Any) -> bytes:
    """As ``atomic_write_json`` writes it."""
    try:
        return (json.dumps(_jsonable(data), indent=1, ensure_ascii=False, allow_nan=False) + "\n").encode("utf-8")
    except ValueError as exc:
        raise DatasetError(f"a relabeled value is not valid JSON ({exc})") from exc


def read_details(session: Session, object_id: str) -> dict:
    """``objects/<id>.json`` of a session's object ({} when it is missing or unreadable)."""
    try:
        data = json.loads((session.path / "objects" / f"{object_id}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def load_frame(session: Session, view: SessionView) -> RGBDFrame:
    """A saved view's color and depth as the frame it was labeled from."""

    bgr = try_read_image(view.color_path)
    depth = try_read_image(view.depth_path, flags=cv2.IMREAD_UNCHANGED)
    cam = session.camera
    if bgr is None or depth is None or depth.dtype != np.uint16 or depth.shape != (cam.height, cam.width) \
            or bgr.shape[:2] != (cam.height, cam.width):
        raise DatasetError(f"view {view.id}: its color.png or depth.png is unreadable or not "
                           f"{cam.width}x{cam.height}")
    return RGBDFrame(int(view.stamp_ns), np.ascontiguousarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)), depth, cam)


def _moves(old: dict, new: dict) -> list[LabelMove]:
    before = {o["id"]: o for o in old.get("objects", [])}
    after = {o["id"]: o for o in new.get("objects", [])}
    out = []
    for oid, o in after.items():
        b = before.get(oid)
        if b is None:
            out.append(LabelMove(oid, None, 0.0, "new"))
            continue
        cam = float(np.mean(np.linalg.norm(np.asarray(o["corners_camera_m"], float)
                                           - np.asarray(b["corners_camera_m"], float), axis=1)))
        shifts = [np.hypot(p[0] - q[0], p[1] - q[1]) for p, q in zip(o["corners_px"], b["corners_px"])
                  if p is not None and q is not None]
        out.append(LabelMove(oid, float(np.mean(shifts)) if shifts else None, cam))
    out += [LabelMove(oid, None, 0.0, "gone") for oid in before if oid not in after]
    return out


def _with_box(obj: LabeledObject, box: ObjectBox | None) -> LabeledObject:
    if box is None:
        return obj
    T_wc = obj.T_world_camera_at_label if box.T_world_camera_at_label is None else box.T_world_camera_at_label
    return dataclasses.replace(obj, cuboid_world=Cuboid(np.asarray(box.dimensions_m, float),
                                                        np.asarray(box.T_world_object, float), obj.method),
                               T_world_camera_at_label=np.asarray(T_wc, float))


def relabel_view(session: Session, view: SessionView, frame: RGBDFrame, T_wc: np.ndarray, labels: ViewLabels,
                 rec: ViewRefinement | None = None, placed: np.ndarray | None = None) -> RelabeledView:
    """A view's new files from its new labels (``frame``: its saved color and depth; masks made again
    with the view's own method; crops of objects no longer labeled removed) and the taught object's
    refinement record."""
    frame_rgb, depth = frame.color_rgb, frame.depth_mm
    old = view.labels()
    method = old.get("mask_method") if old.get("instances") else None
    instances = None
    if method:           # the view had masks: made again for the new boxes, with the same method
        instances = view_instances(depth, frame_rgb, labels, method)
    new = view_labels_json(view.id, view.stamp_ns, T_wc, labels, session.camera, view.scene_path.is_file(),
                           instances, method, old.get("capture"))
    if "cloud_stride" not in old:     # sessions before cloud_stride was written keep their keys
        new.pop("cloud_stride", None)
    rel = f"views/{view.id}"
    files: dict[str, bytes | None] = {f"{rel}/labels.json": _json_bytes(new),
                                      f"{rel}/preview.jpg": encode_preview(draw_preview(frame_rgb, labels))}
    if instances is not None:
        files[f"{rel}/{INSTANCES_FILE}"] = encode_instances(instances)
    for lb in labels.objects:
        files[f"{rel}/{lb.object.id}.ply"] = object_ply_bytes(lb)
    kept = {lb.object.id for lb in labels.objects}
    for o in old.get("objects", []):
        if o["id"] not in kept and (view.folder / f"{o['id']}.ply").is_file():
            files[f"{rel}/{o['id']}.ply"] = None
    record = None
    if rec is not None:
        record = dict(rec.to_json(), T_world_camera=np.round(T_wc, 6).tolist())
        if placed is not None:   # labeled where the alignment put it, not where this record says
            record["placed_T_world_object"] = np.round(np.asarray(placed, float), 6).tolist()
    return RelabeledView(view, T_wc, new, files, _moves(old, new), record)


def new_index(session: Session, out: list[RelabeledView], boxes: Mapping[str, ObjectBox]) -> dict:
    """dataset.json with the relabeled views' poses and the new boxes."""
    index = copy.deepcopy(session.index)
    new_pose = {v.view.id: v.T_world_camera for v in out}
    for entry in index.get("views", []):
        if entry.get("id") in new_pose:
            entry["T_world_camera"] = _jsonable(new_pose[entry["id"]])
    for entry in index.get("objects", []):
        box = boxes.get(entry.get("id"))
        if box is not None:
            entry["T_world_object"] = _jsonable(np.asarray(box.T_world_object, float))
            entry["dimensions_m"] = _jsonable(np.asarray(box.dimensions_m, float))
            if box.T_world_camera_at_label is not None:
                entry["T_world_camera_at_label"] = _jsonable(np.asarray(box.T_world_camera_at_label, float))
    return index


def relabel_session(session: Session, poses: Mapping[str, np.ndarray] | None = None,
                    boxes: Mapping[str, ObjectBox] | None = None, views: Collection[str] | None = None,
                    refine: bool = True, margin_m: npt.ArrayLike = (0.03, 0.03, 0.02),
                    placed: Mapping[str, np.ndarray] | None = None, show_progress: bool = False) -> Relabeled:
    """The session's labels from new view poses (``poses``: view id -> ``T_world_camera``) and new
    boxes (``boxes``: object id -> :class:`ObjectBox`); a view or object not named keeps its own.
    Only the ``views`` given (default: all) are labeled again, in the session's order, with the
    session's taught object (``Session.taught``; refined as at the labeling spot on the first of
    them; none in a scan of known objects) and the others as known objects. ``placed``: view id ->
    the taught object's ``T_world_object`` in that view, found already (the final refit's
    alignment): those views label it there (:meth:`ViewLabeler.label`). ``show_progress``: a bar
    on stderr (a terminal only). Nothing is written (:func:`write_relabeled` does that)."""

    poses, boxes, placed = dict(poses or {}), dict(boxes or {}), dict(placed or {})
    ids = {o.id for o in session.objects}
    for oid in boxes:
        if oid not in ids:
            raise DatasetError(f"{session.path}: no object {oid!r} to give a new box")
    if not session.objects:
        raise DatasetError(f"{session.path}: the session has no object")
    objects = [_with_box(o, boxes.get(o.id)) for o in session.objects]
    taught_id = session.taught.id if session.taught is not None else None   # None: a scan of known objects
    taught = next((o for o in objects if o.id == taught_id), None)
    others = [o for o in objects if o.id != taught_id]
    chosen = [v for v in session.views if views is None or v.id in views]
    labeler = ViewLabeler(refine, margin_m)
    out: list[RelabeledView] = []
    for view in progress(chosen, "relabel", show_progress, unit="view"):
        T_wc = np.asarray(poses.get(view.id, view.T_world_camera), float)
        frame = load_frame(session, view)
        labels, rec = labeler.label(frame, T_wc, taught, others, placed.get(view.id))
        out.append(relabel_view(session, view, frame, T_wc, labels, rec, placed.get(view.id)))
    details: dict[str, dict] = {}
    records = {v.view.id: v.refinement for v in out if v.refinement is not None}
    if taught is not None and (records or taught.id in boxes):
        d = read_details(session, taught.id) or {"id": taught.id}
        if records:
            d.setdefault("refinement", {}).update(records)
        if taught.id in boxes and boxes[taught.id].T_world_camera_at_label is not None:
            d["T_world_camera_at_label"] = _jsonable(boxes[taught.id].T_world_camera_at_label)
        details[taught.id] = d
    return Relabeled(session, out, new_index(session, out, boxes), details)


# ---------------------------------------------------------------- from a corrected trajectory

@dataclass
class Corrections:
    """What a corrected trajectory says about one session: the new pose of each view inside its
    span, the views outside it (left alone), new boxes, and one line per object on its box."""

    poses: dict[str, np.ndarray]
    outside: list[str]
    boxes: dict[str, ObjectBox]
    notes: list[str]

    def largest_move(self, session: Session) -> tuple[float, float]:
        """The largest change of a view's camera pose: (metres, degrees)."""
        old = {v.id: v.T_world_camera for v in session.views}
        moves = [(float(np.linalg.norm(T[:3, 3] - old[i][:3, 3])), rotation_angle_deg(T[:3, :3], old[i][:3, :3]))
                 for i, T in self.poses.items()]
        return (max((m for m, _ in moves), default=0.0), max((d for _, d in moves), default=0.0))


def _label_stamp(session: Session, obj: LabeledObject) -> tuple[int | None, str]:
    """When the object was taught (ns) and where that came from."""
    stamp = read_details(session, obj.id).get("stamp_ns_at_label")
    if isinstance(stamp, int) and not isinstance(stamp, bool):
        return stamp, "its labeling stamp"
    if session.views:   # sessions before the stamp was kept: the first view, taken at the labeling spot
        return int(session.views[0].stamp_ns), f"the first view's stamp ({session.views[0].id}, at the labeling spot)"
    return None, "no labeling stamp and no view"


def _corrected_box(session: Session, obj: LabeledObject, traj: Trajectory, to_camera: np.ndarray,
                   ) -> tuple[ObjectBox | None, str]:
    """The box of an object taught in ``session``, moved by the corrected teaching pose."""
    stamp, source = _label_stamp(session, obj)
    if stamp is None:
        return None, f"kept ({source})"
    T = traj.at(stamp)
    if T is None:
        return None, f"kept: taught at t = {stamp / 1e9:.3f} s ({source}), outside the trajectory"
    T_wc_label = T @ to_camera
    T_wo = T_wc_label @ invert_T(obj.T_world_camera_at_label) @ obj.T_world_object
    return ObjectBox(T_wo, obj.dimensions_m, T_wc_label), f"from its corrected teaching pose ({source})"


def corrections_from_trajectory(session: Session, traj: Trajectory, T_camerabase_camera: np.ndarray,
                                frame: str = "camerabase") -> Corrections:
    """Each view's corrected ``T_world_camera`` at its stamp (views outside the trajectory's span are
    listed in ``outside``), and each object's box from its corrected teaching pose: the session's own
    object from its labeling pose; a known object from the labeling pose of the session that taught it
    (``taught_in_session`` of its details, a sibling folder), when that session is there and its stamp
    is inside the trajectory. Otherwise an object keeps its box (``notes`` says why)."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    to_camera = np.asarray(T_camerabase_camera, float) if frame == "camerabase" else np.eye(4)
    poses, outside = {}, []
    for view in session.views:
        T = traj.at(view.stamp_ns)
        if T is None:
            outside.append(view.id)
        else:
            poses[view.id] = T @ to_camera
    boxes: dict[str, ObjectBox] = {}
    notes = []
    for k, obj in enumerate(session.objects):
        details = read_details(session, obj.id)
        taught_in = details.get("taught_in_session") if details.get("from_object_map") else None
        if k == 0 and not taught_in:
            box, why = _corrected_box(session, obj, traj, to_camera)
        elif not isinstance(taught_in, str) or not taught_in:
            box, why = None, "kept: a known object whose teaching session is not recorded"
        else:
            box, why = _known_box(session, obj, taught_in, traj, to_camera)
        if box is not None:
            boxes[obj.id] = box
        notes.append(f"{obj.id}: {why}")
    return Corrections(poses, outside, boxes, notes)


def _known_box(session: Session, obj: LabeledObject, taught_in: str, traj: Trajectory, to_camera: np.ndarray,
               ) -> tuple[ObjectBox | None, str]:
    folder = session.path.parent / taught_in
    if pathlib.Path(taught_in).name != taught_in or not (folder / INDEX).is_file():
        return None, f"kept: its teaching session {taught_in} is not next to this one"
    try:
        teacher = load_session(folder)
    except DatasetError as exc:
        return None, f"kept: its teaching session {taught_in} is unreadable ({exc})"
    own = next((o for o in teacher.objects if o.id == obj.id), None)
    if own is None:
        return None, f"kept: {taught_in} has no object {obj.id}"
    box, why = _corrected_box(teacher, own, traj, to_camera)
    if box is None:
        return None, f"{why} (taught in {taught_in})"
    # a known object's T_world_camera_at_label in this session is the identity: leave it so
    return ObjectBox(box.T_world_object, obj.dimensions_m), f"from its teaching session {taught_in}: {why}"


def write_relabeled(relabeled: Relabeled, reason: str, lock_held: bool = False) -> Revision:
    """Writes the new labels as one revision of the session (the previous ones kept), then the taught
    box into the object map (map_sync: one box per object); ``lock_held``: the caller is the session's
    own open writer."""
    revision = rewrite_labels(relabeled.session.path, relabeled.files(), reason, lock_held=lock_held)
    sync_quietly(relabeled.session.path, f"revision {revision.number}: {reason}")   # the map keeps the box on disk
    return revision
