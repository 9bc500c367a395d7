"""The labeling dialog as an explicit state machine (``transitions``).

States and transitions are declared as data (``flow.py``); ``diagram.py`` draws them. The dialog's
work is split in parts, each with one job: ``pointing.py`` (gestures, commands, the points and the box
check), ``labeling.py`` (the spoken label) and ``scanning.py`` (halts, views, the end of a scan). Two
explicit tables, checked when a :class:`Dialog` is built, go from an event type to its handler
(``Dialog.handlers``) and from a state to the hook run on entering it (``Dialog.entry_hooks``), so a
reader (or a tool) can follow a transition to its code.

Threading: ``Dialog.post`` may be called from any thread (it only enqueues); ``Dialog.process``
drains the queue and is the ONLY place that fires triggers, so it must be called from one worker
thread. Timers do not exist: time comes from event stamps and ``Tick`` events, so the machine never
runs callbacks from a timer thread.

Timeout policy (every waiting state): when its timeout passes without activity the state
re-prompts (re-sending its request to the service in ``validate`` and ``save``); after
``max_reprompts`` re-prompts the next timeout aborts to ``idle``. ``rejected``, ``give_up`` and
``done`` are timed displays that move on by themselves (to ``P0``; to ``more`` or ``idle``; to ``idle``).
"""
from __future__ import annotations

import queue
from collections.abc import Callable
from typing import Any

import numpy as np
from transitions import EventData, Machine

from labelbot.dialogs import events as ev
from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.confirm import COMMAND_OF_GESTURE, shown_command
from labelbot.dialogs.flow import (
    HAND_COMMANDS,
    PAUSABLE,
    SAYS_WHY,
    SPECS,
    STATE_GESTURES,
    STATE_NAMES,
    TIMED_DISPLAYS,
    TRANSITIONS,
)
from labelbot.dialogs.gestures import classify
from labelbot.dialogs.grammar import LabelParse
from labelbot.dialogs.labeling import Labeling
from labelbot.dialogs.pointing import Pointing
from labelbot.dialogs.scanning import Scanning
from labelbot.dialogs.touching import Touching

EntryHook = Callable[[str, "str | None"], None]      # (the state left, why) on entering a state


class DialogTableError(TypeError):
    """The dialog's handler or entry-hook table does not match its events or states."""


class _Flow:
    """The transitions model: holds the state and the condition callbacks.

    ``transitions`` adds ``state`` and ``trigger`` to the model when the Machine is built; they are
    declared here so that the type checker knows them.
    """

    state: str
    trigger: Callable[..., bool]

    def __init__(self, dialog: "Dialog") -> None:
        self._dialog = dialog

    def is_target(self, event: EventData) -> bool:
        assert event.transition is not None  # transitions sets it before conditions and callbacks run
        return event.transition.dest == event.kwargs.get("target")

    def all_stops_saved(self, event: EventData) -> bool:
        # a scan of known objects has the service's plan: only its ScanFinished ends it
        wanted = self._dialog.config.stops      # None: the service did not say (it always does)
        return self._dialog.known_scan is None and wanted is not None and len(self._dialog.views) >= wanted

    def knows_objects(self, event: EventData) -> bool:
        return bool(self._dialog.known_ids)

    def teach_touch(self, event: EventData) -> bool:
        return self._dialog.config.teach == "touch"

    def teach_corners(self, event: EventData) -> bool:
        return self._dialog.config.teach == "corners"

    def has_table(self, event: EventData) -> bool:
        return bool(self._dialog.touching.table)

    def first_refusal(self, event: EventData) -> bool:
        return self._dialog.touching.refusals == 1

    def rounds_left(self, event: EventData) -> bool:
        return self._dialog.pointing.rejections < self._dialog.config.max_rejections

    def no_rounds_left(self, event: EventData) -> bool:
        return not self.rounds_left(event)

    def entered(self, event: EventData) -> None:
        assert event.transition is not None  # transitions sets it before conditions and callbacks run
        self._dialog._entered(event.transition.source, event.transition.dest,
                              event.kwargs.get("why"))


