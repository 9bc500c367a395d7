"""What the service is waiting for, in words, from its status dict — logged at start and while it waits.

``waiting_for(status, keys)`` turns a status dict (``LabelingService.status()``) into short phrases:
a driver nobody runs, SLAM poses that do not come, a spoken label, the next pointing. A
:class:`WaitingReporter` logs the list when it changes and again every ``repeat_s`` while it stays
the same, so a person watching ``journalctl -u labelbot -f`` always sees why nothing happens.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

log = logging.getLogger("labelbot.service")

# dialog states in which the service waits for the person to teach a new object
IDLE_STATES = ("idle",)
POINT_STATES = ("P0", "P1", "P2", "P3", "Aux1", "Aux2")
# role of the key each remote driver publishes
DRIVER_KEYS = {"camera": "camera_info",   # sent with every frame, raw color or a JPEG
               "hands": "hands", "speech": "speech", "slam": "slam_pose",
               "base": "base_odom"}


def _key(keys: Any, kind: str) -> str:
    if keys is None:
        return ""
    try:
        return f" on {keys.key(DRIVER_KEYS[kind])}"
    except (KeyError, ValueError, AttributeError):
        return ""


def waiting_for(status: Mapping[str, Any], keys: Any = None) -> list[str]:
    """What the service waits for now (empty when it is busy doing something)."""
    out: list[str] = []
    drivers = status.get("drivers") or {}
    for kind in ("camera", "hands", "speech", "base"):
        state = drivers.get(kind)
        if state == "missing":
            out.append(f"the {kind} driver (nothing publishes{_key(keys, kind)}; start `labelbot driver {kind}`)")
        elif state == "stale":
            out.append(f"{kind} data (the {kind} driver stopped sending)")
    problems = status.get("stamp_problems") or {}
    for kind, problem in sorted(problems.items()):   # messages arrive but are dropped: say why
        out.append(f"usable {'SLAM poses' if kind == 'slam' else kind + ' messages'}: they arrive {problem}")
    slam = drivers.get("slam")
    if slam in ("missing", "stale") and "slam" not in problems:
        out.append(f"a SLAM pose{_key(keys, 'slam')} (is RTAB-Map running and the bridge connected?)")
    state = str(status.get("state") or "")
    if state in IDLE_STATES:
        out.append("a spoken label, e.g. 'start mug space desk end' (or `labelbot ctl label \"start mug end\"`)")
    elif state in POINT_STATES:
        out.append(f"the person to point at {state}")
    elif state == "touch":
        out.append(f"the person to touch the {status.get('object') or 'object'} and close the left hand")
    elif state == "proposal":
        out.append("the person's answer to the proposed box (right thumb up: yes; right fist: the six corners)")
    elif state == "more":
        out.append("the next object's name, or a right thumb up with the left hand closed to scan")
    return out


class WaitingReporter:
    """Logs ``waiting for: …`` from ``status()`` at start, on every change and every ``repeat_s``.

    ``on_change(text)`` (optional) gets the same text, e.g. for systemd's STATUS=.
    """

    def __init__(self, status: Callable[[], Mapping[str, Any]], keys: Any = None, repeat_s: float = 10.0,
                 check_s: float = 1.0, logger: logging.Logger = log,
                 on_change: Callable[[str], None] | None = None) -> None:
        self.status = status
        self.keys = keys
        self.repeat_s = repeat_s
        self.check_s = check_s
        self.log = logger
        self.on_change = on_change
        self.last: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def text(self) -> str:
        try:
            what = waiting_for(self.status(), self.keys)
        except Exception as exc:  # noqa: BLE001 - a status that fails must not stop the service
            return f"(status unavailable: {type(exc).__name__}: {exc})"
        return "waiting for " + "; ".join(what) if what else ""

    def tick(self, since_logged_s: float) -> bool:
        """Logs if the text changed or ``repeat_s`` passed; True when it logged."""
        text = self.text()
        changed = text != self.last
        if changed and self.on_change is not None:
            self.on_change(text or "working")
        if text and (changed or since_logged_s >= self.repeat_s):
            self.log.info("%s", text)
            self.last = text
            return True
        self.last = text
        return False

    def _run(self) -> None:
        since = 0.0
        while True:
            since = 0.0 if self.tick(since) else since + self.check_s
            if self._stop.wait(self.check_s):
                return

    def start(self) -> WaitingReporter:
        self._thread = threading.Thread(target=self._run, name="waiting-reporter", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
