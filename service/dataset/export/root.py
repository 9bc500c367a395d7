"""Every session of one robot and SLAM map under a dataset root, as one dataset for the exporters.

``merge_root`` reads the sessions (all, or those named), checks that they share a camera, and returns
one :class:`~labelbot.service.dataset.session.Session` whose views are those of every session in
order (sessions sorted by id, that is by start time), each named ``<session id>_<view id>`` so that
names stay unique, and whose objects are every object of those sessions once, by id. A renamed
object takes its newest name (and owner, place) in every view, so one id is one class; objects of
the same name (kept both at a name clash) are one class, as in a single session.

Which robot and map a session belongs to: its ``dataset.json`` says (``robot``, ``map``); a session
written before those fields is the one an object map file (``objects-<robot>-<map>.json``) names,
else it belongs to the root's only robot and map. ``session_index`` is what the export writes to
``sessions.json`` (docs/exports.md).
"""
from __future__ import annotations

import dataclasses
import json
import os
import pathlib
from typing import TYPE_CHECKING, Any

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.session import INDEX, Session, SessionView, load_session

if TYPE_CHECKING:
    from labelbot.service.dataset.export.split import SplitPlan

__all__ = ["MergedView", "find_sessions", "is_session", "merge_root", "session_index"]


def is_session(path: str | os.PathLike) -> bool:
    return (pathlib.Path(path) / INDEX).is_file()


def find_sessions(root: str | os.PathLike) -> list[pathlib.Path]:
    """The session folders directly under ``root`` (those holding a dataset.json), sorted by name."""
    root = pathlib.Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root} is not a folder")
    return sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".") and is_session(p))


@dataclasses.dataclass
class MergedView(SessionView):
    """A view of one session inside a merged dataset: ``id`` is ``<session id>_<view id>``; its labels
    carry each object's newest name, owner and place (by id)."""

    session_id: str = ""
    view_id: str = ""
    names: dict[str, dict[str, str]] = dataclasses.field(default_factory=dict)

    def labels(self) -> dict:
        data = super().labels()
        for entry in data.get("objects", []):
            entry.update(self.names.get(entry.get("id", ""), {}))
        return data


def _referenced(root: pathlib.Path) -> dict[str, tuple[str, str]]:
    """session id -> (robot, map) as the root's object map files name them."""
    out: dict[str, tuple[str, str]] = {}
    for path in sorted(root.glob("objects-*.json")):
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            key = (str(data["robot"]), str(data["map"]))
            for o in data.get("objects", []):
                for s in [o.get("session"), *(h.get("session") for h in o.get("history", []))]:
                    if s:
                        out.setdefault(str(s), key)
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue          # an unreadable map names nothing; the sessions say it themselves
    return out


def _group_of(session: Session, referenced: dict[str, tuple[str, str]]) -> tuple[str, str] | None:
    robot, map_id = session.index.get("robot"), session.index.get("map")
    if isinstance(robot, str) and isinstance(map_id, str):
        return robot, map_id
    return referenced.get(session.session_id) or referenced.get(session.path.name)


