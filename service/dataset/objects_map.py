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

One writer at a time is assumed (the service); the CLI edits are read-modify-write of the
whole file and refuse an id that is not there.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import pathlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labelbot.service.dataset.atomic import DatasetError, atomic_write_json
from labelbot.service.dataset.session import sanitize_name

FORMAT = "labelbot-object-map"
VERSION = 1

__all__ = ["FORMAT", "VERSION", "MapObject", "ObjectMap", "map_path", "same_name"]


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def same_name(a: str, b: str) -> bool:
    """Spoken names are the same object name when equal ignoring case, spacing and ``_``."""
    def norm(s: str) -> str:
        return " ".join(s.replace("_", " ").lower().split())
    return norm(a) == norm(b)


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
        for key in ("id", "name"):
            if not isinstance(entry.get(key), str) or not entry[key]:
                raise DatasetError(f"{where}.{key} must be a non-empty string, got {entry.get(key)!r}")
        history = entry.get("history", [])
        if not isinstance(history, list):
            raise DatasetError(f"{where}.history must be a list")
        return cls(id=entry["id"], name=entry["name"], owner=str(entry.get("owner", "")),
                   place=str(entry.get("place", "")),
                   dimensions_m=_matrix(entry.get("dimensions_m"), (3,), f"{where}.dimensions_m"),
                   T_world_object=_matrix(entry.get("T_world_object"), (4, 4), f"{where}.T_world_object"),
                   method=str(entry.get("method", "default")), taught_at=str(entry.get("taught_at", "")),
                   session=str(entry.get("session", "")), history=history)


class ObjectMap:
    """The objects of one robot in one SLAM map, loaded from and saved to ``path``."""

    def __init__(self, path: str | os.PathLike[str], robot: str = "robot", map_id: str = "default") -> None:
        self.path = pathlib.Path(path)
        self.robot, self.map_id = robot, map_id
        self.objects: list[MapObject] = []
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
        return m

    def save(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise DatasetError(f"cannot create {self.path.parent}: {exc.strerror or exc}") from None
        atomic_write_json(self.path, self.to_json())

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

    # --- edits (each saved at once) ------------------------------------------------------------
    def add(self, name: str, owner: str, place: str, dimensions_m: np.ndarray, T_world_object: np.ndarray,
            method: str = "default", session: str = "", replace: str | None = None) -> MapObject:
        """Adds a taught object (a new id) or, with ``replace`` = an id, puts the new box in its place
        (the id stays, the old box goes into its history). Saved atomically; returns the entry."""
        now = _now()
        dims = _matrix(dimensions_m, (3,), "dimensions_m")
        T = _matrix(T_world_object, (4, 4), "T_world_object")
        if replace is not None:
            old = self.get(replace)
            old.history.append({"at": now, "what": "replaced", "session": session,
                                "previous": {"dimensions_m": old.to_json()["dimensions_m"],
                                             "T_world_object": old.to_json()["T_world_object"],
                                             "session": old.session, "taught_at": old.taught_at}})
            old.name, old.owner, old.place, old.method = name, owner, place, method
            old.dimensions_m, old.T_world_object, old.session, old.taught_at = dims, T, session, now
            self.save()
            return old
        oid = sanitize_name(name, taken={o.id for o in self.objects})
        entry = MapObject(oid, name, owner, place, dims, T, method, now, session,
                          [{"at": now, "what": "taught", "session": session}])
        self.objects.append(entry)
        self.save()
        return entry

    def refined(self, object_id: str, session: str, view_id: str, T_world_object: np.ndarray,
                correction_m: float, correction_deg: float) -> None:
        """Notes a per-view refinement of the object's pose in its history (the map box stays)."""
        obj = self.get(object_id)
        obj.history.append({"at": _now(), "what": "refined", "session": session, "view": view_id,
                            "correction_m": round(float(correction_m), 5),
                            "correction_deg": round(float(correction_deg), 4),
                            "T_world_object": np.round(np.asarray(T_world_object, float), 6).tolist()})
        self.save()

    def remove(self, object_id: str) -> MapObject:
        obj = self.get(object_id)
        self.objects.remove(obj)
        self.removed.append({"id": obj.id, "name": obj.name, "at": _now(), "session": obj.session})
        self.save()
        return obj

    def rename(self, object_id: str, name: str | None = None, owner: str | None = None,
               place: str | None = None) -> MapObject:
        """New name/owner/place text for an object; its id (in file names and labels) stays."""
        obj = self.get(object_id)
        change: dict[str, Any] = {"at": _now(), "what": "renamed"}
        for key, value in (("name", name), ("owner", owner), ("place", place)):
            if value is not None:
                if key == "name" and not value.strip():
                    raise ValueError("the name must not be empty")
                change[key] = [getattr(obj, key), value]
                setattr(obj, key, value)
        obj.history.append(change)
        self.save()
        return obj
