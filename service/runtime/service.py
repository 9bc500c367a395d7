"""The labeling service: drivers in, dialog in the middle, geometry and the dataset out.

Threading: every driver calls its sink from its own thread; sinks only put the message in
``LabelingService._inbox``. One worker thread (``_work``) takes messages, turns them into dialog
events, runs ``Dialog.process()`` and carries out the actions it returns. So the state machine is only
ever triggered from that one thread.

Time: the service's notion of "now" is ``clock()`` (``time.time_ns`` on the robot, the simulation clock
in ``labelbot demo``), and dialog events carry the stamps of the data they come from.
"""
from __future__ import annotations

import concurrent.futures
import logging
import queue
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.machine import Dialog, DialogConfig
from labelbot.drivers.interfaces import Base, Camera, Driver, HandTracker, Slam, Speech
from labelbot.drivers.slam import SlamTracker
from labelbot.service.geometry import fingertip as cam
from labelbot.service.geometry.cuboid import fit, orientation_check
from labelbot.service.geometry.sampler import robust_point
from labelbot.wire.types import BaseGoal, BaseState, HandsObservation, RGBDFrame, SlamPose, Utterance

log = logging.getLogger("labelbot.service")

NS = 1_000_000_000


@dataclass(frozen=True)
class ServiceSettings:
    """What the service needs beyond its drivers (built from the validated config)."""

    method: str = "default"
    tolerance_deg: float = 3.0
    margin_m: tuple[float, float, float] = (0.03, 0.03, 0.02)
    min_inliers: int = 10
    max_spread_m: float = 0.015
    refine: bool = True                       # align the box to the object's own points per view
    max_skew_s: float = 0.05
    pose_wait_s: float = 0.3            # at a halt: wait this long for a SLAM pose after the frame
    stale_after_s: float = 1.0
    save_timeout_s: float = 5.0
    tick_s: float = 0.1
    dataset_root: str = "labelbot-data"
    T_camerabase_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    up_from: str = "slam"                     # gravity: "slam" (map z), "tilt" (tilt_deg), "camera_y"
    tilt_deg: float = 0.0
    stops: tuple[BaseGoal, ...] = ()          # scan stops after the labeling location (world frame)
    plan: str = "stops"                       # "stops": the list above; "around": a circle (count, radius)
    plan_count: int = 7
    plan_radius_m: float = 1.2
    dialog: dict = field(default_factory=dict)


@dataclass
class _PendingSave:
    stop_index: int
    after_ns: int
    deadline_ns: int
    requested_ns: int = 0
    last_reason: str = "waiting for a frame after the halt"


def pose_after_is_due(newest_pose_ns: int, frame_ns: int, now_ns: int, wait_ns: int) -> bool:
    """May a halt's frame be posed now? Yes once SLAM has a pose at or after the frame (so the pose
    is interpolated), or when ``wait_ns`` has passed since the frame (then the nearest pose is used)."""
    return newest_pose_ns >= frame_ns or now_ns - frame_ns >= wait_ns


class FrameBuffer:
    """The most recent RGB-D frames by stamp (thread-safe), to pair hands and poses with depth."""

    def __init__(self, size: int = 90) -> None:
        self._frames: OrderedDict[int, RGBDFrame] = OrderedDict()
        self._size = size
        self._lock = threading.Lock()

    def push(self, frame: RGBDFrame) -> None:
        with self._lock:
            self._frames[frame.stamp_ns] = frame
            while len(self._frames) > self._size:
                self._frames.popitem(last=False)

    def latest(self) -> RGBDFrame | None:
        with self._lock:
            return next(reversed(self._frames.values()), None)

    def nearest(self, stamp_ns: int, max_skew_ns: int) -> RGBDFrame | None:
        with self._lock:
            best = min(self._frames.values(), key=lambda f: abs(f.stamp_ns - stamp_ns), default=None)
        if best is None or abs(best.stamp_ns - stamp_ns) > max_skew_ns:
            return None
        return best

    def newest_first(self) -> list[RGBDFrame]:
        with self._lock:
            return list(reversed(self._frames.values()))

    def first_after(self, stamp_ns: int) -> list[RGBDFrame]:
        with self._lock:
            return [f for s, f in self._frames.items() if s >= stamp_ns]


