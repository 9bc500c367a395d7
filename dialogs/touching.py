"""The one-touch part of the dialog: the touched point, the robot's proposal and the person's answer,
and the table of objects taught in one go (docs/dialog.md, "One touch").

After the label: "Touch the <name> and close your left hand" (one hold, as a point's). The touched
point goes to the service (``ProposeBox``), which answers ``ProposalMade``: a box (state ``proposal``:
"Is this the <name>?") or none with the reason; the first time, the reason is said and the person is asked
once for a second touch, on the middle of another face (``touch`` again); a second refusal is said before
the six points (``P0``). In ``proposal`` a
right thumb up (with the left fist, as every command) accepts it (``AcceptObject``; state ``more``), a
right fist rejects it (``RejectProposal``; the six points), an open hand touches again. In ``more`` the
person says the next object's name (``NextObject``, then its label and its touch), thumbs up to scan
every object on the table, or cancels: the object accepted last is taken back (``UndoObject``) and
touched again.

Threading: only ``Dialog.process`` (one worker thread) calls it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.grammar import LabelParse

if TYPE_CHECKING:
    from labelbot.dialogs.machine import Dialog


@dataclass(frozen=True)
class TableEntry:
    """An object accepted for the scan: its label and how its box was made ("touch" or "corners")."""

    label: LabelParse
    how: str


class Touching:
    """The touch in, the proposal's answer out; the table of objects accepted for the scan."""

    def __init__(self, dialog: Dialog) -> None:
        self._d = dialog
        self.touch_m: np.ndarray | None = None          # the touched point (camera frame) of this object
        self.proposing = False                          # a proposal asked of the service
        self.proposal: ev.ProposalMade | None = None    # the one shown
        self.refusals = 0                               # proposals refused for this object (2: the corners)
        self.table: list[TableEntry] = []               # accepted, in order

    def clear(self) -> None:
        self.touch_m, self.proposing, self.proposal = None, False, None
        self.refusals = 0
        self.table.clear()

    @property
    def names(self) -> list[str]:
        return [e.label.name or "object" for e in self.table]

    # --- the touch and the proposal ---------------------------------------------------------------
    def touched(self, point_m: np.ndarray) -> None:
        """The service measured the touched point: ask for the proposal."""
        self.touch_m = np.array(point_m, dtype=float)
        self._d.fire("point_ok")

    def enter_proposing(self, source: str, why: str | None) -> None:
        if source != "paused":
            self.send_proposal()

    def send_proposal(self) -> None:
        if self.touch_m is None:
            return
        self.proposing = True
        self._d.emit(ev.ProposeBox(self.touch_m.copy()))

    def on_proposal_made(self, event: ev.ProposalMade) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if d.state != "proposing" or not self.proposing:
            return                                   # an answer to a cancelled request
        self.proposing = False
        if event.ok:
            self.proposal = event
            d.fire("proposed", why=_size_said(event.dimensions_m))
            return
        d.last_error = f"no proposal: {event.reason or 'no reason given'}"
        d.emit(ev.RejectProposal())
        self.refusals += 1
        reason = f"I cannot propose a box: {event.reason or 'I could not find it'}."
        then = "Touch the middle of another face of it." if self.refusals == 1 else "Show me its corners instead."
        d.fire("no_proposal", why=f"{reason} {then}")

    # --- the person's answer ----------------------------------------------------------------------
    def command(self, command: str) -> None:
        """``accept``, ``reject`` or ``cancel`` in ``proposal``/``proposing``; ``cancel`` in ``more``."""
        d = self._d
        if command == "accept" and d.state == "proposal":
            self._accepted("touch")
            d.emit(ev.AcceptObject())
            d.fire("accept")
        elif command == "reject" and d.state == "proposal":
            self.proposal = None
            d.emit(ev.RejectProposal())
            d.fire("reject", why="Then show me its corners.")
        elif command == "cancel" and d.state in ("proposal", "proposing"):
            self.proposing, self.proposal = False, None
            d.emit(ev.RejectProposal())
            d.fire("cancel")
        elif command == "cancel" and d.state == "more":
            self.undo()

    def _accepted(self, how: str) -> None:
        d = self._d
        assert d.label is not None, "an object on the table has a label"
        self.table.append(TableEntry(d.label, how))
        self.proposal, self.touch_m, self.refusals = None, None, 0

    def enter_more(self, source: str, why: str | None) -> None:
        if source == "validate":          # the six points of an object whose proposal was refused or wrong
            self._accepted("corners")
            self._d.emit(ev.AcceptObject())

    def undo(self) -> None:
        """Take back the object accepted last: its label comes back and it is touched again."""
        d = self._d
        if not self.table:
            return
        entry = self.table.pop()
        self.refusals = 0
        d.emit(ev.UndoObject())
        d.label = entry.label
        d.emit(ev.LabelSet(entry.label.name or "object", entry.label.owner, entry.label.place))
        d.points.clear()
        d.fire("cancel", why=f"I took the {entry.label.name} back.")

    def enter_name(self, source: str, why: str | None) -> None:
        self.refusals = 0                 # a label follows: its object's first touch
        if source == "more":              # the next object of the table
            self._d.label = None
            self._d.replace_known = False
            self._d.points.clear()
            self._d.emit(ev.NextObject())


def _size_said(dimensions_m: tuple[float, float, float] | None) -> str | None:
    """The proposed box's size as the prompt says it: "I see it: 40 by 30 by 28 centimetres." """
    if dimensions_m is None:
        return None
    return "I see it: " + " by ".join(f"{100.0 * float(v):.0f}" for v in dimensions_m) + " centimetres."
