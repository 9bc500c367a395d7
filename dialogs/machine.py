"""The labeling dialog as an explicit state machine (``transitions``).

States and transitions are declared as data (``STATES``, ``TRANSITIONS``); ``diagram.py``
draws them. Threading: ``Dialog.post`` may be called from any thread (it only enqueues);
``Dialog.process`` drains the queue and is the ONLY place that fires triggers, so it must
be called from one worker thread. Timers do not exist: time comes from event stamps and
``Tick`` events, so the machine never runs callbacks from a timer thread.

Timeout policy (every waiting state): when its timeout passes without activity the state
re-prompts (re-sending its request to the service in ``validate`` and ``save``); after
``max_reprompts`` re-prompts the next timeout aborts to ``idle``. ``rejected`` and ``done``
are timed displays that move on by themselves (to ``P0`` and ``idle``).
"""
from __future__ import annotations

import queue
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from transitions import EventData, Machine

from labelbot.dialogs import events as ev
from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.confirm import COMMAND_OF_GESTURE, ConfirmGate, shown_command
from labelbot.dialogs.events import POINT_NAMES
from labelbot.dialogs.gestures import GestureResult, classify
from labelbot.dialogs.grammar import END, START, LabelListener, LabelParse, check_fields, parse_label, tokenize


@dataclass(frozen=True)
class StateSpec:
    name: str
    prompt: str
    timeout_key: str | None     # DialogConfig field with this state's timeout (None = none)


STATES: list[StateSpec] = [
    StateSpec("idle", "Say 'start', the object's name and 'end' to teach me an object, or thumb up with your "
                      "right hand and close your left hand to scan the objects I know.", None),
    StateSpec("name", "I'm listening: say the name, then 'space' and the owner, 'space' and the "
                      "place, and 'end'.", "name_timeout_s"),
    StateSpec("clash", "I already know an object with that name. Open your right hand to keep both, or make "
                       "a fist with it to replace the old one, and close your left hand.", "clash_timeout_s"),
    StateSpec("P0", "Point at P0, the bottom corner below P1, and close your left hand.",
              "point_timeout_s"),
    StateSpec("P1", "Point at P1, the top corner where the front edge starts, and close your "
                    "left hand.", "point_timeout_s"),
    StateSpec("P2", "Point at P2, the top corner at the other end of the front edge, and close "
                    "your left hand.", "point_timeout_s"),
    StateSpec("P3", "Point at P3, the top corner behind P2, and close your left hand.",
              "point_timeout_s"),
    StateSpec("Aux1", "Point at Aux1, a point on the front edge between P1 and P2, and close "
                      "your left hand.", "point_timeout_s"),
    StateSpec("Aux2", "Point at Aux2, another point on the front edge between P1 and P2, and "
                      "close your left hand.", "point_timeout_s"),
    StateSpec("validate", "Checking the box.", "validate_timeout_s"),
    StateSpec("rejected", "The points disagree, please point again.", "rejected_s"),
    StateSpec("ready", "The box is ready. Thumb up with your right hand and close your left "
                       "hand to start scanning.", "ready_timeout_s"),
    StateSpec("scan", "Scanning: the robot moves around the object.", "scan_timeout_s"),
    StateSpec("save", "Saving a view.", "save_timeout_s"),
    StateSpec("paused", "Paused: an input stopped. Waiting for it to come back.",
              "paused_timeout_s"),
    StateSpec("done", "Done: the object is labeled.", "done_s"),
]
STATE_NAMES = [s.name for s in STATES]
SPECS = {s.name: s for s in STATES}
PAUSABLE = ("name", "clash") + POINT_NAMES + ("validate", "ready", "scan", "save")
# in "clash": the right hand's answer, confirmed by the left fist as every command
CLASH_COMMANDS = {"open_palm": "keep", "fist": "replace"}
# the hand commands each state takes (one home: the dialog's gate, and the hand model's rate per state)
HAND_COMMANDS: dict[str, tuple[str, ...]] = {
    **{p: ("point", "cancel") for p in POINT_NAMES}, "name": ("cancel",), "validate": ("cancel",),
    "clash": ("keep", "replace"), "ready": ("cancel", "scan"), "idle": ("scan",)}
TIMED_DISPLAYS = {"rejected": "retry", "done": "reset"}   # state -> trigger when its time is up


@dataclass(frozen=True)
class TransitionSpec:
    trigger: str
    source: str | tuple[str, ...]    # "*" = any state
    dest: str | None                 # None = internal (stays, re-prompts)
    why: str                         # what causes it (for the diagram and docs)
    conditions: tuple[str, ...] = ()