class LabelingService:
    """Runs one labeling dialog after another until stopped.

    Lifecycle: ``start()`` starts the drivers and the worker; ``stop()`` stops them (a view being
    written completes first); ``wait()`` blocks until ``shutdown`` was requested remotely or ``stop()``.
    """

    def __init__(self, settings: ServiceSettings, *, camera: Camera, speech: Speech, slam: Slam,
                 base: Base | None = None, hands: Driver[HandsObservation] | None = None,
                 tracker: HandTracker | None = None, publish: Callable[[str, Any], None] | None = None,
                 clock: Callable[[], int] = time.time_ns, on_view_saved: Callable[[str, dict], None] | None = None):
        if hands is None and tracker is None:
            raise ValueError("the service needs a hands source or a hand tracker")
        self.settings = settings
        self.camera, self.speech, self.slam_driver, self.base = camera, speech, slam, base
        self.hands_driver, self.tracker = hands, tracker
        self._publish = publish or (lambda role, body: None)
        self._clock = clock
        self._on_view_saved = on_view_saved
        dialog_cfg = dict(settings.dialog)
        n_stops = len(settings.stops) if settings.plan == "stops" else settings.plan_count
        dialog_cfg.setdefault("stops", n_stops + 1)  # the labeling spot is the first stop
        self.dialog = Dialog(DialogConfig.from_dict(dialog_cfg))
        self.frames = FrameBuffer()
        self.slam = SlamTracker(stale_after_s=settings.stale_after_s)
        self._inbox: queue.Queue = queue.Queue(maxsize=2000)
        self._stopping = threading.Event()
        self._shutdown = threading.Event()
        self._worker: threading.Thread | None = None
        self._hands_worker = None
        self._lock = threading.Lock()
        # dialog-side state the service keeps for saving
        self._label: tuple[str, str, str] | None = None
        self._samples: dict[str, np.ndarray] = {}
        self._object = None                 # LabeledObject once the box is accepted
        self._writer = None
        self._pending_save: _PendingSave | None = None
        self._next_stop = 0
        self._stale: dict[str, bool] = {"camera": False, "hands": False, "slam": False}
        self._last_seen_ns: dict[str, int] = {}
        self._last_tick_ns = 0
        self._last_state_pub_ns = 0
        self._base_state: BaseState | None = None
        self._goal_sent: int | None = None
        self._stops: tuple[BaseGoal, ...] = ()
        self.views_saved: list[str] = []
        # per scan stop: the base's settle (still -> halted) and halted -> capture, seconds; the next
        # goal goes out at the capture
        self.halt_timings: list[dict[str, float]] = []
        # views are written on their own thread while the robot drives on; events that must not
        # overtake a write (the next halt, the end of the scan) wait in _held until it is done
        self._write_pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="labelbot-writer")
        self._writes_pending = 0
        self._held: list = []
        self._holding = False               # an event waits for a write (cleared once it is handled)
        self._refiner = None
        self.last_error: str | None = None
        self.processed_stamp_ns = 0
        self.done_ns: dict[str, int] = {}     # inbox kind -> stamp of the newest fully handled message
        self.prompt = ""
        self.countdown: dict | None = None
        self.last_check: dict | None = None   # the newest orientation check (for displays)
        self.session_dir: str | None = None
        self.alive_drivers: Callable[[], set[str]] | None = None

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        self._worker = threading.Thread(target=self._work, name="labelbot-worker", daemon=True)
        self._worker.start()
        self.camera.start(lambda f: self._put("frame", f))
        if self.hands_driver is not None:
            self.hands_driver.start(lambda o: self._put("hands", o))
        else:
            from labelbot.drivers.hands import HandsWorker
            self._hands_worker = HandsWorker(self.tracker, lambda o: self._put("hands", o))
            self._hands_worker.start()
        self.speech.start(lambda u: self._put("speech", u))
        self.slam_driver.start(lambda p: self._put("slam", p))
        if self.base is not None:
            self.base.start(lambda s: self._put("base", s))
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
        if self._hands_worker is not None:
            self._hands_worker.stop()
            try:
                self.tracker.close()      # the model (and a split tracker's threads)
            except Exception:  # noqa: BLE001 - stopping must go on
                log.exception("closing the hand tracker failed")
        self._stopping.set()
        if self._worker is not None:
            self._worker.join(timeout=30)
        self._write_pool.shutdown(wait=True)  # the view being written completes
        if self._writer is not None:
            self._writer.close()
        self._shutdown.set()

    def wait(self, timeout_s: float | None = None) -> bool:
        return self._shutdown.wait(timeout_s)

    def request_shutdown(self) -> None:
        self._shutdown.set()

    # --- inputs --------------------------------------------------------------------------------
    def _put(self, kind: str, msg: Any) -> None:
        try:
            self._inbox.put_nowait((kind, msg))
        except queue.Full:
            log.warning("inbox full; dropping a %s message", kind)

    def post_remote(self, event) -> None:
        """Remote control (zenoh queryables) posts dialog events through the same inbox."""
        self._put("remote", event)

    def _work(self) -> None:
        while not self._stopping.is_set():
            try:
                kind, msg = self._inbox.get(timeout=0.02)
            except queue.Empty:
                kind = None
            try:
                if kind is not None:
                    self._handle(kind, msg)
                self._housekeeping()
                self._run_dialog()
            except Exception as exc:  # noqa: BLE001 - the worker must survive bad input
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("worker error")
            if kind is not None:
                # fully handled (dialog run, actions done): a lockstep simulation may go on
                self.done_ns[kind] = max(self.done_ns.get(kind, 0), getattr(msg, "stamp_ns", 0) or 0)
                if kind == "written" and not self._held:
                    self._holding = False

    def _now_s(self) -> float:
        return self._clock() / NS

    def _handle(self, kind: str, msg: Any) -> None:
        if kind == "frame":
            self._on_frame(msg)
        elif kind == "hands":
            self._on_hands(msg)
        elif kind == "speech":
            u: Utterance = msg
            self._seen("speech", u.stamp_ns)
            self.dialog.post(ev.Heard(stamp_s=u.stamp_ns / NS, text=u.text, is_final=u.is_final))
        elif kind == "slam":
            pose: SlamPose = msg
            self.slam.push(pose)
            self._seen("slam", pose.stamp_ns)
        elif kind == "base":
            self._on_base(msg)
        elif kind == "remote":
            self.dialog.post(msg)
        elif kind == "written":
            self._on_written(*msg)
        self.processed_stamp_ns = max(self.processed_stamp_ns, getattr(msg, "stamp_ns", 0) or 0)

    def _seen(self, source: str, stamp_ns: int) -> None:
        self._last_seen_ns[source] = max(stamp_ns, self._last_seen_ns.get(source, 0))

    def _on_frame(self, frame: RGBDFrame) -> None:
        self.frames.push(frame)
        self._seen("camera", frame.stamp_ns)
        if self._hands_worker is not None:
            self._hands_worker.submit(frame)
        if self._pending_save is not None:
            self._try_save()

    def _on_hands(self, obs: HandsObservation) -> None:
        self._seen("hands", obs.stamp_ns)
        frame = self.frames.nearest(obs.stamp_ns, int(self.settings.max_skew_s * NS))
        self.dialog.post(ev.HandsSeen(stamp_s=obs.stamp_ns / NS, right=self._hand_input(obs, "right", frame),
                                      left=self._hand_input(obs, "left", frame)))

    def _hand_input(self, obs: HandsObservation, side: str, frame: RGBDFrame | None):
        hand = obs.hand(side)
        if hand is None:
            return None
        tip_px = np.asarray(hand.landmarks_px[8], dtype=float)
        tip_m = None
        if frame is not None:
            depth_point = cam.finger_point(frame.depth_mm, hand.landmarks_px, hand.world_m, frame.intrinsics)
            tip_m = depth_point.point_m
        return ev.HandInput(landmarks=np.asarray(hand.landmarks_px, float), score=float(hand.score),
                            fingertip_px=tip_px, fingertip_m=tip_m)

    def _on_base(self, state: BaseState) -> None:
        self._seen("base", state.stamp_ns)
        was_halted = self._base_state is not None and self._base_state.halted
        self._base_state = state
        goal = self._goal_sent
        if goal is None or not state.halted or was_halted:
            return
        if state.goal_id is not None and state.goal_id != goal:
            return
        self._goal_sent = None
        self._post_after_writes(ev.Halted(stamp_s=state.stamp_ns / NS, stop_index=goal))

    def _housekeeping(self) -> None:
        now_ns = self._clock()
        stale_ns = int(self.settings.stale_after_s * NS)
        for source in ("camera", "hands", "slam"):
            seen = self._last_seen_ns.get(source)
            if seen is None:
                continue  # not started yet: the dialog's own timeouts cover it
            if source == "slam":
                stale = self.slam.is_stale(now_ns) or not self.slam.tracking
            else:
                stale = now_ns - seen > stale_ns
            if stale != self._stale[source]:
                self._stale[source] = stale
                event = ev.InputStale if stale else ev.InputFresh
                log.info("%s is %s", source, "stale" if stale else "fresh again")
                self.dialog.post(event(stamp_s=now_ns / NS, source=source))
        if now_ns - self._last_tick_ns >= int(self.settings.tick_s * NS):
            self._last_tick_ns = now_ns
            self.dialog.post(ev.Tick(stamp_s=now_ns / NS))
        if now_ns - self._last_state_pub_ns >= NS:  # a heartbeat, so late joiners see the state
            self._last_state_pub_ns = now_ns
            self._publish_state()
        if self._pending_save is not None:
            self._try_save()

    # --- actions ---------------------------------------------------------------------------------
    def _run_dialog(self) -> None:
        for _ in range(20):  # actions can post events; settle, but never spin forever
            actions = self.dialog.process()
            if not actions:
                return
            for action in actions:
                self._do(action)

    def _do(self, action) -> None:
        name = type(action).__name__
        handler = getattr(self, f"_do_{name}", None)
        if handler is None:
            log.debug("no handler for %s", name)
            return
        handler(action)

    def _do_Prompt(self, a) -> None:
        self.prompt = a.text
        log.info("[%s] %s", a.state, a.text)
        self._publish("prompt", {"state": a.state, "text": a.text, "stamp_ns": self._clock()})
        self._publish_state()

    def _do_Countdown(self, a) -> None:
        self.countdown = {"command": a.command, "remaining_s": a.remaining_s, "progress": a.progress,
                          "samples": self.dialog.samples_collected}
        self._publish("countdown", dict(self.countdown, stamp_ns=self._clock()))

    def _do_LabelSet(self, a) -> None:
        self._label = (a.name, a.owner or "", a.place or "")
        self._publish_state()

    def _do_MeasurePoint(self, a) -> None:
        samples = np.asarray(a.samples_m, dtype=float).reshape(-1, 3)
        result = robust_point(samples, min_inliers=self.settings.min_inliers,
                              max_spread_m=self.settings.max_spread_m)
        if result.accepted:
            self._samples[a.name] = samples
            log.info("%s at %s m (%d of %d samples, spread %.1f mm)", a.name, np.round(result.point_m, 3),
                     result.n_inliers, result.n_samples, result.spread_m * 1000)
        else:
            self.last_error = f"{a.name}: {result.reason}"
            log.info("%s refused: %s", a.name, result.reason)
        self.dialog.post(ev.PointMeasured(stamp_s=self._now_s(), name=a.name, point_m=result.point_m,
                                          spread_m=result.spread_m, n_inliers=result.n_inliers,
                                          reason=result.reason))

    def _do_ForgetPoint(self, a) -> None:
        self._samples.pop(a.name, None)

    def _do_CheckBox(self, a) -> None:
        points = {k: np.asarray(v, float) for k, v in a.points.items()}
        now = self._now_s()
        try:
            check = orientation_check(points, tolerance_deg=self.settings.tolerance_deg)
        except ValueError as exc:
            self.dialog.post(ev.BoxChecked(stamp_s=now, accepted=False, angle_p1p2_deg=float("nan"),
                                           angle_aux_deg=float("nan"), reason=str(exc)))
            return
        reason = None if check.accepted else (
            f"P1->P2 is at {check.angle_p1p2_deg:.1f} deg, Aux1->Aux2 at {check.angle_aux_deg:.1f} deg "
            f"(more than {check.tolerance_deg:g} deg apart)")
        accepted = check.accepted
        log.info("orientation check: P1->P2 %.2f deg, Aux1->Aux2 %.2f deg -> %s", check.angle_p1p2_deg,
                 check.angle_aux_deg, "accepted" if accepted else "rejected")
        if accepted:
            reason = self._place_object(points)
            accepted = reason is None
        self.last_check = {"accepted": bool(accepted), "angle_p1p2_deg": float(check.angle_p1p2_deg),
                           "angle_aux_deg": float(check.angle_aux_deg), "tolerance_deg": float(check.tolerance_deg),
                           "reason": reason}
        self.dialog.post(ev.BoxChecked(stamp_s=now, accepted=accepted, angle_p1p2_deg=check.angle_p1p2_deg,
                                       angle_aux_deg=check.angle_aux_deg, reason=reason))

    def _place_object(self, points: dict[str, np.ndarray]) -> str | None:
        """Fits the box in the camera frame and anchors it in the world with the SLAM pose."""
        from labelbot.service.dataset.labeling import LabeledObject
        frames = self.frames.newest_first()
        if not frames:
            return "no camera frame yet"
        # the person held still on the points: the newest frame that SLAM has a pose for will do
        why = "no SLAM pose yet"
        for frame in frames:
            pose, why = self.slam.pose_at(frame.stamp_ns, self.settings.max_skew_s)
            if pose is not None:
                break
        else:
            return f"cannot place the box in the world: {why}"
        T_world_camera = pose.T_world_camerabase @ self.settings.T_camerabase_camera
        cuboid_cam = fit(points, method=self.settings.method, up_camera=self._up_camera(T_world_camera))
        from labelbot.service.geometry.cuboid import Cuboid
        cuboid_world = Cuboid(dimensions_m=cuboid_cam.dimensions_m,
                              T_frame_object=T_world_camera @ cuboid_cam.T_frame_object,
                              method=cuboid_cam.method)
        name, owner, place = self._label or ("object", "", "")
        samples = {k: v.tolist() for k, v in self._samples.items()}
        self._object = LabeledObject(id=name, name=name, owner=owner, place=place, cuboid_world=cuboid_world,
                                     method=cuboid_cam.method,
                                     feature_points_camera={k: v.tolist() for k, v in points.items()},
                                     T_world_camera_at_label=T_world_camera,
                                     details={"fingertip_samples_m": samples,
                                              "cuboid_camera_at_label": {
                                                  "dimensions_m": cuboid_cam.dimensions_m.tolist(),
                                                  "T_camera_object": cuboid_cam.T_frame_object.tolist()}})
        return None

    def _up_camera(self, T_world_camera: np.ndarray) -> np.ndarray | None:
        """Gravity-up in the camera frame, for upright boxes (None: the camera's -y)."""
        if self.settings.up_from == "slam":
            return T_world_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
        if self.settings.up_from == "tilt":
            from labelbot.service.geometry.cuboid import up_from_tilt
            return up_from_tilt(self.settings.tilt_deg)
        return None

    def _do_BeginScan(self, a) -> None:
        from labelbot.service.dataset.session import SessionWriter
        if self._writer is not None:  # resuming after a pause: drive on where we were
            if self._goal_sent is not None and self.base is not None:
                stop = self._stops[self._goal_sent - 1]
                self.base.send_goal(BaseGoal(self._goal_sent, stop.x_m, stop.y_m, stop.yaw_rad))
            else:
                self.dialog.post(ev.Halted(stamp_s=self._now_s(), stop_index=self._next_stop))
            return
        if self._object is None:
            self.dialog.post(ev.SaveFailed(stamp_s=self._now_s(), reason="no accepted box to scan"))
            return
        frame = self.frames.latest()
        intr = frame.intrinsics if frame is not None else self.camera.intrinsics
        self._writer = SessionWriter(self.settings.dataset_root, intr, [self._object])
        self.session_dir = str(self._writer.path)
        self.views_saved = []
        self._next_stop = 0
        self._refiner = None              # the object's own points, kept at the first saved view
        if self.settings.plan == "around":
            from labelbot.service.runtime.scan_plan import plan_around
            self._stops = plan_around(self._object.T_world_object[:3, 3],
                                      self._object.T_world_camera_at_label[:3, 3],
                                      self.settings.plan_count, self.settings.plan_radius_m)
        else:
            self._stops = tuple(self.settings.stops)
        # The labeling location is the first stop (as in the paper); the base is already halted there.
        self.dialog.post(ev.Halted(stamp_s=self._now_s(), stop_index=0))

    def _do_SaveView(self, a) -> None:
        now = self._clock()
        since = now
        if self._base_state is not None and self._base_state.halted and self._base_state.halted_since_ns:
            since = max(self._base_state.halted_since_ns, 0)
        self._pending_save = _PendingSave(stop_index=a.stop_index, after_ns=since,
                                          deadline_ns=now + int(self.settings.save_timeout_s * NS), requested_ns=now)
        self._try_save()

    def _try_save(self) -> None:
        p = self._pending_save
        assert p is not None
        wait_ns = int(self.settings.pose_wait_s * NS)
        for frame in self.frames.first_after(p.after_ns):
            latest = self.slam.latest
            if latest is not None and not pose_after_is_due(latest.stamp_ns, frame.stamp_ns, self._clock(), wait_ns):
                # a pose after the frame is on its way (SLAM latency): interpolate rather than take
                # the nearest one; this also makes the capture independent of when it is asked for
                p.last_reason = "waiting for a SLAM pose after the frame"
                break               # (the deadline below still applies: SLAM may be lost)
            pose, why = self.slam.pose_at(frame.stamp_ns, self.settings.max_skew_s)
            if pose is None:
                p.last_reason = why
                continue
            self._pending_save = None
            if p.stop_index > 0:       # stop 0 is the labeling spot: the robot was standing anyway
                self.halt_timings.append({"settle_s": (p.requested_ns - p.after_ns) / NS,
                                          "capture_s": (self._clock() - p.requested_ns) / NS})
            self._save(p.stop_index, frame, pose)
            return
        if self._clock() > p.deadline_ns:
            self._pending_save = None
            reason = f"stop {p.stop_index}: no time-consistent color, depth and pose ({p.last_reason})"
            self.last_error = reason
            log.warning(reason)
            self.dialog.post(ev.SaveFailed(stamp_s=self._now_s(), reason=reason))
            self._advance_scan()

    def _save(self, stop_index: int, frame: RGBDFrame, pose: SlamPose) -> None:
        """Color, depth and pose are captured: the view is written on the writer thread while the
        robot drives on to the next stop (the view enters the index only once complete)."""
        self._writes_pending += 1
        self._write_pool.submit(self._write_view, stop_index, frame, pose, self._object, self._writer)
        self._advance_scan()

    def _write_view(self, stop_index: int, frame: RGBDFrame, pose: SlamPose, obj, writer) -> None:
        """On the writer thread: refine the box, label and write the view, then report to the worker."""
        try:
            view_id = self._label_and_write(stop_index, frame, pose, obj, writer)
        except Exception as exc:  # noqa: BLE001 - a failed save is reported, the scan goes on
            log.exception("saving the view at stop %d failed", stop_index)
            self._put("written", (stop_index, None, frame.stamp_ns, f"stop {stop_index}: {exc}"))
            return
        self._put("written", (stop_index, view_id, frame.stamp_ns, None))

    def _on_written(self, stop_index: int, view_id: str | None, stamp_ns: int, reason: str | None) -> None:
        self._writes_pending -= 1
        if view_id is None:
            self.last_error = reason
            self.dialog.post(ev.SaveFailed(stamp_s=self._now_s(), reason=reason))
        else:
            self.views_saved.append(view_id)
            if self._on_view_saved is not None:
                self._on_view_saved(view_id, {"stop_index": stop_index, "stamp_ns": stamp_ns})
            self.dialog.post(ev.ViewSaved(stamp_s=stamp_ns / NS, view_id=view_id))
        if self._writes_pending == 0:
            held, self._held = self._held, []
            for event in held:
                self.dialog.post(event)

    def _post_after_writes(self, event) -> None:
        if self._writes_pending:
            self._holding = True
            self._held.append(event)
        else:
            self.dialog.post(event)

    def _label_and_write(self, stop_index: int, frame: RGBDFrame, pose: SlamPose, obj, writer) -> str:
        from labelbot.service.dataset.labeling import label_view
        T_world_camera = pose.T_world_camerabase @ self.settings.T_camerabase_camera
        refinement = None
        if self.settings.refine:
            from labelbot.service.geometry.refine import refine_for_view
            try:
                self._refiner, refined, refinement = refine_for_view(self._refiner, obj, frame, T_world_camera)
                obj = refined
            except Exception:  # noqa: BLE001 - a failed refinement falls back to the SLAM pose
                log.exception("refinement failed at stop %d; using the SLAM pose", stop_index)
        labels = label_view([obj], frame, T_world_camera, margin_m=self.settings.margin_m)
        view_id = writer.write_view(frame, T_world_camera, labels)
        log.info("saved view %s at stop %d (%s)", view_id, stop_index,
                 ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in writer.last_timings.items()))
        if refinement is not None:
            log.info("view %s box pose: %s%s (correction %.1f cm %.2f deg, fitness %s, rmse %s)", view_id,
                     refinement.used, f" ({refinement.reason})" if refinement.reason else "",
                     refinement.correction_m * 100, refinement.correction_deg, refinement.fitness,
                     refinement.rmse_m)
            try:
                oid = writer.objects[0].id if getattr(writer, "objects", None) else obj.id
                writer.record_refinement(oid, view_id, refinement.to_json(), T_world_camera)
            except Exception:  # noqa: BLE001 - the record is extra; the view is saved
                log.exception("could not record the refinement of view %s", view_id)
        self._publish_preview(frame, labels)
        return view_id

    def _advance_scan(self) -> None:
        """After a stop: drive to the next one, or tell the dialog the scan is over."""
        self._next_stop += 1
        stops = self._stops
        if self._next_stop > len(stops) or self.base is None:
            self._post_after_writes(ev.ScanFinished(stamp_s=self._now_s()))
            return
        goal = stops[self._next_stop - 1]
        goal = BaseGoal(goal_id=self._next_stop, x_m=goal.x_m, y_m=goal.y_m, yaw_rad=goal.yaw_rad)
        self._goal_sent = goal.goal_id
        self.base.send_goal(goal)

    def _do_StopBase(self, a) -> None:
        self._goal_sent = None
        self._pending_save = None
        if self.base is not None:
            self.base.cancel()

    def _do_SessionFinished(self, a) -> None:
        self._finish_session()

    def _do_Aborted(self, a) -> None:
        self.last_error = getattr(a, "reason", None) or self.last_error
        self._do_StopBase(a)
        self._finish_session()

    def _finish_session(self) -> None:
        if self._writer is not None:
            self._write_pool.submit(self._writer.close)  # after the views still being written
            self._writer = None
        self._held.clear()
        self._object = None
        self._samples.clear()
        self.last_check = None
        self._publish_state()

    # --- outputs ---------------------------------------------------------------------------------
    def _publish_preview(self, frame: RGBDFrame, labels) -> None:
        try:
            from labelbot.service.dataset.preview import draw_preview
            self._publish("preview", (frame.stamp_ns, draw_preview(frame.color_rgb, labels)))
        except Exception:  # noqa: BLE001 - a preview must never stop a scan
            log.exception("preview failed")

    def _publish_state(self) -> None:
        self._publish("dialog_state", self.status())

    @property
    def holding_for_write(self) -> bool:
        """True while the next halt or the end of the scan waits for a view still being written
        (until the released event is fully handled); a lockstep simulation holds its clock then."""
        return self._holding

    @property
    def goal_in_flight(self) -> int | None:
        """The id of the stop the base was last sent to and has not reached yet (None: no goal)."""
        return self._goal_sent

    def status(self) -> dict:
        """The service status (schema labelbot/status/v1 plus extra keys)."""
        snap = self.dialog.snapshot()
        name, owner, place = self._label or (None, None, None)
        points = snap.get("points") or {}
        names = sorted(points) if isinstance(points, dict) else list(points)
        return {
            "state": str(snap.get("state")),
            "object": name,
            "owner": owner,
            "place": place,
            "points": len(names),
            "point_names": names,
            "views_saved": len(self.views_saved),
            "view_ids": list(self.views_saved),
            "session": self.session_dir,
            "drivers": self.driver_status(),
            "stale_inputs": sorted(k for k, v in self._stale.items() if v),
            "prompt": self.prompt,
            "countdown": self.countdown,
            "last_error": self.last_error or snap.get("last_error"),
            "processed_stamp_ns": int(self.processed_stamp_ns),
            # for the robot's screen: the points (camera frame at labeling), the check, the fitted box
            "points_m": {k: [float(x) for x in v] for k, v in points.items()} if isinstance(points, dict) else {},
            "check": self.last_check,
            "box_camera": (self._object.details.get("cuboid_camera_at_label") if self._object is not None else None),
        }

    def driver_status(self) -> dict:
        """kind -> "alive" | "missing" | "in-process" | "stale" for every input the service needs."""
        alive = self.alive_drivers() if self.alive_drivers else None
        out = {}
        for kind, driver in (("camera", self.camera), ("hands", self.hands_driver or self.tracker),
                             ("speech", self.speech), ("slam", self.slam_driver), ("base", self.base)):
            if driver is None:
                continue
            remote = type(driver).__name__.startswith("Zenoh")
            if remote and alive is not None:
                state = "alive" if kind in alive else "missing"
            else:
                state = "in-process"
            if self._stale.get(kind):
                state = "stale"
            out[kind] = state
        return out