class Dialog:
    """The labeling dialog. Feed events with ``post``; run ``process`` in one worker.

    What its parts share: the state, the config, the label, the measured points, the views saved, the
    known objects (the service keeps them current) and ``fire`` / ``emit`` / ``reprompt``.
    """

    def __init__(self, config: DialogConfig | None = None) -> None:
        self.config = (config or DialogConfig()).validate()
        self._queue: queue.Queue[ev.Event] = queue.Queue()
        self._flow = _Flow(self)
        self._machine = Machine(
            model=self._flow, states=STATE_NAMES, initial="idle", queued=True,
            auto_transitions=False, send_event=True, after_state_change="entered",
            transitions=[{"trigger": t.trigger, "source": list(t.source) if isinstance(
                t.source, tuple) else t.source, "dest": t.dest,
                          "conditions": list(t.conditions)} for t in TRANSITIONS])
        # the names of the objects the robot knows (the service keeps it current): a label naming one
        # asks whether to keep both or replace; ``replace_known`` is the answer for the current label
        self.known_names: list[str] = []
        self.known_ids: list[str] = []           # their ids (a scan of known objects names them)
        # the scan of known objects under way (the ids chosen, () = all), None in a teaching session
        self.known_scan: tuple[str, ...] | None = None
        self.replace_known = False
        self.points: dict[str, np.ndarray] = {}
        self.label: LabelParse | None = None
        self.views: list[str] = []
        self.last_error: str | None = None
        self._actions: list[ev.Action] = []
        self._now_s = 0.0
        self._since_s = 0.0            # start of the current wait (entry, re-prompt, activity)
        self._reprompts = 0
        self._stale: set[str] = set()
        self._resume_to: str | None = None
        self._deferred: list[ev.Event] = []              # service answers that arrived while paused
        self.pointing, self.labeling, self.scanning = Pointing(self), Labeling(self), Scanning(self)
        self.touching = Touching(self)
        self.handlers: dict[type, Callable[[Any], None]] = {
            ev.Tick: self.labeling.on_tick, ev.Heard: self.labeling.on_heard,
            ev.RemoteLabel: self.labeling.on_remote_label,
            ev.HandsSeen: self.pointing.on_hands_seen, ev.PointMeasured: self.pointing.on_point_measured,
            ev.BoxChecked: self.pointing.on_box_checked,
            ev.Halted: self.scanning.on_halted, ev.ViewSaved: self.scanning.on_view_saved,
            ev.SaveFailed: self.scanning.on_save_failed, ev.ScanFinished: self.scanning.on_scan_finished,
            ev.RemoteScan: self.scanning.on_remote_scan, ev.RemoteResume: self.scanning.on_remote_resume,
            ev.InputStale: self._on_input_stale, ev.InputFresh: self._on_input_fresh,
            ev.RemoteAbort: self._on_remote_abort, ev.RemoteCancel: self._on_remote_cancel,
            ev.ProposalMade: self.touching.on_proposal_made,
        }
        self.entry_hooks: dict[str, EntryHook] = {
            "idle": self._enter_idle, "name": self._enter_name, "validate": self._enter_validate,
            "rejected": self._enter_rejected, "give_up": self.pointing.enter_give_up, "scan": self._enter_scan,
            "save": self._enter_save,
            "paused": self._enter_paused, "done": self._enter_done,
            "proposing": self.touching.enter_proposing, "more": self.touching.enter_more,
        }
        _check_tables(self.handlers, self.entry_hooks)

    # ------------------------------------------------------------------ public API
    @property
    def state(self) -> str:
        return self._flow.state

    def post(self, event: ev.Event) -> None:
        """Enqueue one input event (thread-safe)."""
        if not isinstance(event, ev.EVENT_TYPES):
            raise TypeError(f"not a dialog event: {type(event).__name__}")
        self._queue.put(event)

    def process(self) -> list[ev.Action]:
        """Handle every queued event in this thread; returns the actions, in order."""
        while True:
            try:
                event = self._queue.get_nowait()
            except queue.Empty:
                break
            self._handle(event)
        out, self._actions = self._actions, []
        return out

    @property
    def samples_collected(self) -> int:
        """Fingertip 3D samples gathered for the point being confirmed (0 when not pointing)."""
        return len(self.pointing.samples)

    def snapshot(self) -> dict[str, Any]:
        """A plain-data view for status displays."""
        label = None
        if self.label is not None:
            label = {"name": self.label.name, "owner": self.label.owner, "place": self.label.place}
        cd = self.pointing.countdown
        return {
            "state": self.state,
            "label": label,
            "points": {k: v.tolist() for k, v in self.points.items()},
            "countdown": None if cd is None else {"command": cd.command,
                                                  "remaining_s": cd.remaining_s,
                                                  "progress": cd.progress},
            "last_error": self.last_error,
            "views": list(self.views),
            "stale": sorted(self._stale),
            "paused_from": self._resume_to if self.state == "paused" else None,
            "teach": self.config.teach,
            "table": self.touching.names,
            "proposal": None if self.touching.proposal is None else {
                "dimensions_m": self.touching.proposal.dimensions_m,
                "confidence": self.touching.proposal.confidence},
        }

    # ------------------------------------------------------------ what the parts share
    def fire(self, trigger: str, why: str | None = None, **kwargs: str | None) -> bool:
        """Fires ``trigger`` if the state takes it; True if a transition happened."""
        if trigger not in self._machine.get_triggers(self.state):
            return False
        return bool(self._flow.trigger(trigger, why=why, **kwargs))

    def emit(self, action: ev.Action) -> None:
        self._actions.append(action)

    def reprompt(self, reason: str | None) -> None:
        if reason:
            self.last_error = reason
        self.fire("reprompt", why=reason)

    def keep_waiting(self) -> None:
        """Someone is doing something: the state's timeout starts again."""
        self._since_s = self._now_s

    def defer_if_paused(self, event: ev.Event) -> bool:
        """A service answer that arrives while paused is handled after the resume."""
        if self.state == "paused":
            self._deferred.append(event)
            return True
        return False

    # ------------------------------------------------------------ machine plumbing
    def _prompt(self, extra: str | None = None) -> None:
        text = SPECS[self.state].prompt
        if "{name}" in text:
            text = text.replace("{name}", (self.label.name if self.label is not None else None) or "object")
        self.emit(ev.Prompt(self.state, f"{extra} {text}" if extra else text))

    def _entered(self, source: str, dest: str | None, why: str | None) -> None:
        """After every transition: reset the wait and show the prompt."""
        self._since_s = self._now_s
        self.pointing.reset_wait()              # the gate keeps its latch: release to re-arm
        if dest is None:                        # internal: a re-prompt
            self.pointing.measuring = None
            self._prompt(why)
            return
        self._reprompts = 0
        hook = self.entry_hooks.get(dest)
        if hook is not None:
            hook(source, why)
        if self.state == dest:                  # a hook did not move on
            self._prompt_on_entry(dest, why)

    def _prompt_on_entry(self, dest: str, why: str | None) -> None:
        extra = {"idle": f"Stopped: {why}.", "paused": f"({why})", **{s: why for s in SAYS_WHY}}.get(dest) \
            if why else None
        done = self.scanning.done_prompt() if dest == "done" else None
        if done is not None:      # lost views, known objects, a scan that ended short
            self.emit(ev.Prompt(dest, done))
            return
        self._prompt(extra)

    # ----------------------------------------------------------------- entry hooks
    def _enter_idle(self, source: str, why: str | None) -> None:
        if source in ("scan", "save") or (source == "paused" and self._resume_to in ("scan", "save")):
            self.emit(ev.StopBase())
        if why and source != "done":
            self.emit(ev.Aborted(why))
        self._clear_session()

    def _enter_name(self, source: str, why: str | None) -> None:
        self.pointing.rejections = 0            # a label follows: the next object's rounds start afresh
        if source in ("P0", "touch"):
            self.label = None
            self.replace_known = False
        self.touching.enter_name(source, why)

    def _enter_validate(self, source: str, why: str | None) -> None:
        if source != "paused":
            self.pointing.send_check()

    def _enter_rejected(self, source: str, why: str | None) -> None:
        self.pointing.forget_points()

    def _enter_scan(self, source: str, why: str | None) -> None:
        if source == "idle" and self.known_scan is not None:
            self.emit(ev.BeginKnownScan(self.known_scan))
        elif source in ("ready", "more", "paused", "idle"):
            self.emit(ev.BeginScan())

    def _enter_save(self, source: str, why: str | None) -> None:
        if source == "paused":
            self.emit(ev.BeginScan())   # carry on: the service re-sends the goal or capture it stopped

    def _enter_paused(self, source: str, why: str | None) -> None:
        self._resume_to = source
        if source in ("scan", "save"):
            self.emit(ev.StopBase())

    def _enter_done(self, source: str, why: str | None) -> None:
        self.emit(ev.StopBase())
        self.emit(ev.SessionFinished(tuple(self.views)))

    def _clear_session(self) -> None:
        self.points.clear()
        self.label = None
        self.views.clear()
        self.labeling.reset()
        self.pointing.clear()
        self.pointing.rejections = 0
        self.scanning.clear()
        self.touching.clear()
        self._deferred.clear()
        self.replace_known = False
        self.known_scan = None

    # -------------------------------------------------------------- event handling
    def _handle(self, event: ev.Event) -> None:
        self._now_s = max(self._now_s, float(event.stamp_s))
        self.handlers[type(event)](event)
        self._after_event()

    def _after_event(self) -> None:
        if self._stale and self.state in PAUSABLE:
            self.fire("pause", why=f"{', '.join(sorted(self._stale))} stale")
        self._check_timeout()

    def _check_timeout(self) -> None:
        key = SPECS[self.state].timeout_key
        if key is None or self._now_s - self._since_s < getattr(self.config, key):
            return
        if self.state in TIMED_DISPLAYS:
            self.fire(TIMED_DISPLAYS[self.state])
        elif self._reprompts < self.config.max_reprompts:
            self._reprompts += 1                # only real transitions reset the count
            self.reprompt("Still waiting.")
            if self.state == "validate":
                self.pointing.send_check()
            elif self.state == "proposing":
                self.touching.send_proposal()
            elif self.state == "save":
                self.emit(ev.SaveView(self.scanning.save_index))
        else:
            self.fire("abort", why=f"timeout in {self.state}")

    # Health and remote ---------------------------------------------------------------
    def _on_input_stale(self, event: ev.InputStale) -> None:
        self._stale.add(event.source)

    def _on_input_fresh(self, event: ev.InputFresh) -> None:
        self._stale.discard(event.source)
        if not self._stale and self.state == "paused":
            target = self._resume_to
            self.fire("resume", target=target)
            deferred, self._deferred = self._deferred, []
            for answer in deferred:
                self._handle(answer)

    def _on_remote_abort(self, event: ev.RemoteAbort) -> None:
        self.fire("abort", why=event.reason or "remote abort")

    def _on_remote_cancel(self, event: ev.RemoteCancel) -> None:
        if self.state in ("proposing", "proposal", "more"):
            self.touching.command("cancel")
        elif "cancel" in self._machine.get_triggers(self.state):
            self.pointing.cancel()


