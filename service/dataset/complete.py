"""The dataset stays complete as the world grows: every session's labels follow the object map.

An object taught later is in earlier views too, unlabeled: a false negative for every detector
trained on them. :func:`complete_session` brings one session's labels in line with the object map of
its robot and SLAM map (``objects-<robot>-<map>.json``):

* **added**: an object of the map the session does not list yet is labeled in every view where it is
  in the image and not hidden (``visible_fraction`` from that view's own depth at least
  ``labeling.HIDDEN_BELOW``, exactly as a scan labels its known objects), at its map box (after its
  own session's final refit: the box its own labels use), and joins the session's objects;
* **removed** (``labelbot objects remove``, the map's ``removed`` list): its labels, crops and entry go;
* **renamed** (``labelbot objects rename``): its name, owner and place in every label and entry;
* **reboxed**: a known object (taught in another session) whose map box changed since (its session's
  final refit or relabel) is moved to the new box in every view: each view's own correction of it
  (its per-view refinement) is kept, applied to the new box.

The other labels of a view are derived again at their own per-view pose, so they stay as they were;
the masks are made again with every object of the view. All of it is one revision of the session
(``relabel --undo`` restores), written crash-safely like every rewrite (revisions.py), holding the
session's ``.lock`` and :data:`~labelbot.service.dataset.revisions.REWRITES` from reading to writing.
A session of another robot or map, one that records neither (written before they were kept), and one
a writer has open are left alone. Nothing here runs at a halt: the service runs it on a thread of its
own after a session closes (``core.completion``).
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.labeling import HIDDEN_BELOW, LabeledObject, label_view
from labelbot.service.dataset.objects_map import MapObject, ObjectMap, map_path
from labelbot.service.dataset.progress import progress
from labelbot.service.dataset.relabel import (
    Relabeled,
    RelabeledView,
    load_frame,
    read_details,
    relabel_view,
)
from labelbot.service.dataset.revisions import REWRITES, rewrite_labels
from labelbot.service.dataset.session import (
    Session,
    SessionView,
    _object_entry,
    jsonable,
    load_session,
    lock_session,
    unlock_session,
)
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.projection import project_box
from labelbot.wire.spatial import apply_T, invert_T

__all__ = ["Completion", "complete_session", "plan_changes"]

REASON = "complete: the labels follow the object map"
MOVE_M, TURN_COS = 0.002, float(np.cos(np.radians(0.2)))     # a map box moved less than this is the same box


@dataclass
class Changes:
    """What the map asks of one session (object ids)."""

    added: list[MapObject] = field(default_factory=list)
    removed: set[str] = field(default_factory=set)
    renamed: dict[str, MapObject] = field(default_factory=dict)
    reboxed: dict[str, tuple[np.ndarray, MapObject]] = field(default_factory=dict)   # id -> (old box T, new)

    def __bool__(self) -> bool:
        return bool(self.added or self.removed or self.renamed or self.reboxed)

    def describe(self) -> str:
        parts = [f"{what} {', '.join(ids)}" for what, ids in (
            ("added", [o.id for o in self.added]), ("removed", sorted(self.removed)),
            ("renamed", sorted(self.renamed)), ("new box of", sorted(self.reboxed))) if ids]
        return "; ".join(parts)


@dataclass
class Completion:
    """What completing one session did: the changes, the views now labeling each added object."""

    session: str
    changes: str
    labeled: dict[str, list[str]]
    revision: int | None


def _moved(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    cos = float(np.clip((np.trace(a[:3, :3].T @ b[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))
    return bool(np.linalg.norm(a[:3, 3] - b[:3, 3]) > MOVE_M or cos < TURN_COS)


def plan_changes(session: Session, world: ObjectMap, pending: frozenset[str] = frozenset()) -> Changes:
    """What the map asks of ``session`` (see the module's doc); ``pending``: objects whose teaching
    session is still being written (their box is the one fitted to the six points, not yet the final
    refit's): not added nor moved yet."""
    ch = Changes()
    listed = {o.id: o for o in session.objects}
    taught = session.taught.id if session.taught is not None else None
    gone = {str(r["id"]) for r in world.removed}
    current = {o.id: o for o in world}
    for oid in listed:
        if oid in gone and oid not in current:
            ch.removed.add(oid)
    for entry in world:
        mine = listed.get(entry.id)
        if mine is None:
            if entry.id not in pending:
                ch.added.append(entry)
            continue
        if (mine.name, mine.owner, mine.place) != (entry.name, entry.owner, entry.place):
            ch.renamed[entry.id] = entry
        if entry.id != taught and entry.id not in pending and (_moved(mine.T_world_object, entry.T_world_object)
                                   or not np.allclose(mine.dimensions_m, entry.dimensions_m, atol=MOVE_M)):
            ch.reboxed[entry.id] = (np.asarray(mine.T_world_object, float), entry)
    return ch


def _as_object(entry: MapObject, T_world_object: np.ndarray | None = None) -> LabeledObject:
    T = entry.T_world_object if T_world_object is None else T_world_object
    return LabeledObject(id=entry.id, name=entry.name, owner=entry.owner, place=entry.place,
                         cuboid_world=Cuboid(np.asarray(entry.dimensions_m, float), np.asarray(T, float), entry.method),
                         method=entry.method, feature_points_camera={}, T_world_camera_at_label=np.eye(4))


def _in_image(obj: LabeledObject, view: SessionView, session: Session) -> bool:
    """Whether the object's box is in the view's image at all (no image read)."""
    corners = apply_T(invert_T(view.T_world_camera), obj.cuboid_world.corners())
    return project_box(corners, session.camera).box_2d_px is not None


def _kept(e: dict, ch: Changes, listed: dict[str, LabeledObject]) -> LabeledObject:
    """An existing label as an object at its own per-view pose, with the map's text and box."""
    oid = str(e["id"])
    T_view = np.asarray(e["T_world_object"], float)
    dims = np.asarray(e["dimensions_m"], float)
    base = listed.get(oid)
    obj = LabeledObject(id=oid, name=str(e.get("name", "")), owner=str(e.get("owner", "")),
                        place=str(e.get("place", "")), cuboid_world=Cuboid(dims, T_view, str(e.get("method", ""))),
                        method=str(e.get("method", "")), feature_points_camera={},
                        T_world_camera_at_label=np.eye(4) if base is None else base.T_world_camera_at_label)
    if oid in ch.reboxed:      # this view's own correction of the old box, applied to the new one
        old_T, entry = ch.reboxed[oid]
        T_new = np.asarray(entry.T_world_object, float) @ invert_T(old_T) @ T_view
        obj = dataclasses.replace(obj, cuboid_world=Cuboid(np.asarray(entry.dimensions_m, float), T_new, obj.method))
    text = ch.renamed.get(oid)
    if text is not None:
        obj = dataclasses.replace(obj, name=text.name, owner=text.owner, place=text.place)
    return obj


def _view_labels(session: Session, view: SessionView, ch: Changes) -> RelabeledView | None:
    """The view's new labels, or None when the map changes nothing in it."""
    labels = view.labels()
    entries = [e for e in labels.get("objects", []) if e.get("id") not in ch.removed]
    touched = len(entries) != len(labels.get("objects", [])) or any(
        e.get("id") in ch.renamed or e.get("id") in ch.reboxed for e in entries)
    here = {str(e["id"]) for e in entries}
    candidates = [_as_object(o) for o in ch.added] + [_as_object(o) for i, (_, o) in ch.reboxed.items() if i not in here]
    candidates = [c for c in candidates if _in_image(c, view, session)]
    if not touched and not candidates:
        return None
    listed = {o.id: o for o in session.objects}
    kept = [_kept(e, ch, listed) for e in entries]
    frame = load_frame(session, view)
    new = label_view([*kept, *candidates], frame, view.T_world_camera)
    n = len(kept)
    new.objects = new.objects[:n] + [lb for lb in new.objects[n:]
                                     if lb.box_2d_px is not None and lb.visible_fraction >= HIDDEN_BELOW]
    if not touched and len(new.objects) == n:
        return None           # in the image but hidden (behind a wall, another object): not labeled
    return relabel_view(session, view, frame, view.T_world_camera, new)


def _index_and_details(session: Session, ch: Changes) -> tuple[dict, dict[str, dict]]:
    index = json.loads(json.dumps(session.index))
    objects = [o for o in index.get("objects", []) if o.get("id") not in ch.removed]
    for o in objects:
        text = ch.renamed.get(o.get("id"))
        if text is not None:
            o.update(name=text.name, owner=text.owner, place=text.place)
        if o.get("id") in ch.reboxed:
            entry = ch.reboxed[o["id"]][1]
            o.update(T_world_object=jsonable(entry.T_world_object), dimensions_m=jsonable(entry.dimensions_m))
    details: dict[str, dict] = {}
    for entry in ch.added:
        obj = _as_object(entry)
        objects.append(_object_entry(obj))
        details[entry.id] = {"id": entry.id, "name": entry.name, "method": entry.method, "feature_points": {},
                             "T_world_camera_at_label": jsonable(np.eye(4)), "from_object_map": True,
                             "taught_at": entry.taught_at, "taught_in_session": entry.session,
                             "added_by": REASON}
    for oid, text in ch.renamed.items():
        d = read_details(session, oid)
        if d:
            details[oid] = dict(d, name=text.name)
    index["objects"] = objects
    return index, details


def complete_session(folder: pathlib.Path, world: ObjectMap, show_progress: bool = False,
                     pending: frozenset[str] = frozenset()) -> Completion | None:
    """Completes one session against ``world`` (one revision); None when it asks nothing of it. The
    caller holds the session's lock and REWRITES (see :func:`complete_locked`)."""
    session = load_session(folder)
    ch = plan_changes(session, world, pending)
    if not ch:
        return None
    views: list[RelabeledView] = []
    for view in progress(session.views, f"complete {folder.name}", show_progress, unit="view"):
        v = _view_labels(session, view, ch)
        if v is not None:
            views.append(v)
    index, details = _index_and_details(session, ch)
    files = Relabeled(session, views, index, details).files()
    for oid in ch.removed:              # the object's details file goes too (undo brings it back)
        if (folder / "objects" / f"{oid}.json").is_file():
            files[f"objects/{oid}.json"] = None
    rev = rewrite_labels(folder, files, f"{REASON} ({ch.describe()})", lock_held=True)
    labeled = {o.id: [v.view.id for v in views if any(e["id"] == o.id for e in v.labels["objects"])] for o in ch.added}
    return Completion(folder.name, ch.describe(), labeled, rev.number)


def complete_locked(folder: pathlib.Path, world: ObjectMap, show_progress: bool = False,
                    pending: frozenset[str] = frozenset()) -> Completion | None:
    """:func:`complete_session` with the session's lock and REWRITES held; DatasetError when a writer
    has the session open."""
    with REWRITES:
        fd = lock_session(folder)
        try:
            return complete_session(folder, world, show_progress, pending)
        finally:
            unlock_session(folder, fd)


def sessions_of(root: pathlib.Path, robot: str, map_id: str) -> list[pathlib.Path]:
    """The session folders under ``root`` that record this robot and map."""
    out = []
    for folder in sorted(p for p in root.iterdir() if (p / "dataset.json").is_file()) if root.is_dir() else []:
        try:
            index = json.loads((folder / "dataset.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(index, dict) and (index.get("robot"), index.get("map")) == (robot, map_id):
            out.append(folder)
    return out


def _open(folder: pathlib.Path) -> bool:
    """Whether a writer has the session open (its scan is running)."""
    try:
        unlock_session(folder, lock_session(folder))
    except DatasetError:
        return True
    return False


def complete_root(root: pathlib.Path, robot: str, map_id: str, skip: Sequence[str] = (),
                  show_progress: bool = False) -> tuple[list[Completion], list[str]]:
    """Every session of ``robot``/``map_id`` under ``root`` brought in line with its object map (none
    without a map file); returns what was done and one line per session left for later (open in a
    writer, unreadable). An object whose teaching session is open (its scan runs) waits for it to
    close, so the earlier views get the box of its final refit."""
    path = map_path(root, robot, map_id)
    done: list[Completion] = []
    later: list[str] = []
    # the map is read with REWRITES held: a relabel and the refit after it (each writing the map's box)
    # finish first, so a pass takes the box they leave, not one in between
    with REWRITES:
        if not path.is_file():
            return done, later
        world = ObjectMap.load(path)
        folders = sessions_of(root, robot, map_id)
        open_now = {f.name for f in folders if _open(f)}
        pending = frozenset(o.id for o in world if o.session in open_now)
        for folder in folders:
            if folder.name in skip:
                continue
            try:
                result = complete_locked(folder, world, show_progress, pending)
            except DatasetError as exc:
                later.append(f"{folder.name}: {exc}")
                continue
            if result is not None:
                done.append(result)
    return done, later

