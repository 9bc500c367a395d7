"""The scan part of the dialog: halts, saved and failed views, the end of a scan, and the one rule of
when a scan may start (:func:`scan_refusal`, also what ``ctl scan`` and the service's remote control ask).

Threading: only ``Dialog.process`` (one worker thread) calls the :class:`Scanning` part.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from labelbot.dialogs import events as ev

if TYPE_CHECKING:
    from labelbot.dialogs.machine import Dialog

RefusalKind = Literal["no_objects", "unknown", "not_idle", "running", "paused", "no_box"]


@dataclass(frozen=True)
class ScanRefusal:
    """Why a scan cannot start now: said to the person (``spoken``) or to an engineer (``text``)."""

    kind: RefusalKind
    state: str
    ids: tuple[str, ...] = ()
    known: tuple[str, ...] = ()

    def spoken(self) -> str:
        if self.kind == "no_objects":
            return "I know no objects yet: teach me one first."
        if self.kind == "unknown":
            return f"I know no object {', '.join(self.ids)} (I know {', '.join(self.known)})."
        return self.text()

    def text(self) -> str:
        return {
            "no_objects": "the robot knows no objects yet: teach one first",
            "unknown": f"no known object {', '.join(self.ids)} (known: {', '.join(self.known)})",
            "not_idle": f"a scan of known objects ({', '.join(self.ids)}) starts from idle, not in state {self.state}",
            "running": f"a scan is already running (state {self.state})",
            "paused": "the dialog is paused (an input went stale): it carries on when the input is back",
            "no_box": f"no box is fitted yet (state {self.state}); a scan starts once an object is taught: its "
                      "touch's proposal accepted (state more) or its six points taken and checked (state ready)",
        }[self.kind]


def scan_refusal(state: str, known_ids: Sequence[str], ids: Sequence[str] = ()) -> ScanRefusal | None:
    """The one rule of when a scan may start (a thumb up, ``ctl scan``, the screen's button).

    In ``idle`` it is a scan of the known objects ``ids`` (``()`` = all of them): refused when the robot
    knows none or an id is unknown. In ``ready`` the checked box is scanned (``ids`` must be empty).
    Anywhere else there is nothing to scan yet, or a scan is already running. None = it may start.
    """
    ids, known = tuple(ids), tuple(known_ids)
    if state == "idle":
        if not known:
            return ScanRefusal("no_objects", state)
        unknown = tuple(i for i in ids if i not in known)
        return ScanRefusal("unknown", state, unknown, known) if unknown else None
    if ids:
        return ScanRefusal("not_idle", state, ids)
    if state in ("ready", "more"):
        return None
    if state in ("scan", "save", "paused"):
        return ScanRefusal("running" if state != "paused" else "paused", state)
    return ScanRefusal("no_box", state)


class Scanning:
    """The scan's events in, the next save or the end of the session out."""

    def __init__(self, dialog: Dialog) -> None:
        self._d = dialog
        self.save_index = 0
        self.views_lost = 0                  # failed saves of this session
        self._finish_after_save = False
        self.finish_note: str | None = None  # why the scan ended short (the service's ScanFinished note)

    def clear(self) -> None:
        self.views_lost = 0
        self._finish_after_save = False
        self.finish_note = None

    def done_prompt(self) -> str | None:
        """What ``done`` says after a scan, when it is not the state's own prompt: the known objects labeled,
        views lost, or why the scan ended short (no safe stop, goals the base refused)."""
        d = self._d
        lost, note = self.views_lost, self.finish_note
        tail = f" ({note[0].upper()}{note[1:]}.)" if note else ""
        if lost > 0:
            return f"Done, but {lost} of {lost + len(d.views)} views were lost ({d.last_error or 'not saved'}).{tail}"
        if d.known_scan is not None:
            return f"Done: the known objects are labeled.{tail}"
        return f"Done: the object is labeled.{tail}" if note else None

    def on_halted(self, event: ev.Halted) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if d.state == "scan":
            self.save_index = int(event.stop_index)
            d.fire("halt")
            d.emit(ev.SaveView(self.save_index))

    def on_view_saved(self, event: ev.ViewSaved) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if d.state == "save":
            d.views.append(event.view_id)
            self._after_save()

    def on_save_failed(self, event: ev.SaveFailed) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if d.state == "save":
            d.last_error = f"view not saved: {event.reason}"
            self.views_lost += 1
            self._after_save()

    def _after_save(self) -> None:
        self._d.fire("finish" if self._finish_after_save else "saved")

    def on_scan_finished(self, event: ev.ScanFinished) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        self.finish_note = event.note or self.finish_note
        if d.state == "scan":
            d.fire("finish")
        elif d.state == "save":
            self._finish_after_save = True

    def on_remote_scan(self, event: ev.RemoteScan) -> None:
        d = self._d
        if d.state == "idle":
            self.start_known_scan(tuple(event.objects))
        elif event.objects:
            refusal = scan_refusal(d.state, d.known_ids, tuple(event.objects))
            d.last_error = refusal.text() if refusal else None
        else:
            d.fire("scan")

    def start_known_scan(self, ids: tuple[str, ...]) -> None:
        """Idle: scan the known objects ``ids`` (all for none) with no object taught; an empty object
        map or an unknown id is said (a re-prompt), not scanned."""
        d = self._d
        refusal = scan_refusal(d.state, d.known_ids, ids)
        if refusal is not None:
            d.reprompt(refusal.spoken())
            return
        d.known_scan = tuple(dict.fromkeys(ids))
        if not d.fire("scan_known"):
            d.known_scan = None

    def on_remote_resume(self, event: ev.RemoteResume) -> None:
        self._d.fire("resume_scan")