def _point_chain() -> list[TransitionSpec]:
    out = []
    chain = list(POINT_NAMES) + ["validate"]
    for here, nxt in zip(chain, chain[1:]):
        out.append(TransitionSpec("point_ok", here, nxt, "point measured"))
    back = {"P0": "name", **{p: q for q, p in zip(POINT_NAMES, POINT_NAMES[1:])}}
    for here, prev in back.items():
        out.append(TransitionSpec("cancel", here, prev, "cancel: forget the last point"))
    return out


TRANSITIONS: list[TransitionSpec] = [
    TransitionSpec("hear_start", "idle", "name", "'start' heard"),
    TransitionSpec("label_ok", ("idle", "name"), "P0", "label complete"),
    TransitionSpec("cancel", "name", "idle", "cancel"),
    TransitionSpec("label_clash", ("idle", "name"), "clash", "label names a known object"),
    TransitionSpec("keep", "clash", "P0", "open right hand: keep both"),
    TransitionSpec("replace", "clash", "P0", "right fist: replace the known one"),
    TransitionSpec("cancel", "clash", "idle", "cancel"),
    *_point_chain(),
    TransitionSpec("cancel", ("validate", "ready"), "Aux2", "cancel: forget Aux2"),
    TransitionSpec("box_ok", "validate", "ready", "3 deg check passed"),
    TransitionSpec("box_bad", "validate", "rejected", "3 deg check failed"),
    TransitionSpec("retry", "rejected", "P0", "points cleared"),
    TransitionSpec("scan", "ready", "scan", "start scanning"),
    TransitionSpec("resume_scan", "idle", "scan", "resume an interrupted session's scan"),
    TransitionSpec("scan_known", "idle", "scan", "thumb up + left fist, or ctl scan: scan the known objects",
                   ("knows_objects",)),
    TransitionSpec("halt", "scan", "save", "base halted"),
    TransitionSpec("saved", "save", "done", "last stop saved", ("all_stops_saved",)),
    TransitionSpec("saved", "save", "scan", "view saved or failed"),
    TransitionSpec("finish", ("scan", "save"), "done", "scan finished"),
    TransitionSpec("reset", "done", "idle", "shown"),
    TransitionSpec("pause", PAUSABLE, "paused", "input stale"),
    *[TransitionSpec("resume", "paused", s, "inputs fresh", ("is_target",)) for s in PAUSABLE],
    TransitionSpec("abort", "*", "idle", "abort or timeout"),
    TransitionSpec("reprompt", "*", None, "timeout, bad label or bad point"),
]


def _same_name(a: str, b: str) -> bool:
    """Names are the same when equal ignoring case, spacing and underscores."""
    def norm(s: str) -> str:
        return " ".join(s.replace("_", " ").lower().split())
    return norm(a) == norm(b)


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

    def entered(self, event: EventData) -> None:
        assert event.transition is not None  # transitions sets it before conditions and callbacks run
        self._dialog._entered(event.transition.source, event.transition.dest,
                              event.kwargs.get("why"))


