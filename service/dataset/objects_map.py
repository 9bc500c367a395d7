"""The object map: every object a robot was taught in one SLAM map, kept in one JSON file.

The file lives next to the sessions, ``<dataset root>/objects-<robot>-<map>.json`` (names
sanitised), and is rewritten atomically on every change, so a crash leaves the old or the new
map, never a part. Objects keep their id for ever (ids are stable across views and sessions);
their world box is ``T_world_object`` in the SLAM map frame. Layout (docs/dataset.md):

```json
{"format": "labelbot-object-map", "version": 1, "robot": "robot", "map": "default",
 "objects": [{"id": "storage_box", "name": "storage box", "owner": "park", "place": "room 104",
              "dimensions_m": [l, w, h], "T_world_object": [[4x4]], "method": "default",
              "taught_at": "2026-12-14T03:15:00Z", "session": "20261214T031500Z-storage_box",
              "history": [{"at": "...", "session": "...", "what": "taught" | "replaced" | "renamed" | "refined",
                           ...}]}]}
```

Writers: the service and ``labelbot objects`` (and anything else) may run at once. Every change is
read-modify-write under the map's lock (``<map file>.lock``, flock): the file is read again, the change
made, the whole file replaced atomically; so no writer's change is lost. A reader holding the map
(the running service) reads the file again when its identity (inode, size, mtime) changed
(:meth:`ObjectMap.refresh`). A damaged map file is never replaced silently: :func:`recover` keeps it
aside (``objects-<robot>-<map>.damaged-<UTC>.json``) and carries on with the objects it could read.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import fcntl
import json
import os
import pathlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labelbot.service.dataset.atomic import DatasetError, atomic_write_json
from labelbot.service.dataset.session import is_safe_id, sanitize_name
from labelbot.wire.types import label_text_problem

FORMAT = "labelbot-object-map"
VERSION = 1

__all__ = ["FORMAT", "VERSION", "MapObject", "ObjectMap", "map_path", "recover", "same_name"]

LOCK_WAIT_S = 10.0          # a writer waits this long for another's change (each takes milliseconds)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def same_name(a: str, b: str) -> bool:
    """Spoken names are the same object name when equal ignoring case, spacing and ``_``."""
    def norm(s: str) -> str:
        return " ".join(s.replace("_", " ").lower().split())
    return norm(a) == norm(b)


def check_label_text(text: object, what: str, empty_ok: bool = True) -> None:
    """ValueError when ``text`` breaks the label rules (labelbot.wire.types.label_text_problem) or, with
    ``empty_ok`` False, is blank."""
    problem = label_text_problem(text, what)
    if problem is not None:
        raise ValueError(problem)
    if not empty_ok and not str(text).strip():
        raise ValueError(f"the {what} must not be empty")


def map_path(root: str | os.PathLike[str], robot: str, map_id: str) -> pathlib.Path:
    """Where the object map of ``robot`` in SLAM map ``map_id`` lives under the dataset root."""
    return pathlib.Path(root) / f"objects-{sanitize_name(robot, 40)}-{sanitize_name(map_id, 40)}.json"


def _matrix(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError(f"{what} is not numeric") from None
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise DatasetError(f"{what} must be finite numbers of shape {shape}, got {arr.shape}")
    return arr


@dataclass
class MapObject:
    """One known object: its box in the SLAM map and what was said about it."""

    id: str
    name: str
    owner: str
    place: str
    dimensions_m: np.ndarray
    T_world_object: np.ndarray
    method: str = "default"
    taught_at: str = ""
    session: str = ""
    history: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "name": self.name, "owner": self.owner, "place": self.place,
                "dimensions_m": [round(float(v), 6) for v in self.dimensions_m],
                "T_world_object": np.round(np.asarray(self.T_world_object, float), 6).tolist(),
                "method": self.method, "taught_at": self.taught_at, "session": self.session,
                "history": list(self.history)}

    @classmethod
    def from_json(cls, entry: object, where: str) -> "MapObject":
        if not isinstance(entry, dict):
            raise DatasetError(f"{where} must be an object")
        if not is_safe_id(entry.get("id")):
            raise DatasetError(f"{where}.id must be a file-safe name ([A-Za-z0-9_-], no leading dash)")
        if not entry.get("name"):
            raise DatasetError(f"{where}.name must be a non-empty string")
        for key in ("name", "owner", "place"):
            problem = label_text_problem(entry.get(key, ""), key)
            if problem is not None:
                raise DatasetError(f"{where}.{key}: {problem}")
        history = entry.get("history", [])
        if not isinstance(history, list):
            raise DatasetError(f"{where}.history must be a list")
        return cls(id=entry["id"], name=entry["name"], owner=entry.get("owner", ""), place=entry.get("place", ""),
                   dimensions_m=_matrix(entry.get("dimensions_m"), (3,), f"{where}.dimensions_m"),
                   T_world_object=_matrix(entry.get("T_world_object"), (4, 4), f"{where}.T_world_object"),
                   method=str(entry.get("method", "default")), taught_at=str(entry.get("taught_at", "")),
                   session=str(entry.get("session", "")), history=history)


@contextlib.contextmanager
def _locked(path: pathlib.Path) -> Iterator[None]:
    """Holds the map's lock file (``<path>.lock``, flock) for one read-modify-write."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise DatasetError(f"cannot lock {path}: {exc.strerror or exc}") from None
    try:
        deadline = time.monotonic() + LOCK_WAIT_S
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise DatasetError(f"{path} stayed locked by another writer for {LOCK_WAIT_S:g} s") from None
                time.sleep(0.01)
        yield
    finally:
        os.close(fd)


