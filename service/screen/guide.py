"""What the screen shows for each dialog state, as data: the progress step, the guide card, the buttons.

One row of :data:`PRESENTATION` per dialog state. A state without a row (a new one the page does not
know yet) still works: its prompt shows, no progress step is framed, the guide card shows the prompt
only, and Cancel / Abort are offered. A new state plugs in with one row here (its step, its guide
card, its buttons) and, for a drawing of its own, a guide kind the page draws (``screen.js``,
``GUIDES``). ``proposal`` is that kind for a box the robot proposes: any state whose status carries
a ``proposal`` (``name``, ``question``, ``box_camera``) shows it.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from labelbot.service.dataset.preview import PALETTE_RGB
from labelbot.service.screen.pictogram import pictogram
from labelbot.wire.types import POINT_NAMES

# the progress strip, left to right
STEPS: tuple[str, ...] = ("name", *POINT_NAMES, "check", "scan", "views")
TEACHING = ("name", "clash", *POINT_NAMES, "validate", "ready")


@dataclass(frozen=True)
class StatePresentation:
    step: str | None              # the progress step framed while in this state
    guide: str                    # the guide card (screen.js GUIDES)
    buttons: frozenset[str]       # the control ops offered (cancel, abort, scan, label)


def _p(step: str | None, guide: str, *buttons: str) -> StatePresentation:
    return StatePresentation(step, guide, frozenset(buttons))


PRESENTATION: dict[str, StatePresentation] = {
    "idle": _p(None, "idle", "label"),
    "name": _p("name", "name", "cancel", "abort", "label"),
    "clash": _p("name", "clash", "cancel", "abort"),
    **{p: _p(p, "points", "cancel", "abort") for p in POINT_NAMES},
    "validate": _p("check", "check", "cancel", "abort"),
    "rejected": _p("check", "check", "abort"),
    "give_up": _p("check", "check", "abort"),
    "ready": _p("scan", "box", "cancel", "abort", "scan"),
    "scan": _p("scan", "scan", "abort"),
    "save": _p("scan", "scan", "abort"),
    "paused": _p(None, "paused", "abort"),
    "done": _p("views", "saved"),
    # one touch per object (dialogs/touching.py): the touch, the proposal asked about, the table so far
    "touch": _p(None, "prompt", "cancel", "abort"),
    "proposing": _p("check", "check", "cancel", "abort"),
    "proposal": _p("check", "proposal", "cancel", "abort"),
    "more": _p("scan", "prompt", "cancel", "abort", "scan"),
}
UNKNOWN = _p(None, "prompt", "cancel", "abort")
AFTER_CHECK = ("ready", "more", "scan", "save", "done")
PICTOGRAM = pictogram()
NEXT_AFTER_DONE = ("Say 'start', a name and 'end' to teach the next object, or thumb up with your right hand "
                   "and close your left hand to scan the objects I know.")


def presentation(state: str) -> StatePresentation:
    return PRESENTATION.get(state, UNKNOWN)


def _step_class(step: str, status: Mapping[str, Any], now: str | None) -> str:
    state = str(status.get("state") or "")
    names = status.get("point_names") or []
    if step == now:
        return "now failed" if state in ("rejected", "give_up") else "now"
    if step in POINT_NAMES:
        return "done" if step in names else ""
    if step == "name":
        return "done" if status.get("object") else ""
    if step == "check":
        return "done" if state in AFTER_CHECK else ""
    if step == "scan":
        return "done" if state == "done" else ""
    return "done" if int(status.get("views_saved") or 0) > 0 else ""


def progress(status: Mapping[str, Any]) -> list[dict[str, str]]:
    """The strip: each step's text and class (``done``, ``now``, ``now failed`` or empty)."""
    now = presentation(str(status.get("state") or "")).step
    out = []
    for step in STEPS:
        n = int(status.get("views_saved") or 0)
        text = (f"{n} view" if n == 1 else f"{n} views") if step == "views" else step
        out.append({"step": step, "text": text, "cls": _step_class(step, status, now)})
    return out


def buttons(status: Mapping[str, Any], connected: bool) -> dict[str, bool]:
    """op -> enabled. Nothing is enabled before the service answered; Start scan in idle scans the
    known objects (when there are any)."""
    state = str(status.get("state") or "")
    offered = presentation(state).buttons if connected else frozenset()
    out = {op: op in offered for op in ("cancel", "abort", "scan", "label")}
    if connected and state == "idle" and status.get("known_objects"):
        out["scan"] = True
    return out


def saved_summary(status: Mapping[str, Any]) -> dict[str, Any] | None:
    """What the finished session saved (object, views, folder) and what the person can do next."""
    if not status.get("session"):
        return None
    return {"object": status.get("object"), "views": int(status.get("views_saved") or 0),
            "where": str(status["session"]), "next": NEXT_AFTER_DONE}


def proposal_of(status: Mapping[str, Any]) -> dict[str, Any] | None:
    """A box the robot proposes (``status["proposal"]``): its name, the question and its drawing."""
    prop = status.get("proposal")
    if not isinstance(prop, Mapping):
        return None
    box = prop.get("box_camera") if isinstance(prop.get("box_camera"), Mapping) else {}
    dims = box.get("dimensions_m") if box else None
    name = str(prop.get("name") or "object")
    question = str(prop.get("question") or f"Is this the {name}?")
    try:
        drawing = pictogram(dims)
    except (TypeError, ValueError):
        drawing = pictogram()
    return {"name": name, "question": question, "pictogram": drawing}


def ui_model(status: Mapping[str, Any], connected: bool) -> dict[str, Any]:
    """The page's per-state part of the model."""
    state = str(status.get("state") or "")
    pres = presentation(state)
    proposal = proposal_of(status)
    return {"steps": progress(status), "guide": "proposal" if proposal else pres.guide,
            "buttons": buttons(status, connected), "point_names": list(POINT_NAMES),
            "next_point": state if state in POINT_NAMES else None, "proposal": proposal,
            "pictogram": PICTOGRAM, "palette": PALETTE_RGB,
            "saved": saved_summary(status) if state == "done" or (state == "idle" and status.get("views_saved"))
            else None}
