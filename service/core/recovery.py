"""What a crash left behind: sessions that were interrupted, repaired when the service starts.

A session is *interrupted* when its writer did not close it: the ``.lock`` file is still there
(a crash, a kill, a power cut), or its ``scan.json`` (written by the scan at every view) does not
say ``finished``. At start-up the service repairs every interrupted session under its dataset
root that no other writer holds (temp leftovers removed, complete views adopted: the same repair
as ``labelbot repair``) and reports them in its status (``interrupted_sessions``).

A session the check cannot read (its ``dataset.json`` or ``scan.json`` damaged: wrong types, cut
off, not JSON) must not stop the robot: it is *set aside*, moved with every file to
``<root>/damaged/<session id>`` (never deleted), named in the log and in the status
(``damaged_sessions``), and the service starts. A complete view folder that is not indexed and
whose labels are unreadable is left where it is, not adopted, and reported the same way.

Threads: called once by the thread that starts the service, before the worker runs.
"""
from __future__ import annotations

import json
import logging
import math
import os
import pathlib
from typing import NamedTuple

from labelbot.service.core.writer_thread import SCAN_FILE
from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.session import INDEX, SessionBusy, check_index, repair_session, session_busy

log = logging.getLogger("labelbot.service")

DAMAGED = "damaged"       # <root>/damaged/<session id>: sessions set aside at start-up


class Recovery(NamedTuple):
    """What the start-up check found: the interrupted sessions (one dict each, see
    :func:`repair_interrupted`) and one line per session or view it set aside."""

    interrupted: list[dict]
    damaged: list[str]


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_scan_summary(session: pathlib.Path) -> dict | None:
    """The session's ``scan.json`` checked (None: it has none); DatasetError naming what is wrong."""
    path = session / SCAN_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{SCAN_FILE} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{SCAN_FILE} must hold a JSON object")
    stops, saved = data.get("stops") or [], data.get("saved_stops") or []
    if not isinstance(stops, list) or not all(isinstance(g, list) and len(g) == 3 and all(map(_finite, g))
                                              for g in stops):
        raise DatasetError(f"{SCAN_FILE}: stops must be a list of [x, y, yaw] numbers")
    if not isinstance(saved, list) or not all(isinstance(k, int) and not isinstance(k, bool) for k in saved):
        raise DatasetError(f"{SCAN_FILE}: saved_stops must be a list of stop numbers")
    if not isinstance(data.get("finished", True), bool):
        raise DatasetError(f"{SCAN_FILE}: finished must be true or false")
    return data


def set_aside(folder: pathlib.Path, reason: str) -> str:
    """Moves a damaged session to ``<root>/damaged/`` (a free name there); returns the status line."""
    target_dir = folder.parent / DAMAGED
    target = target_dir / folder.name
    n = 1
    while target.exists():
        n += 1
        target = target_dir / f"{folder.name}-{n}"
    try:
        target_dir.mkdir(exist_ok=True)
        os.rename(folder, target)
    except OSError as exc:
        line = f"{folder.name}: {reason}; could not be moved aside ({exc.strerror or exc}), left in place"
    else:
        line = f"{folder.name}: {reason}; moved to {target}"
    log.error("damaged session %s", line)
    return line


def _check_one(folder: pathlib.Path) -> dict | None:
    """The interrupted-session entry of ``folder`` (None: it is not interrupted, or a writer holds
    it); DatasetError when the session is damaged."""
    locked = (folder / ".lock").exists()
    if locked and session_busy(folder):     # a running writer's session is never judged, nor moved
        log.info("session %s is open in another writer: not checked", folder)
        return None
    summary = read_scan_summary(folder)
    if not locked and (summary is None or summary.get("finished", True)):
        return None
    entry: dict = {"session": str(folder), "removed": 0, "adopted": [], "damaged_views": []}
    if locked:
        try:
            repair = repair_session(folder)
        except SessionBusy as exc:      # open in a running writer: leave it alone
            log.info("interrupted session %s not repaired: %s", folder, exc)
            return None
        entry.update(removed=len(repair.removed), adopted=list(repair.adopted),
                     damaged_views=[f"view {v} not adopted ({why})" for v, why in repair.damaged])
    try:
        index = json.loads((folder / INDEX).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{INDEX} is unreadable ({exc})") from None
    if not isinstance(index, dict):
        raise DatasetError(f"{INDEX} must hold a JSON object")
    check_index(index, INDEX)
    entry["views"] = len(index.get("views", []))
    if summary is not None:
        saved = set(summary.get("saved_stops") or [])
        planned = len(summary.get("stops") or []) + 1
        entry["missing_stops"] = [k for k in range(planned) if k not in saved]
        entry["stops"] = [list(map(float, g)) for g in summary.get("stops") or []]
    log.info("interrupted session %s repaired at start-up: %d views, %d leftovers removed, %d views adopted",
             folder, entry["views"], entry["removed"], len(entry["adopted"]))
    return entry


def repair_interrupted(root: str | pathlib.Path) -> Recovery:
    """Repairs the interrupted sessions under ``root`` and sets the damaged ones aside. Each
    interrupted entry, oldest first: ``session`` (folder), ``views`` (indexed after the repair),
    ``removed`` / ``adopted`` (what the repair did), ``damaged_views`` and ``missing_stops`` (the
    planned stops without a view, when ``scan.json`` tells)."""
    root = pathlib.Path(root)
    out = Recovery([], [])
    try:
        folders = sorted(p for p in root.iterdir() if p.name != DAMAGED and (p / INDEX).is_file())
    except OSError:
        return out                       # no dataset yet
    for folder in folders:
        try:
            entry = _check_one(folder)
        except Exception as exc:  # noqa: BLE001 - one damaged session must not stop the robot
            why = str(exc) if isinstance(exc, DatasetError) else f"{type(exc).__name__}: {exc}"
            out.damaged.append(set_aside(folder, why))
            continue
        if entry is None:
            continue
        for line in entry["damaged_views"]:
            out.damaged.append(f"{folder.name}: {line}; the view is left where it is")
            log.error("damaged view in session %s: %s", folder, line)
        out.interrupted.append(entry)
    return out


def resumable(entry: dict) -> bool:
    """Has this interrupted session planned stops (beyond the labeling spot) without a view?"""
    return bool(entry.get("stops")) and any(k > 0 for k in entry.get("missing_stops", []))
