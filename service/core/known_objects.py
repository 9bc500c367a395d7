"""The objects the robot knows in its SLAM map, as the service uses them.

:class:`KnownObjects` wraps the object map file (``labelbot.service.dataset.objects_map``): it is
read when the service starts (so the map survives a restart), an object whose box was accepted is
added (or replaces the one the person chose to replace) when its scan begins, and every scan labels
the other known objects too. Other writers change the file meanwhile (``labelbot objects``, the
dataset side's box after a refit or relabel, ``dataset.map_sync``): each change of any writer is
read-modify-write under the map's lock, and :attr:`KnownObjects.map` reads the file again when it
changed. Threads: the worker thread changes it; the status reads it from any thread.
"""
from __future__ import annotations

import dataclasses
import logging
import pathlib

import numpy as np

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.dataset.objects_map import MapObject, ObjectMap, map_path, recover
from labelbot.service.geometry.cuboid import Cuboid

log = logging.getLogger("labelbot.service")


def as_labeled(entry: MapObject) -> LabeledObject:
    """A known object as the labeler takes it (no feature points: it was taught in another scan)."""
    return LabeledObject(id=entry.id, name=entry.name, owner=entry.owner, place=entry.place,
                         cuboid_world=Cuboid(entry.dimensions_m, entry.T_world_object, entry.method),
                         method=entry.method, feature_points_camera={}, T_world_camera_at_label=np.eye(4),
                         details={"from_object_map": True, "taught_at": entry.taught_at,
                                  "taught_in_session": entry.session})


class KnownObjects:
    """The object map of this robot and map, kept on disk after every change.

    Other writers (``labelbot objects rename/remove``) may change the file while the service runs:
    every change here is read-modify-write under the map's lock, and :attr:`map` reads the file
    again when another writer replaced it. A damaged map file at start-up is kept aside with the
    objects it could read carried on (``objects_map.recover``); ``problem`` says so (status
    ``object_map_problem``). Threads: the worker thread changes it; the status may read it anywhere.
    """

    def __init__(self, root: str, robot: str, map_id: str) -> None:
        self.root, self.robot, self.map_id = root, robot, map_id
        self.failed: str | None = None     # why the last teach could not be written, if it could not
        self.problem: str | None = None    # the map file was damaged at start-up, or is unreadable now
        try:
            self._map = ObjectMap.open(root, robot, map_id)
        except DatasetError as exc:      # a damaged map must not stop the robot, nor be silently replaced
            self._map = self._recover(str(exc))
        # LabeledObject.key -> its map id (a resumed scan adds nothing); an explicit key, never id():
        # CPython reuses a freed object's address, and a new object took an old one's map id
        self._taught: dict[str, str] = {}
        if len(self._map):
            log.info("%d known objects in %s: %s", len(self._map), self._map.path.name,
                     ", ".join(o.id for o in self._map))

    def _recover(self, reason: str) -> ObjectMap:
        try:
            recovered, self.problem = recover(self.root, self.robot, self.map_id, reason)
        except DatasetError as exc:      # cannot even move it aside: no known objects, the file untouched
            self.problem = str(exc)
            recovered = ObjectMap(map_path(self.root, self.robot, self.map_id), self.robot, self.map_id)
            recovered.read_only = f"{exc}; nothing is added to it until it is fixed"
        if self.problem:
            log.error("%s", self.problem)
        else:
            self.problem = None
        return recovered

    @property
    def map(self) -> ObjectMap:
        """The map, read again first if another writer changed its file."""
        try:
            if self._map.refresh():
                log.info("the object map %s was changed by another writer: read again", self._map.path.name)
        except DatasetError as exc:
            problem = f"the object map cannot be read again ({exc}); the service keeps its last copy"
            if problem != self.problem:
                log.error("%s", problem)
                self.problem = problem
        return self._map

    def status(self) -> dict:
        """The status entries of the known objects: their ids and names, and the map's problem if any."""
        out: dict = {"known_objects": [{"id": o.id, "name": o.name} for o in self.map]}
        if self.problem:
            out["object_map_problem"] = self.problem
        return out

    def names(self) -> list[str]:
        return [o.name for o in self.map]

    def teach(self, obj: LabeledObject, replace: str | None = None) -> LabeledObject:
        """Adds ``obj`` to the map (or puts it in place of ``replace``); returns it with its map id."""
        key = obj.key
        if key in self._taught:
            return dataclasses.replace(obj, id=self._taught[key])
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
        return dataclasses.replace(obj, id=entry.id)      # the same key

    def session_opened(self, object_id: str, session_dir: str | None) -> None:
        if not session_dir:
            return
        try:
            self.map.session_opened(object_id, pathlib.Path(session_dir).name)
        except KeyError:
            return
        except DatasetError as exc:
            log.error("could not save the object map: %s", exc)

    def others(self, except_id: str | None) -> tuple[LabeledObject, ...]:
        """Every known object but ``except_id``, for labeling."""
        return tuple(as_labeled(o) for o in self.map if o.id != except_id)

    def chosen(self, ids: tuple[str, ...] = ()) -> tuple[LabeledObject, ...]:
        """The known objects with these ids (all of them for none); KeyError names a missing one."""
        if not ids:
            return tuple(as_labeled(o) for o in self.map)
        return tuple(as_labeled(self.map.get(i)) for i in ids)

