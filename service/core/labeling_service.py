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

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.machine import Dialog
from labelbot.drivers.interfaces import Base, Camera, Driver, HandTracker, Slam, Speech
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.freshness import FreshnessWatch
from labelbot.service.core.inbox import FrameBuffer, Inbox, InboxItem, InboxKind
from labelbot.service.core.known_objects import KnownObjects
from labelbot.service.core.pacer import NoPacer, Pacer
from labelbot.service.core.placement import Placement
from labelbot.service.core.scan import ScanSchedule
from labelbot.service.core.settings import NS, TICK_S, ServiceSettings
from labelbot.service.core.status import AliveFn, StatusBoard, driver_status, status_dict
from labelbot.service.core.writer_thread import WriterThread
from labelbot.service.geometry import fingertip as cam
from labelbot.wire.types import BaseGoal, BaseState, HandsObservation, RGBDFrame, SlamPose, Utterance

if TYPE_CHECKING:
    from labelbot.drivers.hands import HandsWorker
    from labelbot.drivers.hands_rate import HandsRate

__all__ = ["ACTION_TYPES", "LabelingService", "ServiceSettings", "UnhandledAction"]

log = logging.getLogger("labelbot.service")

ACTION_TYPES: tuple[type[ev.Action], ...] = ev.Action.__args__  # every action the dialog can ask for
_SOURCE_OF: dict[InboxKind, str] = {"frame": "camera", "hands": "hands", "speech": "speech", "slam": "slam",
                                    "base": "base"}   # inbox kinds that come from a driver


class UnhandledAction(TypeError):
    """The dialog asked for something the service has no handler for."""