class Dialog:
    """The labeling dialog. Feed events with ``post``; run ``process`` in one worker."""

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
        self._gate = ConfirmGate(self.config.hold_s, self.config.min_score,
                                 self.config.gate_max_gap_s)
        self._clash_gate = ConfirmGate(self.config.hold_s, self.config.min_score, self.config.gate_max_gap_s,
                                       commands=CLASH_COMMANDS)
        self._listener = LabelListener(self.config.label_timeout_s)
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
        self._countdown: ev.Countdown | None = None
        self._samples: list[np.ndarray] = []
        self._samples_since_s: float | None = None
        self._measuring: str | None = None     # point name asked of the service
        self._checking = False
        self._stale: set[str] = set()
        self._resume_to: str | None = None
        self._deferred: list[ev.Event] = []              # service answers that arrived while paused
        self._finish_after_save = False
        self._save_index = 0
        self._views_lost = 0                             # failed saves of this session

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
        return len(self._samples)

    def snapshot(self) -> dict[str, Any]:
        """A plain-data view for status displays."""
        label = None
        if self.label is not None:
            label = {"name": self.label.name, "owner": self.label.owner, "place": self.label.place}
        cd = self._countdown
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
        }

    # ------------------------------------------------------------ machine plumbing
    def _fire(self, trigger: str, why: str | None = None, **kwargs: str | None) -> bool:
        if trigger not in self._machine.get_triggers(self.state):
            return False
        return bool(self._flow.trigger(trigger, why=why, **kwargs))

    def _emit(self, action: ev.Action) -> None:
        self._actions.append(action)

    def _prompt(self, extra: str | None = None) -> None:
        text = SPECS[self.state].prompt
        self._emit(ev.Prompt(self.state, f"{extra} {text}" if extra else text))

    def _reprompt(self, reason: str | None) -> None:
        if reason:
            self.last_error = reason
        self._fire("reprompt", why=reason)

    def _entered(self, source: str, dest: str | None, why: str | None) -> None:
        """After every transition: reset the wait and show the prompt."""
        self._since_s = self._now_s
        self._countdown = None                  # the gate keeps its latch: release to re-arm
        self._samples, self._samples_since_s = [], None
        if dest is None:                        # internal: a re-prompt
            self._measuring = None
            self._prompt(why)
            return
        self._reprompts = 0
        hook = getattr(self, f"_enter_{dest}", None)
        if hook is not None:
            hook(source, why)
        if self.state == dest:                  # a hook did not move on
            extra = {"idle": f"Stopped: {why}.", "paused": f"({why})"}.get(dest) if why else None
            lost = self._views_lost
            if dest == "done" and self.known_scan is not None and lost == 0:
                self._emit(ev.Prompt(dest, "Done: the known objects are labeled."))
                return
            if dest == "done" and lost > 0:   # a session that lost views says so
                self._emit(ev.Prompt(dest, f"Done, but {lost} of {lost + len(self.views)} views were lost "
                                           f"({self.last_error or 'not saved'})."))
                return
            self._prompt(extra)

    # ----------------------------------------------------------------- entry hooks
    def _enter_idle(self, source: str, why: str | None) -> None:
        if source in ("scan", "save") or (source == "paused" and self._resume_to in ("scan", "save")):
            self._emit(ev.StopBase())
        if why and source != "done":
            self._emit(ev.Aborted(why))
        self._clear_session()

    def _enter_name(self, source: str, why: str | None) -> None:
        if source == "P0":
            self.label = None
            self.replace_known = False

    def _enter_validate(self, source: str, why: str | None) -> None:
        if source != "paused":
            self._send_check()

    def _enter_rejected(self, source: str, why: str | None) -> None:
        for name in list(self.points):
            self._emit(ev.ForgetPoint(name))
        self.points.clear()

    def _enter_scan(self, source: str, why: str | None) -> None:
        if source == "idle" and self.known_scan is not None:
            self._emit(ev.BeginKnownScan(self.known_scan))
        elif source in ("ready", "paused", "idle"):
            self._emit(ev.BeginScan())

    def _enter_save(self, source: str, why: str | None) -> None:
        if source == "paused":
            self._emit(ev.BeginScan())   # carry on: the service re-sends the goal or capture it stopped

    def _enter_paused(self, source: str, why: str | None) -> None:
        self._resume_to = source
        if source in ("scan", "save"):
            self._emit(ev.StopBase())

    def _enter_done(self, source: str, why: str | None) -> None:
        self._emit(ev.StopBase())
        self._emit(ev.SessionFinished(tuple(self.views)))

    def _send_check(self) -> None:
        self._checking = True
        self._emit(ev.CheckBox({k: v.copy() for k, v in self.points.items()}))

    def _clear_session(self) -> None:
        self.points.clear()
        self.label = None
        self.views.clear()
        self._listener.reset()
        self._measuring, self._checking = None, False
        self._finish_after_save = False
        self._views_lost = 0
        self._deferred.clear()
        self.replace_known = False
        self.known_scan = None

    # -------------------------------------------------------------- event handling
    def _handle(self, event: ev.Event) -> None:
        self._now_s = max(self._now_s, float(event.stamp_s))
        handler = getattr(self, f"_on_{type(event).__name__}")
        handler(event)
        self._after_event()

    def _after_event(self) -> None:
        if self._stale and self.state in PAUSABLE:
            self._fire("pause", why=f"{', '.join(sorted(self._stale))} stale")
        self._check_timeout()

    def _check_timeout(self) -> None:
        key = SPECS[self.state].timeout_key
        if key is None or self._now_s - self._since_s < getattr(self.config, key):
            return
        if self.state in TIMED_DISPLAYS:
            self._fire(TIMED_DISPLAYS[self.state])
        elif self._reprompts < self.config.max_reprompts:
            self._reprompts += 1                # only real transitions reset the count
            self._reprompt("Still waiting.")
            if self.state == "validate":
                self._send_check()
            elif self.state == "save":
                self._emit(ev.SaveView(self._save_index))
        else:
            self._fire("abort", why=f"timeout in {self.state}")

    # Inputs ----------------------------------------------------------------------
    def _on_Tick(self, event: ev.Tick) -> None:
        result = self._listener.tick(event.stamp_s)
        if result is not None:
            self._label_result(result)

    def _on_HandsSeen(self, event: ev.HandsSeen) -> None:
        # The gate sees every frame, so a hold that fired must be released in any state.
        right = self._classify(event.right)
        left = self._classify(event.left)
        out = self._gate.update(event.stamp_s, right, left)
        clash_out = self._clash_gate.update(event.stamp_s, right, left)
        if self.state == "clash":
            out = clash_out
        allowed = self._commands_allowed(self.state)
        if out.pending is None or out.pending not in allowed:
            self._countdown = None
            return
        self._since_s = self._now_s           # someone is doing something: no timeout
        if out.pending == "point":
            self._collect(out.since_s, event.right)
        self._countdown = ev.Countdown(out.pending, out.remaining_s, out.progress)
        self._emit(self._countdown)
        if out.fired:
            self._countdown = None
            self._command(out.fired)

    def _commands_allowed(self, state: str) -> tuple[str, ...]:
        if state in POINT_NAMES and self._measuring:
            return ()
        return HAND_COMMANDS.get(state, ())

    @staticmethod
    def _classify(hand: ev.HandInput | None) -> GestureResult | None:
        return None if hand is None else classify(hand.landmarks)

    def _collect(self, since_s: float | None, right: ev.HandInput | None) -> None:
        if since_s != self._samples_since_s:
            self._samples, self._samples_since_s = [], since_s
        if right is not None and right.fingertip_m is not None:
            self._samples.append(np.asarray(right.fingertip_m))
            del self._samples[: -self.config.sample_count]

    def _command(self, command: str) -> None:
        if command == "cancel":
            self._cancel()
        elif command == "scan" and self.state == "idle":
            self._start_known_scan(())
        elif command == "scan":
            self._fire("scan")
        elif command in ("keep", "replace"):
            self.replace_known = command == "replace"
            self._fire(command)
        elif command == "point":
            name = self.state
            if len(self._samples) < self.config.min_samples:
                self._reprompt(f"I saw your fingertip in depth only {len(self._samples)} times.")
                return
            self._measuring = name
            self._emit(ev.MeasurePoint(name, np.array(self._samples)))
            self._samples = []

    def _cancel(self) -> None:
        state = self.state
        chain = list(POINT_NAMES)
        if state in POINT_NAMES and chain.index(state) > 0:
            forget = chain[chain.index(state) - 1]
        elif state in ("validate", "ready"):
            forget = "Aux2"
        else:
            forget = None
        if forget is not None and forget in self.points:
            del self.points[forget]
            self._emit(ev.ForgetPoint(forget))
        self._measuring, self._checking = None, False
        self._fire("cancel")

    def _on_Heard(self, event: ev.Heard) -> None:
        if self.state not in ("idle", "name"):
            return
        result = self._listener.feed(event.stamp_s, event.text, event.is_final)
        if self.state == "idle" and (self._listener.active or (result and result.status == "label")):
            self._fire("hear_start")
        if self.state == "name" and self._listener.active:
            self._since_s = self._now_s
        if result is not None and self.state == "name":
            self._label_result(result)

    def _label_result(self, result: LabelParse) -> None:
        if self.state != "name":
            return
        if result.status == "label":
            self._set_label(result)
        elif result.status == "rejected":
            self._reprompt(f"I could not use that label: {result.reason}.")
        else:
            self._reprompt(f"I did not hear 'end' ({result.reason}).")

    def _set_label(self, result: LabelParse) -> None:
        self.label = result
        assert result.name is not None, "a complete label has a name"
        self._emit(ev.LabelSet(result.name, result.owner, result.place))
        self.replace_known = False
        if any(_same_name(result.name, known) for known in self.known_names):
            self._fire("label_clash")
        else:
            self._fire("label_ok")

    def _on_RemoteLabel(self, event: ev.RemoteLabel) -> None:
        try:
            words = tokenize(event.text)
        except ValueError as exc:
            words, result = [], LabelParse("rejected", reason=str(exc))
        else:
            if START in words or END in words:
                result = parse_label(event.text)
            else:
                result = check_fields(LabelParse("label" if words else "rejected", " ".join(words) or None,
                                                 reason=None if words else "the name is empty"))
        if result.status != "label":
            self.last_error = f"remote label not used: {result.reason}"
            if self.state == "name":
                self._reprompt(self.last_error)
            return
        self._listener.reset()
        if self.state in ("idle", "name"):
            self._set_label(result)
        elif self.state not in ("scan", "save", "done"):
            self.label = result                 # a correction while pointing
            assert result.name is not None, "a complete label has a name"
            self._emit(ev.LabelSet(result.name, result.owner, result.place))

    # Service answers ---------------------------------------------------------------
    def _defer_if_paused(self, event: ev.Event) -> bool:
        if self.state == "paused":
            self._deferred.append(event)
            return True
        return False

    def _on_PointMeasured(self, event: ev.PointMeasured) -> None:
        if self._defer_if_paused(event):
            return
        if event.name != self._measuring or self.state != event.name:
            return                              # an answer to a cancelled request
        self._measuring = None
        if event.point_m is None:
            self._reprompt(f"{event.name} was not measured: {event.reason or 'no reason given'}.")
            return
        self.points[event.name] = np.array(event.point_m)
        self._fire("point_ok")

    def _on_BoxChecked(self, event: ev.BoxChecked) -> None:
        if self._defer_if_paused(event):
            return
        if self.state != "validate" or not self._checking:
            return
        self._checking = False
        if event.accepted:
            self._fire("box_ok")
        else:
            self.last_error = event.reason or (
                f"P1-P2 at {event.angle_p1p2_deg:.1f} deg, Aux1-Aux2 at {event.angle_aux_deg:.1f} deg")
            self._fire("box_bad")

    def _on_Halted(self, event: ev.Halted) -> None:
        if self._defer_if_paused(event):
            return
        if self.state == "scan":
            self._save_index = int(event.stop_index)
            self._fire("halt")
            self._emit(ev.SaveView(self._save_index))

    def _on_ViewSaved(self, event: ev.ViewSaved) -> None:
        if self._defer_if_paused(event):
            return
        if self.state == "save":
            self.views.append(event.view_id)
            self._after_save()

    def _on_SaveFailed(self, event: ev.SaveFailed) -> None:
        if self._defer_if_paused(event):
            return
        if self.state == "save":
            self.last_error = f"view not saved: {event.reason}"
            self._views_lost += 1
            self._after_save()

    def _after_save(self) -> None:
        if self._finish_after_save:
            self._fire("finish")
        else:
            self._fire("saved")

    def _on_ScanFinished(self, event: ev.ScanFinished) -> None:
        if self._defer_if_paused(event):
            return
        if self.state == "scan":
            self._fire("finish")
        elif self.state == "save":
            self._finish_after_save = True

    # Health and remote ---------------------------------------------------------------
    def _on_InputStale(self, event: ev.InputStale) -> None:
        self._stale.add(event.source)

    def _on_InputFresh(self, event: ev.InputFresh) -> None:
        self._stale.discard(event.source)
        if not self._stale and self.state == "paused":
            target = self._resume_to
            self._fire("resume", target=target)
            deferred, self._deferred = self._deferred, []
            for answer in deferred:
                self._handle(answer)

    def _on_RemoteAbort(self, event: ev.RemoteAbort) -> None:
        self._fire("abort", why=event.reason or "remote abort")

    def _on_RemoteCancel(self, event: ev.RemoteCancel) -> None:
        if "cancel" in self._machine.get_triggers(self.state):
            self._cancel()

    def _on_RemoteScan(self, event: ev.RemoteScan) -> None:
        if self.state == "idle":
            self._start_known_scan(tuple(event.objects))
        elif event.objects:
            self.last_error = (f"a scan of known objects ({', '.join(event.objects)}) starts from idle, "
                               f"not in state {self.state}")
        else:
            self._fire("scan")

    def _start_known_scan(self, ids: tuple[str, ...]) -> None:
        """Idle: scan the known objects ``ids`` (all for none) with no object taught; an empty object
        map or an unknown id is said (a re-prompt), not scanned."""
        if not self.known_ids:
            self._reprompt("I know no objects yet: teach me one first.")
            return
        unknown = [i for i in ids if i not in self.known_ids]
        if unknown:
            self._reprompt(f"I know no object {', '.join(unknown)} (I know {', '.join(self.known_ids)}).")
            return
        self.known_scan = tuple(dict.fromkeys(ids))
        if not self._fire("scan_known"):
            self.known_scan = None

    def _on_RemoteResume(self, event: ev.RemoteResume) -> None:
        self._fire("resume_scan")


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
    gestures = CLASH_COMMANDS if state == "clash" else COMMAND_OF_GESTURE
    return shown_command(classify(right), classify(left), gestures, min_score) in commands