def _identity(path: pathlib.Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


class Edit:
    """What :meth:`ObjectMap.editing` hands its block: ``skip()`` when there is nothing to write."""

    def __init__(self) -> None:
        self.skipped = False

    def skip(self) -> None:
        self.skipped = True


class ObjectMap:
    """The objects of one robot in one SLAM map, loaded from and saved to ``path``."""

    def __init__(self, path: str | os.PathLike[str], robot: str = "robot", map_id: str = "default") -> None:
        self.path = pathlib.Path(path)
        self.robot, self.map_id = robot, map_id
        self.objects: list[MapObject] = []
        self._seen = _identity(self.path)      # the file as this copy last read or wrote it
        self.read_only: str | None = None      # why this copy may not be written (edits raise DatasetError)
        # objects removed (``labelbot objects remove``): id, name, when; the dataset's labels follow
        # (dataset.complete removes theirs, as a revision of each session)
        self.removed: list[dict[str, Any]] = []

    # --- files -------------------------------------------------------------------------------
    @classmethod
    def open(cls, root: str | os.PathLike[str], robot: str, map_id: str) -> "ObjectMap":
        """The map of ``robot``/``map_id`` under ``root`` (empty if there is no file yet)."""
        path = map_path(root, robot, map_id)
        return cls.load(path) if path.exists() else cls(path, robot, map_id)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "ObjectMap":
        path = pathlib.Path(path)
        seen = _identity(path)          # before reading: a change after it is noticed by refresh()
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise DatasetError(f"{path} is missing") from None
        except (OSError, ValueError) as exc:
            raise DatasetError(f"{path} is not valid JSON: {exc}") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise DatasetError(f"{path} is not a {FORMAT} file")
        if data.get("version") != VERSION:
            raise DatasetError(f"{path}: version {data.get('version')!r} is not supported (expected {VERSION})")
        m = cls(path, str(data.get("robot", "robot")), str(data.get("map", "default")))
        objects = data.get("objects", [])
        if not isinstance(objects, list):
            raise DatasetError(f"{path}: 'objects' must be a list")
        m.objects = [MapObject.from_json(o, f"{path}: objects[{i}]") for i, o in enumerate(objects)]
        removed = data.get("removed", [])
        if not isinstance(removed, list) or not all(isinstance(r, dict) and isinstance(r.get("id"), str)
                                                    for r in removed):
            raise DatasetError(f"{path}: 'removed' must be a list of {{id, name, at}}")
        m.removed = removed
        ids = [o.id for o in m.objects]
        if len(set(ids)) != len(ids):
            raise DatasetError(f"{path}: object ids are not unique")
        m._seen = seen
        return m

    def refresh(self) -> bool:
        """Reads the file again if another writer replaced it since this copy read or wrote it; True
        when it did. A file that is now unreadable leaves this copy as it is (DatasetError)."""
        now = _identity(self.path)
        if now == self._seen:
            return False
        fresh = ObjectMap.load(self.path) if now is not None else ObjectMap(self.path, self.robot, self.map_id)
        self.objects, self.removed, self._seen = fresh.objects, fresh.removed, now
        return True

    @contextlib.contextmanager
    def editing(self) -> Iterator[Edit]:
        """One change, by any writer: under the lock, the file read again, the change made in the block,
        the file replaced (unless the block calls ``skip()`` on what it is given: nothing to change)."""
        if self.read_only:
            raise DatasetError(self.read_only)
        with _locked(self.path):
            self.refresh()
            edit = Edit()
            yield edit
            if not edit.skipped:
                self.save()

    def save(self) -> None:
        """Writes this copy as it is (atomically). Changes go through the edit methods, which read
        the file first under the lock; ``save`` alone would write over another writer's change."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DatasetError(f"cannot create {self.path.parent}: {exc.strerror or exc}") from None
        atomic_write_json(self.path, self.to_json())
        self._seen = _identity(self.path)

    def to_json(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION, "robot": self.robot, "map": self.map_id,
                "objects": [o.to_json() for o in self.objects], "removed": list(self.removed)}

    # --- queries -----------------------------------------------------------------------------
    def __iter__(self) -> Iterator[MapObject]:
        return iter(self.objects)

    def __len__(self) -> int:
        return len(self.objects)

    def get(self, object_id: str) -> MapObject:
        for o in self.objects:
            if o.id == object_id:
                return o
        known = ", ".join(o.id for o in self.objects) or "none"
        raise KeyError(f"no object with id {object_id!r} in {self.path.name} (known: {known})")

    def named(self, name: str) -> list[MapObject]:
        """The objects whose name is ``name`` (case, spacing and ``_`` ignored)."""
        return [o for o in self.objects if same_name(o.name, name)]

    # --- edits (each one read-modify-write of the file under its lock) ------------------------------
    def add(self, name: str, owner: str, place: str, dimensions_m: np.ndarray, T_world_object: np.ndarray,
            method: str = "default", session: str = "", replace: str | None = None) -> MapObject:
        """Adds a taught object (a new id) or, with ``replace`` = an id, puts the new box in its place
        (the id stays, the old box goes into its history). Saved atomically; returns the entry."""
        check_label_text(name, "name", empty_ok=False)
        check_label_text(owner, "owner")
        check_label_text(place, "place")
        dims = _matrix(dimensions_m, (3,), "dimensions_m")
        T = _matrix(T_world_object, (4, 4), "T_world_object")
        with self.editing():
            now = _now()
            if replace is not None:
                old = self.get(replace)
                old.history.append({"at": now, "what": "replaced", "session": session,
                                    "previous": {"dimensions_m": old.to_json()["dimensions_m"],
                                                 "T_world_object": old.to_json()["T_world_object"],
                                                 "session": old.session, "taught_at": old.taught_at}})
                old.name, old.owner, old.place, old.method = name, owner, place, method
                old.dimensions_m, old.T_world_object, old.session, old.taught_at = dims, T, session, now
                return old
            oid = sanitize_name(name, taken={o.id for o in self.objects})
            entry = MapObject(oid, name, owner, place, dims, T, method, now, session,
                              [{"at": now, "what": "taught", "session": session}])
            self.objects.append(entry)
            return entry

    def refined(self, object_id: str, session: str, view_id: str, T_world_object: np.ndarray,
                correction_m: float, correction_deg: float) -> None:
        """Notes a per-view refinement of the object's pose in its history (the map box stays)."""
        with self.editing():
            self.get(object_id).history.append({
                "at": _now(), "what": "refined", "session": session, "view": view_id,
                "correction_m": round(float(correction_m), 5), "correction_deg": round(float(correction_deg), 4),
                "T_world_object": np.round(np.asarray(T_world_object, float), 6).tolist()})

    def session_opened(self, object_id: str, session: str) -> MapObject:
        """The session that scans the object's box (and its latest history entry's session, if unset)."""
        with self.editing():
            entry = self.get(object_id)
            entry.session = session
            if entry.history and not entry.history[-1].get("session"):
                entry.history[-1]["session"] = session
            return entry

    def remove(self, object_id: str) -> MapObject:
        with self.editing():
            obj = self.get(object_id)
            self.objects.remove(obj)
            self.removed.append({"id": obj.id, "name": obj.name, "at": _now(), "session": obj.session})
            return obj

    def rename(self, object_id: str, name: str | None = None, owner: str | None = None,
               place: str | None = None) -> MapObject:
        """New name/owner/place text for an object; its id (in file names and labels) stays."""
        for key, value in (("name", name), ("owner", owner), ("place", place)):
            if value is not None:
                check_label_text(value, key, empty_ok=key != "name")
        with self.editing():
            obj = self.get(object_id)
            change: dict[str, Any] = {"at": _now(), "what": "renamed"}
            for key, value in (("name", name), ("owner", owner), ("place", place)):
                if value is not None:
                    change[key] = [getattr(obj, key), value]
                    setattr(obj, key, value)
            obj.history.append(change)
            return obj


def _salvage(path: pathlib.Path, robot: str, map_id: str) -> tuple[list[MapObject], int]:
    """The objects of a damaged map file that still read (unique ids), and how many entries it had."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return [], 0
    entries = data.get("objects") if isinstance(data, dict) else None
    if not isinstance(entries, list):
        return [], 0
    kept: list[MapObject] = []
    for i, entry in enumerate(entries):
        try:
            obj = MapObject.from_json(entry, f"objects[{i}]")
        except DatasetError:
            continue
        if all(o.id != obj.id for o in kept):
            kept.append(obj)
    return kept, len(entries)


def recover(root: str | os.PathLike[str], robot: str, map_id: str, reason: str) -> tuple[ObjectMap, str]:
    """A damaged map of ``robot``/``map_id``: the file is moved aside to
    ``objects-<robot>-<map>.damaged-<UTC>.json`` (never deleted) and a new map holding the objects it
    could still read is written in its place. Returns the new map and one line saying what happened."""
    path = map_path(root, robot, map_id)
    with _locked(path):
        try:                       # another writer may have replaced it meanwhile
            return ObjectMap.load(path), ""
        except DatasetError:
            pass
        kept, total = _salvage(path, robot, map_id)
        stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        aside = path.with_name(f"{path.stem}.damaged-{stamp}.json")
        n = 1
        while aside.exists():
            n += 1
            aside = path.with_name(f"{path.stem}.damaged-{stamp}-{n}.json")
        try:
            os.rename(path, aside)
        except OSError as exc:
            raise DatasetError(f"the object map {path} is damaged ({reason}) and cannot be moved aside: "
                               f"{exc.strerror or exc}") from None
        m = ObjectMap(path, robot, map_id)
        m.objects = kept
        m.save()
    return m, (f"the object map {path.name} was damaged ({reason}); it is kept as {aside.name}; "
               f"{len(kept)} of {total} objects were read from it")
