"""What an export decides before it writes: the split of its views and its class ids.

``make_plan`` turns a loaded session (one, or a dataset root merged by ``export.root``) and the
export's options into the options the exporters read (``ExportOptions.plan``, ``.classes``) and the
session with the near-duplicates left out. Class ids are stable across exports: a dataset root's
classes are those of *every* session of its robot and map (not only the sessions chosen), in the
order the objects were first taught; a previous export's ``sessions.json`` (``--split-from``) keeps
its classes' ids and its views' splits, and new names are appended.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.export.common import ExportOptions, class_key
from labelbot.service.dataset.export.root import find_sessions
from labelbot.service.dataset.export.split import SplitPlan, SplitSpec, ViewInfo, plan_split
from labelbot.service.dataset.objects_map import ObjectMap, map_path
from labelbot.service.dataset.session import Session, load_session

__all__ = ["Previous", "make_plan", "read_previous", "view_infos"]


@dataclasses.dataclass(frozen=True)
class Previous:
    """A previous export's split (view name -> split) and class names in id order."""

    splits: dict[str, str]
    classes: tuple[str, ...]


def read_previous(path: pathlib.Path) -> Previous:
    """The split and classes of a previous export's ``sessions.json`` (or of the folder holding it)."""
    file = path / "sessions.json" if path.is_dir() else path
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
        splits = {str(v["id"]): str(v["split"]) for s in data["sessions"] for v in s["views"] if v.get("split")}
        classes = tuple(str(c["name"]) for c in data.get("classes", []))
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise DatasetError(f"--split-from {file}: not a labelbot export's sessions.json ({exc})") from None
    return Previous(splits, classes)


def _most_visible(labels: dict) -> str | None:
    """The labeled object of a view with the largest visible 2D box (None: no object in the image)."""
    best, score = None, -1.0
    for o in labels.get("objects", []):
        box = o.get("box_2d_px")
        if not box:
            continue
        area = max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1]) * float(o.get("visibility") or 0.0)
        if area > score:
            best, score = str(o["id"]), area
    return best


def view_infos(session: Session) -> list[ViewInfo]:
    """Each view's name, session, pose and subject (the taught object, else the most visible one)."""
    taught_of: dict[str, str | None] = {s["id"]: s.get("taught") for s in session.index.get("sessions", [])}
    own = session.taught.id if session.taught is not None else None
    out = []
    for view in session.views:
        sid = str(getattr(view, "session_id", "") or session.session_id)
        taught = taught_of.get(sid, own) if taught_of else own
        subject = taught if taught else _most_visible(view.labels())
        out.append(ViewInfo(view.id, sid, view.T_world_camera, subject))
    return out


def _root_objects(session: Session) -> list[tuple[str, str]]:
    """(id, name) of every object of every session of the merged root's robot and map, in the order
    they first appear (sessions by start time), each with its newest name."""
    robot, map_id = session.index.get("robot", ""), session.index.get("map", "")
    names: dict[str, str] = {}
    chosen = {s["id"] for s in session.index.get("sessions", [])}
    for folder in find_sessions(session.path):
        try:
            other = load_session(folder)
        except DatasetError:
            continue
        group = (other.index.get("robot"), other.index.get("map"))
        if folder.name not in chosen and robot and group != (robot, map_id):
            continue
        for obj in other.objects:
            names[obj.id] = obj.name
    for obj in session.objects:        # the export's own (newest) names win
        names[obj.id] = obj.name
    return list(names.items())


def stable_classes(session: Session, previous: Previous | None) -> tuple[str, ...]:
    """The class names in id order (see the module's doc)."""
    merged = session.index.get("format") == "labelbot-merged-dataset"
    objects = _root_objects(session) if merged else [(o.id, o.name) for o in session.objects]
    out: dict[str, str] = {}
    for name in (previous.classes if previous is not None else ()):
        out.setdefault(class_key(name) or "object", name)
    for _, name in objects:
        out.setdefault(class_key(name) or "object", " ".join(name.split()) or "object")
    current: dict[str, str] = {}       # the first name of each class in this export's objects
    for o in session.objects:
        current.setdefault(class_key(o.name) or "object", " ".join(o.name.split()) or "object")
    return tuple(current.get(k, v) for k, v in out.items())


def make_plan(session: Session, options: ExportOptions) -> tuple[Session, ExportOptions, SplitPlan]:
    """The session with the near-duplicates left out, the options with the plan and classes set."""
    spec = options.split or SplitSpec()
    previous = read_previous(options.previous) if options.previous is not None else None
    plan = plan_split(view_infos(session), spec, previous.splits if previous else None)
    kept = [v for v in session.views if v.id in plan.views]
    session = dataclasses.replace(session, views=kept)
    options = dataclasses.replace(options, plan=plan, classes=stable_classes(session, previous))
    return session, options, plan


def empty_split_lines(plan: SplitPlan) -> list[str]:
    """One line per split that would be empty (a fraction above 0, no view), saying what to do."""
    lines = []
    groups = len(plan.groups)
    for name in plan.empty():
        lines.append(f"the {name} split is empty: {len(plan.views)} views in {groups} "
                     f"{plan.spec.by} group{'s' if groups != 1 else ''} cannot fill "
                     f"{len(plan.spec.fractions)} splits; export more sessions, use --split-by viewpoint, or "
                     f"--split {','.join(['1'] + ['0'] * (len(plan.spec.fractions) - 1))} to say so")
    return lines


def incomplete_lines(session: Session) -> list[str]:
    """One line per session of a merged root that does not list every object of its object map yet
    (its views may show one unlabeled: the service completes them in the background, dataset.complete;
    ``labelbot objects complete`` does it for a root no service runs on)."""
    robot, map_id = session.index.get("robot"), session.index.get("map")
    if session.index.get("format") != "labelbot-merged-dataset" or not robot or not map_id:
        return []
    path = map_path(session.path, robot, map_id)
    try:
        known = {o.id for o in ObjectMap.load(path)} if path.is_file() else set()
    except DatasetError:
        return []
    lines = []
    for s in session.index.get("sessions", []):
        try:
            listed = {str(o.get("id")) for o in json.loads((session.path / s["id"] / "dataset.json")
                                                         .read_text(encoding="utf-8")).get("objects", [])}
        except (OSError, ValueError, AttributeError):
            continue
        missing = sorted(known - listed)
        if missing:
            lines.append(f"session {s['id']} does not label {', '.join(missing)} yet (taught after it; a running "
                         "service adds them in the background; `labelbot objects complete` does it now)")
    return lines
