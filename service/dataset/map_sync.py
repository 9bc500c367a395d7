"""One box per object: the object map follows the box the labels on disk use.

A teaching session's box changes after the scan: the final refit from every view, a relabel from a
corrected trajectory (the box moved by the corrected teaching pose), the refit after it, and
``relabel --undo`` restoring an earlier one. After each, :func:`sync_taught_box` writes the session's
taught box (its ``dataset.json`` entry, which its labels use) into the object map
(``objects-<robot>-<map>.json``) with a ``history`` entry ``{"what": "box", "reason", "session",
"previous": {dimensions_m, T_world_object}}``, so ``labelbot objects``, the report and a later scan of
known objects all start from that box. Only when the map's entry still comes from this session: an
object re-taught in a later session keeps the later box. A session without a robot and map in its
``dataset.json`` (written before they were kept) or without a map file changes nothing.
"""
from __future__ import annotations

import datetime as _dt
import logging
import pathlib

import numpy as np

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.objects_map import ObjectMap, map_path
from labelbot.service.dataset.session import load_session

log = logging.getLogger("labelbot.service")

__all__ = ["BOX_TOLERANCE_M", "sync_taught_box"]

BOX_TOLERANCE_M = 1e-5     # a box this close to the map's is the same box (rounding of the JSON)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), atol=BOX_TOLERANCE_M))


def sync_taught_box(session_dir: str | pathlib.Path, reason: str) -> str | None:
    """Writes the session's taught box into its object map; returns a line saying what changed (None:
    nothing to do). DatasetError when the map cannot be read or written."""
    session = load_session(pathlib.Path(session_dir))
    taught = session.taught
    robot, map_id = session.index.get("robot"), session.index.get("map")
    if taught is None or not isinstance(robot, str) or not isinstance(map_id, str):
        return None
    path = map_path(session.path.parent, robot, map_id)
    if not path.is_file():
        return None
    objects = ObjectMap.load(path)
    dims, T = np.asarray(taught.dimensions_m, float), np.asarray(taught.T_world_object, float)
    with objects.editing() as edit:       # one writer at a time: read again under the map's lock
        try:
            entry = objects.get(taught.id)
        except KeyError:
            entry = None          # removed from the map meanwhile
        if (entry is None or (entry.session and entry.session != session.path.name)   # re-taught later
                or (_same(entry.dimensions_m, dims) and _same(entry.T_world_object, T))):
            edit.skip()
            return None
        previous = entry.to_json()
        entry.history.append({"at": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"), "what": "box",
                              "reason": str(reason), "session": session.path.name,
                              "previous": {"dimensions_m": previous["dimensions_m"],
                                           "T_world_object": previous["T_world_object"]}})
        entry.dimensions_m, entry.T_world_object = dims, T
    return (f"object map: {taught.id} now {' x '.join(f'{v:.3f}' for v in dims)} m "
            f"(was {' x '.join(f'{v:.3f}' for v in previous['dimensions_m'])}; {reason})")


def sync_quietly(session_dir: str | pathlib.Path, reason: str) -> None:
    """:func:`sync_taught_box`, logged; a failure is logged and leaves the map as it was."""
    try:
        line = sync_taught_box(session_dir, reason)
    except (DatasetError, OSError) as exc:
        log.warning("the object map could not take the box of %s: %s", pathlib.Path(session_dir).name, exc)
        return
    if line:
        log.info(line)
