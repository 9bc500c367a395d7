"""The labeling service: drivers in, dialog in the middle, geometry and the dataset out.

:class:`LabelingService` composes the parts, each in its own module:

- ``inbox``: the typed messages for the worker, the inbox, the buffer of recent frames;
- ``freshness``: which inputs went stale (``InputStale`` / ``InputFresh``);
- ``placement``: the label, the measured points, the box fit and its world anchor;
- ``scan``: the scan stops, the goal in flight, the capture at a halt, events held for a write;
- ``writer``: the writer thread (refinement, labels, the session on disk, previews);
- ``status``: the status dict and the drivers' state;
- ``pacer``: what the service tells a lockstep simulation (nothing, on the robot).

Threading: every driver calls its sink from its own thread; sinks only put the message in the
inbox. One worker thread (``_work``) takes messages, turns them into dialog events, runs
``Dialog.process()`` and carries out the actions it returns through a dispatch table (an action
without a handler is an error, found at construction). So the state machine, and every part but
the writer, is only ever driven from that one thread; the writer thread gets typed jobs and
answers through the inbox.

Time: the service's notion of "now" is ``clock()`` (``time.time_ns`` on the robot, the simulation clock
in ``labelbot demo``), and dialog events carry the stamps of the data they come from.
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from labelbot.dialogs import events as ev
from labelbot.dialogs.machine import Dialog
from labelbot.drivers.interfaces import Base, Camera, Driver, HandTracker, Slam, Speech
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.floor_map import FloorMap
from labelbot.service.core.freshness import FreshnessWatch
from labelbot.service.core.hand_inputs import hands_seen
from labelbot.service.core.inbox import FrameBuffer, Inbox, InboxItem, InboxKind
from labelbot.service.core.inputs import ServiceInputs
from labelbot.service.core.known_objects import KnownObjects
from labelbot.service.core.label_verdicts import LabelVerdicts
from labelbot.service.core.pacer import NoPacer, Pacer
from labelbot.service.core.placement import Placement
from labelbot.service.core.recovery import repair_interrupted
from labelbot.service.core.scan import ScanSchedule
from labelbot.service.core.scan_starts import ScanStarts
from labelbot.service.core.settings import NS, TICK_S, ServiceSettings
from labelbot.service.core.status import AliveFn, StatusBoard, status_dict
from labelbot.service.core.touch_teaching import TouchTeaching
from labelbot.service.core.writer_thread import WriterThread
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.types import BaseState, HandsObservation, RGBDFrame, Utterance

if TYPE_CHECKING:
    from labelbot.drivers.hands_rate import HandsRate

__all__ = ["ACTION_TYPES", "LabelingService", "ServiceSettings", "UnhandledAction"]

log = logging.getLogger("labelbot.service")

ACTION_TYPES: tuple[type[ev.Action], ...] = ev.Action.__args__  # every action the dialog can ask for
_SOURCE_OF: dict[InboxKind, str] = {"frame": "camera", "hands": "hands", "speech": "speech", "slam": "slam",
                                    "base": "base"}   # inbox kinds that come from a driver


class UnhandledAction(TypeError):
    """The dialog asked for something the service has no handler for."""


class LabelingService:
    """Runs one labeling dialog after another until stopped.

    Lifecycle: ``start()`` starts the drivers and the worker; ``stop()`` stops them (a view being
    written completes first); ``wait()`` blocks until ``shutdown`` was requested remotely or ``stop()``.
    """

    def __init__(self, settings: ServiceSettings, *, camera: Camera, speech: Speech, slam: Slam,
                 base: Base | None = None, hands: Driver[HandsObservation] | None = None,
                 tracker: HandTracker | None = None, publish: Callable[[str, Any], None] | None = None,
                 clock: Callable[[], int] = time.time_ns, on_view_saved: Callable[[str, dict], None] | None = None,
                 pacer: Pacer | None = None, alive_drivers: AliveFn | None = None,
                 hands_rate: HandsRate | None = None) -> None:
        self.settings = settings
        self.inputs = ServiceInputs(camera=camera, speech=speech, slam=slam, base=base, hands=hands, tracker=tracker,
                                    hands_rate=hands_rate, alive=alive_drivers)
        self._publish = publish or (lambda role, body: None)
        self._clock = clock
        self._pacer: Pacer = pacer or NoPacer()
        self.dialog = Dialog(dataclasses.replace(settings.dialog, stops=settings.views_per_session))
        self.frames = FrameBuffer()
        self.slam = SlamTracker(stale_after_s=settings.slam.stale_after_s)
        self._inbox = Inbox(maxsize=2000, clock=clock)
        self._stopping = threading.Event()
        self._shutdown = threading.Event()
        self._worker: threading.Thread | None = None
        self._board = StatusBoard()
        self._freshness = FreshnessWatch(settings.slam.stale_after_s, self.slam, settings.sync.max_ahead_s,
                                         settings.sync.max_behind_s)
        self._placement = Placement(settings, self.frames, self.slam, self.now_s,
                                    imu_up=getattr(camera, "up_camera", None))
        self._writer = WriterThread(settings, self._inbox, self._publish)
        self.completion = self._writer.completion     # the dataset following the object map (or None)
        self._scan = ScanSchedule(settings, base=base, camera=camera, frames=self.frames, slam=self.slam,
                                  writer=self._writer, board=self._board, post=self.dialog.post, clock=clock,
                                  pacer=self._pacer, on_view_saved=on_view_saved)
        self.known = KnownObjects(settings.dataset_root, settings.robot, settings.dataset.map)
        self._tell_dialog_known()
        self.touch = TouchTeaching(settings, self.frames, self.slam, lambda p: self._inbox.put("proposed", p),
                                   self._pacer, self.now_s, lambda: self._placement.object, self._placement.named,
                                   self._placement.up_camera)
        self.floor = FloorMap(settings.map, settings.T_camerabase_camera, self.slam, settings.sync.max_skew_s, clock,
                              lambda grid: self._publish("floor_grid", grid))
        self._starts = ScanStarts(settings, scan=self._scan, placement=self._placement, known=self.known,
                                  dialog=self.dialog, slam=self.slam, base=base, post_remote=self.post_remote,
                                  now_s=self.now_s, known_changed=self._tell_dialog_known, floor=self.floor,
                                  intrinsics=lambda: (self.frames.latest() or camera).intrinsics,
                                  publish_plan=lambda body: self._publish("scan_plan", body), table=self.touch.table)
        self._verdicts = LabelVerdicts(self.dialog, self.post_remote, self._run_dialog, self.now_s)
        self._last_tick_ns = 0
        self._last_state_pub_ns = 0
        # the dispatch tables: each handler takes the message or action of its key's type (a dict
        # cannot say that per key, hence the erased argument type)
        self._inputs: dict[InboxKind, Callable[[Any], None]] = {
            "frame": self._on_frame, "hands": self._on_hands, "speech": self._on_speech,
            "slam": self.slam.push, "base": self._on_base, "remote": self.dialog.post,
            "written": self._scan.on_written, "proposed": lambda p: self.dialog.post(self.touch.on_result(p)),
            "map": self.floor.published}
        self._actions: dict[type[ev.Action], Callable[[Any], None]] = {
            ev.Prompt: self._do_prompt,
            ev.Countdown: self._do_countdown,
            ev.LabelSet: self._do_label_set,
            ev.MeasurePoint: self._do_measure_point,
            ev.ForgetPoint: self._placement.forget,
            ev.CheckBox: lambda a: self.dialog.post(self._placement.check_box(a)),
            ev.BeginScan: self._starts.begin_scan,
            ev.BeginKnownScan: self._starts.begin_known_scan,
            ev.SaveView: self._scan.save_view,
            ev.StopBase: lambda a: self._scan.stop_base(),
            ev.SessionFinished: lambda a: self._finish_session(),
            ev.Aborted: self._do_aborted,
            ev.ProposeBox: self.touch.request, ev.AcceptObject: self.touch.accept,
            ev.RejectProposal: self.touch.reject, ev.UndoObject: self.touch.undo,
            ev.NextObject: self._next_object,
        }
        missing = [t.__name__ for t in ACTION_TYPES if t not in self._actions]
        if missing:
            raise UnhandledAction(f"the service has no handler for the dialog actions {', '.join(missing)}")

    def _next_object(self, a: ev.NextObject) -> None:
        self.touch.next_object(a)
        self._placement.clear()          # the next object's points start afresh

    # --- what others read ----------------------------------------------------------------------
    @property
    def board(self) -> StatusBoard:
        """What the service shows (prompt, countdown, last error, session folder, views saved); read only."""
        return self._board

    @property
    def halt_timings(self) -> list[dict[str, float]]:
        """Per scan stop: the base's settle (still -> halted) and halted -> capture, seconds."""
        return self._scan.halt_timings

    @property
    def scan_summary(self) -> dict | None:
        """The scan of the open session, else of the last one: views planned, saved, lost and why."""
        return self._scan.summary() if self._board.session_dir and self._scan.in_session else self._scan.last_session

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        self._starts.interrupted, self._board.damaged_sessions = repair_interrupted(self.settings.dataset_root)
        self._worker = threading.Thread(target=self._work, name="labelbot-worker", daemon=True)
        self._worker.start()
        self.inputs.start(self._inbox.put)
        self._publish_state()

    def stop(self) -> None:
        if self._stopping.is_set():
            return
        self.inputs.stop()
        self._stopping.set()
        if self._worker is not None:
            self._worker.join(timeout=30)
        self._writer.close()  # the view being written completes, then the session closes
        self.touch.close()
        self._shutdown.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        return self._shutdown.wait(timeout_s)

    def request_shutdown(self) -> None:
        self._shutdown.set()

    def now_s(self) -> float:
        """The service's clock, in seconds."""
        return self._clock() / NS

    # --- inputs (worker thread) ------------------------------------------------------------------
    def post_remote(self, event: ev.Event) -> None:
        """Remote control (zenoh queryables) posts dialog events through the same inbox."""
        self._inbox.put("remote", event)

    def post_map(self, grid: OccupancyGrid) -> None:
        """The robot's own map (a map server's, a costmap; floor_map.py) through the same inbox."""
        self._inbox.put("map", grid)

    def remote_label(self, text: str, timeout_s: float = 2.0) -> tuple[bool | None, str]:
        """Posts a typed label and waits (at most ``timeout_s``) for the dialog's verdict on it
        (label_verdicts.py). Called from remote control's thread."""
        return self._verdicts.ask(text, timeout_s)

    @property
    def interrupted_sessions(self) -> list[dict]:
        """The sessions a crash interrupted, repaired at start-up (recovery.py), not resumed yet."""
        return self._starts.interrupted

    def resume_interrupted(self) -> dict:
        """``ctl resume`` (scan_starts.py); raises ValueError with the reason. Remote control's thread."""
        return self._starts.resume_interrupted()

    def _work(self) -> None:
        while not self._stopping.is_set():
            item = self._inbox.get(timeout_s=0.02)
            try:
                if item is not None:
                    self._handle(item)
                self._housekeeping()
                self._run_dialog()
            except Exception as exc:  # noqa: BLE001 - the worker must survive bad input
                self._board.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("worker error")
            if item is not None:
                # fully handled (dialog run, actions done): a lockstep simulation may go on
                self._pacer.handled(item.kind, item.stamp_ns)
                if item.kind == "written":
                    self._scan.written_handled()

    def _handle(self, item: InboxItem) -> None:
        if item.kind == "remote" and isinstance(item.message, ev.RemoteLabel):
            self._verdicts.answer(item.message)
            return
        source = _SOURCE_OF.get(item.kind)
        if source is not None:     # a driver message: its stamp must be near the service's clock
            if not self._freshness.accept(source, item.stamp_ns, item.arrived_ns):
                return
            self._freshness.seen(source, item.arrived_ns)
        self._inputs[item.kind](item.message)
        self._board.processed_stamp_ns = max(self._board.processed_stamp_ns, item.stamp_ns)

    def _on_frame(self, frame: RGBDFrame) -> None:
        self.frames.push(frame)
        self.inputs.frame(frame)
        self.floor.frame(frame)
        self.touch.warm(frame)
        self._scan.poll()

    def _on_hands(self, obs: HandsObservation) -> None:
        frame = self.frames.nearest(obs.stamp_ns, int(self.settings.sync.max_skew_s * NS))
        self.dialog.post(hands_seen(obs, frame, self.settings.geometry.contact))
        self.touch.on_hands(obs)

    def _on_speech(self, u: Utterance) -> None:
        self.dialog.post(ev.Heard(stamp_s=u.stamp_ns / NS, text=u.text, is_final=u.is_final))

    def _on_base(self, state: BaseState) -> None:
        self._scan.on_base(state)

    def _housekeeping(self) -> None:
        now_ns = self._clock()
        for event in self._freshness.check(now_ns):
            self.dialog.post(event)
        if now_ns - self._last_tick_ns >= int(TICK_S * NS):
            self._last_tick_ns = now_ns
            self.dialog.post(ev.Tick(stamp_s=now_ns / NS))
        if now_ns - self._last_state_pub_ns >= NS:  # a heartbeat, so late joiners see the state
            self._last_state_pub_ns = now_ns
            self._publish_state()
        self.floor.tick(now_ns)
        self._scan.poll()
        self.touch.poll()

    # --- actions (worker thread) -------------------------------------------------------------------
    def _run_dialog(self) -> None:
        for _ in range(20):  # actions can post events; settle, but never spin forever
            actions = self.dialog.process()
            if not actions:
                return
            for action in actions:
                self._do(action)

    def _do(self, action: ev.Action) -> None:
        handler = self._actions.get(type(action))
        if handler is None:
            raise UnhandledAction(f"no handler for the dialog action {type(action).__name__}")
        handler(action)

    def _do_prompt(self, a: ev.Prompt) -> None:
        self._board.prompt = a.text
        log.info("[%s] %s", a.state, a.text)
        self._publish("prompt", {"state": a.state, "text": a.text, "stamp_ns": self._clock()})
        self._publish_state()

    def _do_countdown(self, a: ev.Countdown) -> None:
        self._board.countdown = {"command": a.command, "remaining_s": a.remaining_s, "progress": a.progress,
                                 "samples": self.dialog.samples_collected}
        self._publish("countdown", dict(self._board.countdown, stamp_ns=self._clock()))

    def _do_label_set(self, a: ev.LabelSet) -> None:
        self._verdicts.label_set = (a.name, a.owner or "", a.place or "")
        self._placement.set_label(a)
        self._publish_state()

    def _do_measure_point(self, a: ev.MeasurePoint) -> None:
        answer, error = self._placement.measure(a)
        if error is not None:
            self._board.last_error = error
        self.dialog.post(answer)

    def _tell_dialog_known(self) -> None:
        self.dialog.known_names = self.known.names()
        self.dialog.known_ids = [o.id for o in self.known.map]

    def _do_aborted(self, a: ev.Aborted) -> None:
        self._board.last_error = a.reason or self._board.last_error
        self._scan.stop_base()
        self._finish_session()

    def _finish_session(self) -> None:
        self._scan.finish()
        self._placement.clear()
        self.touch.clear()
        self._publish_state()

    # --- outputs ---------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        self.inputs.phase(str(self.dialog.state))
        self.floor.phase(str(self.dialog.state))
        self._publish("dialog_state", self.status())

    def status(self) -> dict:
        """The service status (schema labelbot/status/v1 plus extra keys)."""
        status = status_dict(self._board, self._placement.label, self.dialog, self.driver_status(),
                             self._freshness, self._placement.last_check, self._placement.box_camera())
        status.update(self.known.status())          # known_objects, object_map_problem
        status["proposal"], status["table"] = self.touch.shown, [o.name for o in self.touch.table]
        scan = self.scan_summary
        status["views_lost"] = len(scan["failures"]) if scan else 0   # failed saves of this (or the last) session
        status["interrupted_sessions"] = [s["session"] for s in self.interrupted_sessions]
        status["floor_grid"] = {"map": self.floor.map_state(), "text": self.floor.describe()}
        return status

    def driver_status(self) -> dict[str, str]:
        """kind -> "alive" | "missing" | "in-process" | "stale" for every input the service needs."""
        return self.inputs.status(self._freshness)