def _check_tables(handlers: dict[type, Callable[[Any], None]], hooks: dict[str, EntryHook]) -> None:
    """Every event has a handler, and every entry hook names a state (else :class:`DialogTableError`)."""
    missing = [t.__name__ for t in ev.EVENT_TYPES if t not in handlers]
    extra = [t.__name__ for t in handlers if t not in ev.EVENT_TYPES]
    unknown = [s for s in hooks if s not in STATE_NAMES]
    if missing or extra or unknown:
        raise DialogTableError(f"the dialog's tables do not match: no handler for {missing}, handlers of no event "
                               f"{extra}, entry hooks of no state {unknown}")


def shows_command(state: str | None, right: np.ndarray | None, left: np.ndarray | None,
                  min_score: float = DialogConfig.min_score) -> bool:
    """Do one frame's hands (the person's right and left, 21 landmarks each, None = not seen) show a
    hand command that ``state`` takes: its right-hand gesture with the left fist, not yet held?

    The hand model's rate uses it to wake to every frame when a command begins (drivers/hands_rate.py);
    the dialog's gate then counts the hold.
    """
    commands = HAND_COMMANDS.get(state or "", ())
    if not commands or right is None or left is None:
        return False
    gestures = STATE_GESTURES.get(state or "", COMMAND_OF_GESTURE)
    return shown_command(classify(right), classify(left), gestures, min_score) in commands