def merge_root(root: str | os.PathLike, session_ids: tuple[str, ...] = (),
               robot_map: tuple[str, str] | None = None) -> Session:
    """One Session of every session under ``root`` of one robot and map (``robot_map``; needed only
    when the root holds several), or of the sessions ``session_ids`` (folder names). DatasetError
    names what is wrong: no sessions, an unknown id, several robots or maps, different cameras."""
    root = pathlib.Path(root)
    folders = find_sessions(root)
    if not folders:
        raise DatasetError(f"{root} holds no sessions (no folder with a {INDEX})")
    if session_ids:
        by_name = {p.name: p for p in folders}
        missing = [s for s in session_ids if s not in by_name]
        if missing:
            raise DatasetError(f"no session {', '.join(missing)} under {root} (sessions: "
                               f"{', '.join(by_name)})")
        folders = [by_name[s] for s in dict.fromkeys(session_ids)]
        folders.sort(key=lambda p: p.name)
    sessions = [load_session(p) for p in folders]
    referenced = _referenced(root)
    groups = [_group_of(s, referenced) for s in sessions]
    known = sorted({g for g in groups if g is not None})
    if robot_map is not None:
        if robot_map not in known:
            listed = ", ".join(f"{r}/{m}" for r, m in known) or "none recorded"
            raise DatasetError(f"no session of robot/map {robot_map[0]}/{robot_map[1]} under {root} "
                               f"(robots/maps: {listed})")
        sessions = [s for s, g in zip(sessions, groups) if g == robot_map]
        group: tuple[str, str] | None = robot_map
    elif len(known) > 1 and not session_ids:
        counts = ", ".join(f"{r}/{m}: {sum(g == (r, m) for g in groups)} sessions" for r, m in known)
        raise DatasetError(f"{root} holds sessions of several robots or maps ({counts}); "
                           "export one with --map ROBOT/MAP or choose with --session")
    else:
        group = known[0] if len(known) == 1 else None
    first = sessions[0]
    for s in sessions[1:]:
        if s.camera.to_dict() != first.camera.to_dict():
            raise DatasetError(f"sessions {first.session_id} and {s.session_id} have different cameras "
                               f"({first.camera.width}x{first.camera.height} vs {s.camera.width}x{s.camera.height}); "
                               "export them apart with --session")
    objects: dict[str, Any] = {}
    for s in sessions:     # every object once, by id: the taught box over a known copy, the newest text
        taught = s.taught
        for obj in s.objects:
            old = objects.get(obj.id)
            base = obj if old is None or obj is taught or not old.feature_points_camera else old
            objects[obj.id] = dataclasses.replace(base, name=obj.name, owner=obj.owner, place=obj.place)
    names = {oid: {"name": o.name, "owner": o.owner, "place": o.place} for oid, o in objects.items()}
    views: list[SessionView] = []
    for s in sessions:
        for v in s.views:
            views.append(MergedView(f"{s.session_id}_{v.id}", v.T_world_camera, v.stamp_ns, v.folder,
                                    v.labels_path, v.session_path, session_id=s.session_id, view_id=v.id,
                                    names=names))
    robot, map_id = group if group is not None else ("", "")
    index = {"format": "labelbot-merged-dataset", "root": str(root), "robot": robot, "map": map_id,
             "sessions": [{"id": s.session_id, "created": s.created,
                           "taught": None if s.taught is None else s.taught.id,
                           "views": [v.id for v in s.views]} for s in sessions]}
    name = f"{robot}-{map_id}" if group is not None else root.name
    return Session(root, name, min(s.created for s in sessions), first.camera, list(objects.values()), views,
                   index)


def session_index(merged: Session, plan: SplitPlan | None = None, classes: tuple[str, ...] = ()) -> dict:
    """``sessions.json`` of an export: which exported view came from which session's view, the split
    each is in, the split's rule and the class names in id order (a single session too)."""
    by_session: dict[str, list[dict[str, str]]] = {}
    for v in merged.views:
        sid = v.session_id if isinstance(v, MergedView) else merged.session_id
        entry = {"id": v.id, "view_id": v.view_id if isinstance(v, MergedView) else v.id}
        if plan is not None:
            entry["split"] = plan.of(v.id) or "train"
        by_session.setdefault(sid, []).append(entry)
    if merged.index.get("format") == "labelbot-merged-dataset":
        robot, map_id, listed = merged.index["robot"], merged.index["map"], merged.index["sessions"]
    else:
        taught = merged.taught
        robot, map_id = merged.index.get("robot", ""), merged.index.get("map", "")
        listed = [{"id": merged.session_id, "created": merged.created, "taught": None if taught is None else taught.id}]
    doc: dict[str, Any] = {
        "format": "labelbot-export-sessions", "version": 2, "robot": robot, "map": map_id,
        "objects": [{"id": o.id, "name": o.name} for o in merged.objects],
        "classes": [{"id": k, "name": n} for k, n in enumerate(classes)],
        "sessions": [{"id": s["id"], "created": s["created"], "taught": s["taught"],
                      "views": by_session.get(s["id"], [])} for s in listed]}
    if plan is not None:
        doc["split"] = plan.to_json()
        for s in doc["sessions"]:
            s["splits"] = sorted({v["split"] for v in s["views"]})
    return doc
