"""What a crash left behind: sessions that were interrupted, repaired when the service starts.

A session is *interrupted* when its writer did not close it: the ``.lock`` file is still there
(a crash, a kill, a power cut), or its ``scan.json`` (written by the scan at every view) does not
say ``finished``. At start-up the service repairs every interrupted session under its dataset
root that no other writer holds (temp leftovers removed, complete views adopted: the same repair
as ``labelbot repair``) and reports them in its status (``interrupted_sessions``).

Threads: called once by the thread that starts the service, before the worker runs.
"""
from __future__ import annotations

import json
import logging
import pathlib

from labelbot.service.core.writer_thread import SCAN_FILE
from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.session import INDEX, repair_session

log = logging.getLogger("labelbot.service")


def _scan_summary(session: pathlib.Path) -> dict | None:
    try:
        data = json.loads((session / SCAN_FILE).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def repair_interrupted(root: str | pathlib.Path) -> list[dict]:
    """Repairs the interrupted sessions under ``root``; one dict per session, oldest first:
    ``session`` (folder), ``views`` (indexed after the repair), ``removed`` / ``adopted`` (what the
    repair did) and ``missing_stops`` (the planned stops without a view, when ``scan.json`` tells)."""
    root = pathlib.Path(root)
    try:
        folders = sorted(p for p in root.iterdir() if (p / INDEX).is_file())
    except OSError:
        return []                       # no dataset yet
    out = []
    for folder in folders:
        summary = _scan_summary(folder)
        locked = (folder / ".lock").exists()
        if not locked and (summary is None or summary.get("finished", True)):
            continue
        entry: dict = {"session": str(folder), "removed": 0, "adopted": []}
        if locked:
            try:
                repair = repair_session(folder)
            except DatasetError as exc:     # open in a running writer, or unreadable: leave it alone
                log.info("interrupted session %s not repaired: %s", folder, exc)
                continue
            entry.update(removed=len(repair.removed), adopted=list(repair.adopted))
        try:
            index = json.loads((folder / INDEX).read_text())
            entry["views"] = len(index.get("views", []))
        except (OSError, ValueError):
            entry["views"] = 0
        if summary is not None:
            saved = set(summary.get("saved_stops") or [])
            planned = len(summary.get("stops") or []) + 1
            entry["missing_stops"] = [k for k in range(planned) if k not in saved]
            entry["stops"] = [list(map(float, g)) for g in summary.get("stops") or []]
        log.info("interrupted session %s repaired at start-up: %d views, %d leftovers removed, %d views adopted",
                 folder, entry["views"], entry["removed"], len(entry["adopted"]))
        out.append(entry)
    return out


def resumable(entry: dict) -> bool:
    """Has this interrupted session planned stops (beyond the labeling spot) without a view?"""
    return bool(entry.get("stops")) and any(k > 0 for k in entry.get("missing_stops", []))
