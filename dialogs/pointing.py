"""The hands part of the dialog: the confirmation gates, the fingertip samples of a pointing, the
hand commands, the measured points and the box check.

Threading: only ``Dialog.process`` (one worker thread) calls it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.confirm import ConfirmGate
from labelbot.dialogs.events import POINT_NAMES
from labelbot.dialogs.flow import HAND_COMMANDS, STATE_GESTURES
from labelbot.dialogs.gestures import GestureResult, classify

if TYPE_CHECKING:
    from labelbot.dialogs.machine import Dialog


class Pointing:
    """Gestures in, commands out; the samples of the point being confirmed and its measurement."""

    def __init__(self, dialog: Dialog) -> None:
        self._d = dialog
        c = dialog.config
        self._gate = ConfirmGate(c.hold_s, c.min_score, c.gate_max_gap_s)
        # the states whose right-hand gestures mean other commands (clash, proposal): a gate each
        self._state_gates = {state: ConfirmGate(c.hold_s, c.min_score, c.gate_max_gap_s, commands=commands)
                             for state, commands in STATE_GESTURES.items()}
        self.countdown: ev.Countdown | None = None
        self.samples: list[np.ndarray] = []
        self._samples_since_s: float | None = None
        self.measuring: str | None = None     # point name asked of the service
        self.checking = False                 # a box check asked of the service
        self.rejections = 0                   # rounds the 3 degree check rejected for this object

    def reset_wait(self) -> None:
        """A transition: no countdown shown, the samples start afresh (the gates keep their latch)."""
        self.countdown = None
        self.samples, self._samples_since_s = [], None

    def clear(self) -> None:
        self.measuring, self.checking = None, False

    # --- hands ---------------------------------------------------------------------------------
    def on_hands_seen(self, event: ev.HandsSeen) -> None:
        # The gate sees every frame, so a hold that fired must be released in any state.
        d = self._d
        right, left = self._classify(event.right), self._classify(event.left)
        out = self._gate.update(event.stamp_s, right, left)
        for state, gate in self._state_gates.items():
            state_out = gate.update(event.stamp_s, right, left)
            if d.state == state:
                out = state_out
        if out.pending is None or out.pending not in self.commands_allowed(d.state):
            self.countdown = None
            return
        d.keep_waiting()                  # someone is doing something: no timeout
        if out.pending == "point":
            self._collect(out.since_s, event.right)
        self.countdown = ev.Countdown(out.pending, out.remaining_s, out.progress)
        d.emit(self.countdown)
        if out.fired:
            self.countdown = None
            self._command(out.fired)

    def commands_allowed(self, state: str) -> tuple[str, ...]:
        if (state in POINT_NAMES or state == "touch") and self.measuring:
            return ()
        return HAND_COMMANDS.get(state, ())

    @staticmethod
    def _classify(hand: ev.HandInput | None) -> GestureResult | None:
        return None if hand is None else classify(hand.landmarks)

    def _collect(self, since_s: float | None, right: ev.HandInput | None) -> None:
        if since_s != self._samples_since_s:
            self.samples, self._samples_since_s = [], since_s
        if right is not None and right.fingertip_m is not None:
            self.samples.append(np.asarray(right.fingertip_m))
            del self.samples[: -self._d.config.sample_count]

    def _command(self, command: str) -> None:
        d = self._d
        if command in ("accept", "reject") or (command == "cancel" and d.state in ("proposing", "proposal", "more")):
            d.touching.command(command)
        elif command == "cancel":
            self.cancel()
        elif command == "scan" and d.state == "idle":
            d.scanning.start_known_scan(())
        elif command == "scan":
            d.fire("scan")
        elif command in ("keep", "replace"):
            d.replace_known = command == "replace"
            d.fire(command)
        elif command == "point":
            name = d.state
            if len(self.samples) < d.config.min_samples:
                d.reprompt(f"I saw your fingertip in depth only {len(self.samples)} times.")
                return
            self.measuring = name
            d.emit(ev.MeasurePoint(name, np.array(self.samples)))
            self.samples = []

    def cancel(self) -> None:
        """Back one step: the point before the current one (Aux2 from validate or ready) is forgotten."""
        d = self._d
        state = d.state
        chain = list(POINT_NAMES)
        if state in POINT_NAMES and chain.index(state) > 0:
            forget: str | None = chain[chain.index(state) - 1]
        elif state in ("validate", "ready"):
            forget = "Aux2"
        else:
            forget = None
        if forget is not None and forget in d.points:
            del d.points[forget]
            d.emit(ev.ForgetPoint(forget))
        self.clear()
        d.fire("cancel")

    # --- the service's answers ------------------------------------------------------------------
    def on_point_measured(self, event: ev.PointMeasured) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if event.name != self.measuring or d.state != event.name:
            return                              # an answer to a cancelled request
        self.measuring = None
        if event.point_m is None:
            what = "The touch" if event.name == "touch" else event.name
            d.reprompt(f"{what} was not measured: {event.reason or 'no reason given'}.")
            return
        if event.name == "touch":
            d.touching.touched(np.array(event.point_m))
            return
        d.points[event.name] = np.array(event.point_m)
        d.fire("point_ok")

    def send_check(self) -> None:
        self.checking = True
        self._d.emit(ev.CheckBox({k: v.copy() for k, v in self._d.points.items()}))

    def on_box_checked(self, event: ev.BoxChecked) -> None:
        d = self._d
        if d.defer_if_paused(event):
            return
        if d.state != "validate" or not self.checking:
            return
        self.checking = False
        if event.accepted:
            self.rejections = 0
            d.fire("box_ok")
            return
        self.rejections += 1
        d.last_error = event.reason or (
            f"P1-P2 at {event.angle_p1p2_deg:.1f} deg, Aux1-Aux2 at {event.angle_aux_deg:.1f} deg")
        d.fire("box_bad", why=_give_up_said(d.label.name if d.label else None, self.rejections, event))

    def enter_give_up(self, source: str, why: str | None) -> None:
        """The check rejected ``max_rejections`` rounds: nothing is saved for this object. Alone (no other
        object on the table), the session ends here (``Aborted``, with the reason); with others, the
        table goes on without it."""
        d = self._d
        self.forget_points()
        self.rejections = 0
        d.last_error = why
        if not d.touching.table:
            d.emit(ev.Aborted(why or "the box check failed too often"))

    def forget_points(self) -> None:
        """Every point measured is forgotten (the 3 degree check failed)."""
        d = self._d
        for name in list(d.points):
            d.emit(ev.ForgetPoint(name))
        d.points.clear()


def _give_up_said(name: str | None, rounds: int, event: ev.BoxChecked) -> str:
    """Why the robot gives up on an object, in one line: the rounds, the angle measured, what it suggests."""
    apart = abs(event.angle_aux_deg - event.angle_p1p2_deg)
    measured = (f"Aux1 to Aux2 is {apart:.0f} degrees off P1 to P2" if np.isfinite(apart)
                else (event.reason or "the box could not be checked"))
    times = "once" if rounds == 1 else f"{rounds} times"
    return (f"I give up on the {name or 'object'}: the points disagreed {times} (the last time {measured}); "
            f"its front edge may be hidden from me or the points not on one edge.")
