"""The service's status: what it shows (prompt, countdown, views, errors) and how its drivers are.

:class:`StatusBoard` holds the facts the other parts report; :meth:`StatusBoard.status` turns them,
with the dialog's snapshot, into the ``labelbot/status/v1`` dict that ``labelbot ctl status`` and
the ``dialog_state`` key show.

Threads: the worker thread writes the board; ``status()`` and ``driver_status()`` are also called
from remote control's thread (they only read).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from labelbot.dialogs.machine import Dialog
from labelbot.drivers.interfaces import Driver, HandTracker
from labelbot.service.core.freshness import FreshnessWatch

AliveFn = Callable[[], set[str]]


@dataclass
class StatusBoard:
    """The service's facts for its status (written by the worker thread only)."""

    prompt: str = ""
    countdown: dict | None = None
    last_error: str | None = None
    processed_stamp_ns: int = 0
    session_dir: str | None = None
    views_saved: list[str] = field(default_factory=list)
    damaged_sessions: list[str] = field(default_factory=list)   # set aside at start-up (recovery.py)


def driver_status(drivers: dict[str, Driver | HandTracker | None], alive: set[str] | None,
                  freshness: FreshnessWatch) -> dict[str, str]:
    """kind -> "alive" | "missing" | "in-process" | "stale" for every input the service needs.

    A remote driver (fed over the bus) is alive while its liveliness token is; ``alive`` None
    means the service has no bus to ask.
    """
    out = {}
    for kind, driver in drivers.items():
        if driver is None:
            continue
        if driver.remote and alive is not None:
            state = "alive" if kind in alive else "missing"
        else:
            state = "in-process"
        if freshness.is_stale(kind):
            state = "stale"
        out[kind] = state
    return out


def status_dict(board: StatusBoard, label: tuple[str, str, str] | None, dialog: Dialog,
                drivers: dict[str, str], freshness: FreshnessWatch, check: dict | None = None,
                box_camera: dict | None = None) -> dict:
    """The service status (schema labelbot/status/v1 plus extra keys); ``label`` is (name, owner,
    place) once said."""
    snap = dialog.snapshot()
    name, owner, place = label or (None, None, None)
    points = snap.get("points") or {}
    names = sorted(points) if isinstance(points, dict) else list(points)
    return {
        "state": str(snap.get("state")),
        "object": name,
        "owner": owner,
        "place": place,
        "points": len(names),
        "point_names": names,
        "views_saved": len(board.views_saved),
        "view_ids": list(board.views_saved),
        "session": board.session_dir,
        "drivers": drivers,
        "stale_inputs": freshness.stale_inputs(),
        "dropped_stamps": freshness.dropped(),
        "prompt": board.prompt,
        "countdown": board.countdown,
        "last_error": board.last_error or snap.get("last_error"),
        "processed_stamp_ns": int(board.processed_stamp_ns),
        # for the robot's screen: the points (camera frame at labeling), the check, the fitted box
        "points_m": {k: [float(x) for x in v] for k, v in points.items()} if isinstance(points, dict) else {},
        "check": check,
        "box_camera": box_camera,
        **({"damaged_sessions": list(board.damaged_sessions)} if board.damaged_sessions else {}),
        **({"stamp_problems": problems} if (problems := freshness.stamp_problems()) else {}),
    }