class _Verdict:
    """The dialog's answer to one remote label (set by the worker, read by remote control)."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.ok = False
        self.text = ""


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
        if hands is None and tracker is None:
            raise ValueError("the service needs a hands source or a hand tracker")
        self.settings = settings
        self.camera, self.speech, self.slam_driver, self.base = camera, speech, slam, base
        self.hands_driver, self.tracker = hands, tracker
        self._hands_rate = hands_rate       # the in-process tracker's rate per dialog state
        self._publish = publish or (lambda role, body: None)
        self._clock = clock
        self._pacer: Pacer = pacer or NoPacer()
        self.alive_drivers = alive_drivers
        self.dialog = Dialog(dataclasses.replace(settings.dialog, stops=settings.views_per_session))
        self.frames = FrameBuffer()
        self.slam = SlamTracker(stale_after_s=settings.slam.stale_after_s)
        self._inbox = Inbox(maxsize=2000, clock=clock)
        self._stopping = threading.Event()
        self._shutdown = threading.Event()
        self._worker: threading.Thread | None = None
        self._hands_worker: HandsWorker | None = None
        self._board = StatusBoard()
        self._freshness = FreshnessWatch(settings.slam.stale_after_s, self.slam, settings.sync.max_ahead_s,
                                         settings.sync.max_behind_s)
        self._placement = Placement(settings, self.frames, self.slam, self.now_s)
        self._writer = WriterThread(settings, self._inbox, self._publish)
        self._scan = ScanSchedule(settings, base=base, camera=camera, frames=self.frames, slam=self.slam,
                                  writer=self._writer, board=self._board, post=self.dialog.post, clock=clock,
                                  pacer=self._pacer, on_view_saved=on_view_saved)
        self.known = KnownObjects(settings.dataset_root, settings.robot, settings.dataset.map)
        self._tell_dialog_known()
        self._last_tick_ns = 0
        self._last_state_pub_ns = 0
        self.interrupted_sessions: list[dict] = []     # repaired at start-up (recovery.py)
        self._resume_plan: tuple | None = None          # ctl resume: (session id, object, stops, saved)
        self._verdicts: dict[int, _Verdict] = {}      # remote label requests waiting for the dialog
        self._verdicts_lock = threading.Lock()
        self._label_set: tuple[str, str, str] | None = None
        # the dispatch tables: each handler takes the message or action of its key's type (a dict
        # cannot say that per key, hence the erased argument type)
        self._inputs: dict[InboxKind, Callable[[Any], None]] = {
            "frame": self._on_frame, "hands": self._on_hands, "speech": self._on_speech,
            "slam": self._on_slam, "base": self._on_base, "remote": self.dialog.post,
            "written": self._scan.on_written}
        self._actions: dict[type[ev.Action], Callable[[Any], None]] = {
            ev.Prompt: self._do_prompt,
            ev.Countdown: self._do_countdown,
            ev.LabelSet: self._do_label_set,
            ev.MeasurePoint: self._do_measure_point,
            ev.ForgetPoint: self._placement.forget,
            ev.CheckBox: self._do_check_box,
            ev.BeginScan: self._do_begin_scan,
            ev.BeginKnownScan: self._do_begin_known_scan,
            ev.SaveView: self._scan.save_view,
            ev.StopBase: self._do_stop_base,
            ev.SessionFinished: self._do_session_finished,
            ev.Aborted: self._do_aborted,
        }
        missing = [t.__name__ for t in ACTION_TYPES if t not in self._actions]
        if missing:
            raise UnhandledAction(f"the service has no handler for the dialog actions {', '.join(missing)}")

    # --- what others read ----------------------------------------------------------------------
    @property
    def prompt(self) -> str:
        return self._board.prompt

    @property
    def countdown(self) -> dict | None:
        return self._board.countdown

    @property
    def last_error(self) -> str | None:
        return self._board.last_error

    @property
    def processed_stamp_ns(self) -> int:
        return self._board.processed_stamp_ns

    @property
    def session_dir(self) -> str | None:
        return self._board.session_dir

    @property
    def views_saved(self) -> list[str]:
        return self._board.views_saved

    @property
    def halt_timings(self) -> list[dict[str, float]]:
        """Per scan stop: the base's settle (still -> halted) and halted -> capture, seconds."""
        return self._scan.halt_timings

    @property
    def scan_summary(self) -> dict | None:
        """The scan of the open session, else of the last one: views planned, saved, lost and why."""
        return self._scan.summary() if self.session_dir and self._scan.in_session else self._scan.last_session

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        from labelbot.service.core.recovery import repair_interrupted
        self.interrupted_sessions = repair_interrupted(self.settings.dataset_root)   # what a crash left
        self._worker = threading.Thread(target=self._work, name="labelbot-worker", daemon=True)
        self._worker.start()
        self.camera.start(lambda f: self._inbox.put("frame", f))
        if self.hands_driver is not None:
            self.hands_driver.start(lambda o: self._inbox.put("hands", o))
        else:
            from labelbot.drivers.hands import HandsWorker
            self._hands_worker = HandsWorker(self.tracker, lambda o: self._inbox.put("hands", o),
                                             rate=self._hands_rate)
            self._hands_worker.start()
        self.speech.start(lambda u: self._inbox.put("speech", u))
        self.slam_driver.start(lambda p: self._inbox.put("slam", p))
        if self.base is not None:
            self.base.start(lambda s: self._inbox.put("base", s))
        self._publish_state()

    def stop(self) -> None:
        if self._stopping.is_set():
            return
        for d in (self.camera, self.hands_driver, self.speech, self.slam_driver, self.base):
            if d is not None:
                try:
                    d.stop()
                except Exception:  # noqa: BLE001 - stopping must go on
                    log.exception("stopping %s failed", getattr(d, "kind", d))
        if self._hands_worker is not None and self.tracker is not None:
            self._hands_worker.stop()
            try:
                self.tracker.close()      # the model (and a split tracker's threads)
            except Exception:  # noqa: BLE001 - stopping must go on
                log.exception("closing the hand tracker failed")
        self._stopping.set()
        if self._worker is not None:
            self._worker.join(timeout=30)
        self._writer.close()  # the view being written completes, then the session closes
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

    def remote_label(self, text: str, timeout_s: float = 2.0) -> tuple[bool | None, str]:
        """Posts a typed label and waits (at most ``timeout_s``) for the dialog's verdict on it:
        (True, "name; owner; place") when it set the label, (False, why) when it did not, (None,
        why) without a verdict in time. Called from remote control's thread."""
        event = ev.RemoteLabel(stamp_s=self.now_s(), text=text)
        verdict = _Verdict()
        with self._verdicts_lock:
            self._verdicts[id(event)] = verdict
        try:
            self.post_remote(event)
            if not verdict.done.wait(timeout_s):
                return None, f"the dialog gave no verdict on the label within {timeout_s:g} s"
            return verdict.ok, verdict.text
        finally:
            with self._verdicts_lock:
                self._verdicts.pop(id(event), None)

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
            self._label_request(item.message)
            return
        source = _SOURCE_OF.get(item.kind)
        if source is not None:     # a driver message: its stamp must be near the service's clock
            if not self._freshness.accept(source, item.stamp_ns, item.arrived_ns):
                return
            self._freshness.seen(source, item.arrived_ns)
        self._inputs[item.kind](item.message)
        self._board.processed_stamp_ns = max(self._board.processed_stamp_ns, item.stamp_ns)

    def _label_request(self, event: ev.RemoteLabel) -> None:
        """A typed label: the dialog runs on it at once, so its verdict is known here."""
        with self._verdicts_lock:
            verdict = self._verdicts.get(id(event))
        error_before = self.dialog.last_error
        self._label_set = None
        self.dialog.post(event)
        self._run_dialog()
        if verdict is None:
            return
        if self._label_set is not None:
            verdict.ok, verdict.text = True, "; ".join(x for x in self._label_set if x)
        else:
            error = self.dialog.last_error
            verdict.ok = False
            verdict.text = (error if error and error != error_before
                            else f"the dialog takes no label in state {self.dialog.state}")
        verdict.done.set()

    def _on_frame(self, frame: RGBDFrame) -> None:
        self.frames.push(frame)
        if self._hands_worker is not None:
            self._hands_worker.submit(frame)
        self._scan.poll()

    def _on_hands(self, obs: HandsObservation) -> None:
        frame = self.frames.nearest(obs.stamp_ns, int(self.settings.sync.max_skew_s * NS))
        self.dialog.post(ev.HandsSeen(stamp_s=obs.stamp_ns / NS, right=self._hand_input(obs, "right", frame),
                                      left=self._hand_input(obs, "left", frame)))

    def _hand_input(self, obs: HandsObservation, side: str, frame: RGBDFrame | None) -> ev.HandInput | None:
        hand = obs.hand(side)
        if hand is None:
            return None
        tip_px = np.asarray(hand.landmarks_px[8], dtype=float)
        tip_m = None
        if frame is not None and side == "right":        # only the right index points (docs/dialog.md)
            depth_point = cam.finger_point(frame.depth_mm, hand.landmarks_px, hand.world_m, frame.intrinsics,
                                           contact=self.settings.geometry.contact)
            tip_m = depth_point.point_m
        return ev.HandInput(landmarks=np.asarray(hand.landmarks_px, float), score=float(hand.score),
                            fingertip_px=tip_px, fingertip_m=tip_m)

    def _on_speech(self, u: Utterance) -> None:
        self.dialog.post(ev.Heard(stamp_s=u.stamp_ns / NS, text=u.text, is_final=u.is_final))

    def _on_slam(self, pose: SlamPose) -> None:
        self.slam.push(pose)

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
        self._scan.poll()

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
        self._label_set = (a.name, a.owner or "", a.place or "")
        self._placement.set_label(a)
        self._publish_state()

    def _do_measure_point(self, a: ev.MeasurePoint) -> None:
        answer, error = self._placement.measure(a)
        if error is not None:
            self._board.last_error = error
        self.dialog.post(answer)

    def _do_check_box(self, a: ev.CheckBox) -> None:
        self.dialog.post(self._placement.check_box(a))

    def _do_begin_scan(self, a: ev.BeginScan) -> None:
        plan, self._resume_plan = self._resume_plan, None
        if plan is not None and self.dialog.state == "scan" and not self._scan.in_session:
            self._scan.begin_resumed(*plan)
            return
        obj = self._placement.object
        self.known.failed = None
        if obj is not None:   # the accepted box joins the object map; the other known objects are labeled too
            obj = self._placement.object = self.known.teach(obj, replace=self._replace_id())
            self._scan.known = self.known.others(obj.id)
        self._scan.begin(a, obj)
        if obj is not None and self._scan.in_session and self.known.failed:
            log.warning(self.known.failed)
            self.known.failed = None
        if obj is not None:
            self.known.session_opened(obj.id, self._board.session_dir)
            self._tell_dialog_known()

    def _tell_dialog_known(self) -> None:
        self.dialog.known_names = self.known.names()
        self.dialog.known_ids = [o.id for o in self.known.map]

    def _do_begin_known_scan(self, a: ev.BeginKnownScan) -> None:
        """A scan of known objects (``a.objects``, all for none): stops planned around them from the
        robot's SLAM pose, clear of every known footprint; a new session teaching no object."""
        from labelbot.service.core.scan_plan import KnownScanSettings, plan_known
        if self._scan.in_session:      # after a pause: carry on
            self._scan.begin_known((), ())
            return
        try:
            chosen = self.known.chosen(tuple(a.objects))
        except KeyError as exc:
            self.post_remote(ev.RemoteAbort(stamp_s=self.now_s(), reason=f"no known object {exc}"))
            return
        if self.base is None:
            self.post_remote(ev.RemoteAbort(stamp_s=self.now_s(), reason="a scan of known objects drives the base, "
                                                                         "and this robot has none ([base] driver)"))
            return
        pose = self.slam.latest
        if pose is None:
            self.post_remote(ev.RemoteAbort(stamp_s=self.now_s(), reason="no SLAM pose to plan the scan from"))
            return
        T_wc = pose.T_world_camerabase @ self.settings.T_camerabase_camera
        forward = T_wc[:3, 2]            # the optical axis, on the floor
        robot = (float(T_wc[0, 3]), float(T_wc[1, 3]), float(np.arctan2(forward[1], forward[0])))
        known = self.known.others(None)
        s = self.settings
        area = s.scan.area_m
        plan = plan_known(chosen, known, robot, KnownScanSettings(
            s.scan.known_count, s.scan.radius_m, s.scan.clearance_m,
            (area[0], area[1], area[2], area[3]) if len(area) == 4 else None))
        if not plan:
            self.post_remote(ev.RemoteAbort(stamp_s=self.now_s(),
                                            reason="no stop around the chosen objects is clear of the known ones"))
            return
        log.info("scan of known objects %s: %d stops", ", ".join(o.id for o in chosen), len(plan))
        self.known.failed = None
        self._scan.begin_known(known, tuple(s.goal for s in plan))

    def _replace_id(self) -> str | None:
        """The known object the person chose to replace (same name, fist at the clash prompt), if any."""
        if not self.dialog.replace_known:
            return None
        same = self.known.map.named(self._placement.object.name) if self._placement.object else []
        return same[0].id if same else None

    def resume_interrupted(self) -> dict:
        """``ctl resume``: scan the stops the most recent interrupted session lacks, with its saved
        object (its box in the world: valid only while the SLAM map is the one it was labeled in).
        Raises ValueError with the reason when there is nothing to resume. Remote control's thread."""
        import pathlib

        from labelbot.service.core.recovery import resumable
        from labelbot.service.dataset.session import load_session
        if self.dialog.state != "idle":
            raise ValueError(f"the dialog is busy (state {self.dialog.state}); resume starts from idle")
        candidates = [e for e in self.interrupted_sessions if resumable(e)]
        if not candidates:
            raise ValueError("no interrupted session with stops left to scan")
        entry = candidates[-1]                       # the most recent (session ids start with the time)
        folder = pathlib.Path(entry["session"])
        session = load_session(folder)
        if not session.objects:
            raise ValueError(f"{folder} holds no object to scan")
        taught = session.taught
        if taught is None:
            raise ValueError(f"{folder.name} was a scan of known objects: start a new one with `labelbot ctl scan`")
        stops = tuple(BaseGoal(k + 1, float(x), float(y), float(yaw)) for k, (x, y, yaw) in enumerate(entry["stops"]))
        saved = [k for k in range(len(stops) + 1) if k not in entry["missing_stops"]]
        self._resume_plan = (folder.name, taught, stops, saved)
        self.post_remote(ev.RemoteResume(stamp_s=self.now_s()))
        self.interrupted_sessions = [e for e in self.interrupted_sessions if e is not entry]
        return {"session": str(folder), "object": taught.name,
                "stops": [k for k in entry["missing_stops"] if k > 0],
                "message": f"resuming {folder.name}: stops {', '.join(str(k) for k in entry['missing_stops'] if k > 0)}"}

    def _do_stop_base(self, a: ev.StopBase) -> None:
        self._scan.stop_base()

    def _do_session_finished(self, a: ev.SessionFinished) -> None:
        self._finish_session()

    def _do_aborted(self, a: ev.Aborted) -> None:
        self._board.last_error = a.reason or self._board.last_error
        self._scan.stop_base()
        self._finish_session()

    def _finish_session(self) -> None:
        self._scan.finish()
        self._placement.clear()
        self._publish_state()

    # --- outputs ---------------------------------------------------------------------------------
    def _publish_state(self) -> None:
        if self._hands_rate is not None:
            self._hands_rate.set_phase(str(self.dialog.state))
        self._publish("dialog_state", self.status())

    def status(self) -> dict:
        """The service status (schema labelbot/status/v1 plus extra keys)."""
        status = status_dict(self._board, self._placement.label, self.dialog, self.driver_status(),
                             self._freshness, self._placement.last_check, self._placement.box_camera())
        status["known_objects"] = [{"id": o.id, "name": o.name} for o in self.known.map]
        scan = self.scan_summary
        status["views_lost"] = len(scan["failures"]) if scan else 0   # failed saves of this (or the last) session
        status["interrupted_sessions"] = [s["session"] for s in self.interrupted_sessions]
        return status

    def driver_status(self) -> dict[str, str]:
        """kind -> "alive" | "missing" | "in-process" | "stale" for every input the service needs."""
        alive = self.alive_drivers() if self.alive_drivers else None
        drivers: dict[str, Driver | HandTracker | None] = {
            "camera": self.camera, "hands": self.hands_driver or self.tracker, "speech": self.speech,
            "slam": self.slam_driver, "base": self.base}
        return driver_status(drivers, alive, self._freshness)
