"""The objects the robot knows in its SLAM map, as the service uses them.

:class:`KnownObjects` wraps the object map file (``labelbot.service.dataset.objects_map``): it is
read when the service starts (so the map survives a restart), an object whose box was accepted is
added (or replaces the one the person chose to replace) when its scan begins, and every scan labels
the other known objects too. Threads: only the service's worker thread calls it.
"""
from __future__ import annotations

import logging
import pathlib
from typing import TYPE_CHECKING

import numpy as np

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.objects_map import MapObject, ObjectMap

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject

log = logging.getLogger("labelbot.service")


def as_labeled(entry: MapObject) -> LabeledObject:
    """A known object as the labeler takes it (no feature points: it was taught in another scan)."""
    from labelbot.service.dataset.labeling import LabeledObject
    from labelbot.service.geometry.cuboid import Cuboid
    return LabeledObject(id=entry.id, name=entry.name, owner=entry.owner, place=entry.place,
                         cuboid_world=Cuboid(entry.dimensions_m, entry.T_world_object, entry.method),
                         method=entry.method, feature_points_camera={}, T_world_camera_at_label=np.eye(4),
                         details={"from_object_map": True, "taught_at": entry.taught_at,
                                  "taught_in_session": entry.session})


class KnownObjects:
    """The object map of this robot and map, kept on disk after every change."""

    def __init__(self, root: str, robot: str, map_id: str) -> None:
        self.root, self.robot, self.map_id = root, robot, map_id
        self.failed: str | None = None     # why the last teach could not be written, if it could not
        try:
            self.map = ObjectMap.open(root, robot, map_id)
        except DatasetError as exc:      # a damaged map must not stop the robot: start afresh, keep the file
            log.error("the object map cannot be read (%s); starting with no known objects", exc)
            self.map = ObjectMap(pathlib.Path(root) / "unreadable-object-map.json", robot, map_id)
            from labelbot.service.dataset.objects_map import map_path
            self.map.path = map_path(root, robot, map_id).with_suffix(".new.json")
        self._taught: dict[int, str] = {}   # id(LabeledObject) -> its map id (a resumed scan adds nothing)
        if len(self.map):
            log.info("%d known objects in %s: %s", len(self.map), self.map.path.name,
                     ", ".join(o.id for o in self.map))

    def _fresh(self) -> None:
        """The map as it is on disk now: the dataset side writes the box the labels use into it after a
        session's final refit or relabel (dataset.map_sync), and ``labelbot objects`` edits it; an
        unreadable file leaves the copy in memory."""
        if self.map.path.is_file():
            try:
                self.map = ObjectMap.load(self.map.path)
            except DatasetError as exc:
                log.warning("the object map could not be read again (%s); using the copy in memory", exc)

    def names(self) -> list[str]:
        self._fresh()
        return [o.name for o in self.map]

    def teach(self, obj: LabeledObject, replace: str | None = None) -> LabeledObject:
        """Adds ``obj`` to the map (or puts it in place of ``replace``); returns it with its map id."""
        import dataclasses
        key = id(obj)
        if key in self._taught:
            return dataclasses.replace(obj, id=self._taught[key])
        self._fresh()
        try:
            entry = self.map.add(obj.name, obj.owner, obj.place, obj.dimensions_m, obj.T_world_object,
                                 obj.method, replace=replace)
        except (DatasetError, KeyError) as exc:
            # said once by the service: as a warning if the session goes on, or not at all when the
            # session cannot start either (a full disk: its one line says why)
            self.failed = f"could not add {obj.name!r} to the object map: {exc}"
            log.info(self.failed)
            return obj
        self._taught[key] = entry.id
        log.info("object map: %s %s (%s)", "replaced" if replace else "added", entry.id, entry.name)
        taught = dataclasses.replace(obj, id=entry.id)
        self._taught[id(taught)] = entry.id
        return taught

    def session_opened(self, object_id: str, session_dir: str | None) -> None:
        if not session_dir:
            return
        self._fresh()
        try:
            entry = self.map.get(object_id)
        except KeyError:
            return
        entry.session = pathlib.Path(session_dir).name
        if entry.history and not entry.history[-1].get("session"):
            entry.history[-1]["session"] = entry.session
        try:
            self.map.save()
        except DatasetError as exc:
            log.error("could not save the object map: %s", exc)

    def others(self, except_id: str | None) -> tuple[LabeledObject, ...]:
        """Every known object but ``except_id``, for labeling."""
        self._fresh()
        return tuple(as_labeled(o) for o in self.map if o.id != except_id)

    def chosen(self, ids: tuple[str, ...] = ()) -> tuple[LabeledObject, ...]:
        """The known objects with these ids (all of them for none); KeyError names a missing one."""
        self._fresh()
        if not ids:
            return tuple(as_labeled(o) for o in self.map)
        return tuple(as_labeled(self.map.get(i)) for i in ids)

