"""Drivers <-> zenoh, both ways, so the service only ever talks to the interfaces of interfaces.py.

* ``publish_driver(bus, driver)`` runs any source driver and publishes what it delivers on its role's
  key (camera -> color, depth, camera_info; hands -> hands JSON; speech -> utterance JSON;
  slam -> PoseStamped; base -> Odometry, and it executes goals / cancels received on base_goal).
  ``publish_hands(bus, tracker)`` runs a hand tracker over the camera's color key.
  Each publishing node declares the liveliness token ``alive/<kind>``.
* ``ZenohCamera``, ``ZenohHands``, ``ZenohSpeech``, ``ZenohSlam``, ``ZenohBase``: the same interfaces
  backed by subscribers. The camera reassembles color + depth + camera_info with equal stamps and
  delivers the latest complete frame only (a slow sink skips frames instead of queueing them).
"""
from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, Generic, TypeVar, cast

import numpy as np

from labelbot.drivers.hands import HandsWorker
from labelbot.drivers.hands_rate import HandsRate
from labelbot.drivers.interfaces import Base, Camera, Driver, DriverError, HandTracker, Sink, Slam, Speech
from labelbot.drivers.mobile_base import HaltDetector
from labelbot.wire import messages as msg
from labelbot.wire import navigation as nav
from labelbot.wire.bus import Bus, Declared, Received
from labelbot.wire.types import (
    BaseGoal,
    BaseState,
    CameraIntrinsics,
    EncodedColorFrame,
    HandsObservation,
    OdometrySample,
    RGBDFrame,
    SlamPose,
    Utterance,
)

log = logging.getLogger(__name__)

M = TypeVar("M")


def driver_kind(driver: object) -> str:
    """camera | hands | speech | slam | base for a driver instance."""
    for cls, kind in ((Camera, "camera"), (Speech, "speech"), (Slam, "slam"), (Base, "base")):
        if isinstance(driver, cls):
            return kind
    if getattr(driver, "kind", None) == "hands" and isinstance(driver, Driver):
        return "hands"
    raise TypeError(f"{type(driver).__name__} is not a camera, hands, speech, slam or base driver")


class Publication:
    """A running driver whose messages go to the bus; ``stop()`` stops the driver and the token."""

    def __init__(self, kind: str, stop_fn: Callable[[], None], handles: list[Declared]) -> None:
        self.kind = kind
        self.published = 0
        self.errors = 0
        self.dropped = 0        # frames a hands publication dropped (latest frame wins)
        self._stop_fn = stop_fn
        self._handles = handles
        self._stopped = False

    def stop(self) -> None:
        if self._stopped:
            return
        self._stopped = True
        try:
            self._stop_fn()
        finally:
            for h in self._handles:
                try:
                    h.undeclare()
                except Exception:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                    pass

    def __enter__(self) -> "Publication":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def guarded(self, send: Callable[[M], None]) -> Sink[M]:
        """A driver's sink: ``send`` counted as published, a message that cannot be encoded logged."""
        def sink(message: M) -> None:
            try:
                send(message)
                self.published += 1
            except msg.MessageError as exc:
                self.errors += 1
                log.warning("%s message not published: %s", self.kind, exc)
        return sink


def _send_camera(bus: Bus, frame: RGBDFrame) -> None:
    for role, payload in msg.camera_parts_to_cdr(frame):   # a camera's JPEG goes as it came
        bus.publish(role, payload)


def _goal_handler(driver: Base, ended: dict[int, str]) -> Callable[[Received], None]:
    """base_goal -> the base: a sample is a goal, a DELETE cancels; a new goal of an id that ended before
    (the next scan's stop 1 ...) clears that end, so its own end is reported again."""
    def on_goal(rec: Received) -> None:
        if rec.deleted:
            driver.cancel()
        else:
            goal = msg.base_goal_from_cdr(rec.payload, rec.attachment)
            ended.pop(goal.goal_id, None)
            driver.send_goal(goal)
    return on_goal


def _start_publishing(bus: Bus, driver: Driver[Any], pub: Publication,
                      send_base: Callable[[BaseState], None]) -> None:
    """Starts ``driver`` with the sink that publishes its kind's messages."""
    if isinstance(driver, Camera):
        driver.start(pub.guarded(lambda frame: _send_camera(bus, frame)))
    elif isinstance(driver, Speech):
        driver.start(pub.guarded(lambda u: bus.publish("speech", msg.utterance_to_json(u), msg.JSON)))
    elif isinstance(driver, Slam):
        driver.start(pub.guarded(lambda pose: bus.publish("slam_pose", msg.slam_pose_to_cdr(pose))))
    elif isinstance(driver, Base):
        driver.start(pub.guarded(send_base))
    else:   # a hands driver (driver_kind checked it): its messages are HandsObservations
        hands = cast(Driver[HandsObservation], driver)
        hands.start(pub.guarded(lambda obs: bus.publish("hands", msg.hands_to_json(obs), msg.JSON)))


def publish_driver(bus: Bus, driver: Driver[Any], alive_kind: str | None = None) -> Publication:
    """Starts ``driver`` with a sink that publishes each message; returns the running publication."""
    kind = driver_kind(driver)
    handles: list[Declared] = []
    pub = Publication(kind, driver.stop, handles)
    send_base, ended = _base_sender(bus)
    if isinstance(driver, Base):
        handles.append(bus.subscribe("base_goal", _goal_handler(driver, ended)))
    try:
        _start_publishing(bus, driver, pub, send_base)
    except BaseException:
        pub.stop()
        raise
    # declared last: a peer that sees the token also knows the goal subscription declared before it
    handles.append(bus.declare_alive(alive_kind or kind))
    return pub


def _base_sender(bus: Bus) -> tuple[Callable[[BaseState], None], dict[int, str]]:
    """A base's states as odometry, and each goal's end, once, as Nav2's action status (after the odometry of
    that time, so the service knows where the base stood); and the goal id -> status already sent (a new goal
    with that id clears it)."""
    ended: dict[int, str] = {}

    def send(state: BaseState) -> None:
        payload, att = msg.odometry_to_cdr(OdometrySample(state.stamp_ns, state.linear_mps,
                                                          state.angular_radps, goal_id=state.goal_id))
        bus.publish("base_odom", payload, attachment=att)
        gid, status = state.goal_id, state.goal_status
        if gid is not None and status in nav.GOAL_ENDED and ended.get(gid) != status:
            ended[gid] = status
            body, extra = nav.goal_status_to_cdr([nav.GoalStatus(gid, b"", status, state.stamp_ns, state.goal_reason)])
            bus.publish("base_goal_status", body, attachment=extra)
    return send, ended


def color_only_frame(stamp_ns: int, frame_id: str, color_rgb: np.ndarray | bytes, seq: int) -> RGBDFrame:
    """An RGBDFrame carrying only color (empty depth, nominal intrinsics) for the hand tracker; color
    given as a JPEG's bytes -> an EncodedColorFrame, decoded only if the tracker takes it."""
    if isinstance(color_rgb, bytes):
        w, h = msg.jpeg_size(color_rgb)         # MessageError: the decoder would not read its header
    else:
        h, w = color_rgb.shape[:2]
    intr = CameraIntrinsics.from_pinhole(w, h, float(w), float(w), (w - 1) / 2, (h - 1) / 2)
    empty = np.zeros((0, 0), np.uint16)
    if isinstance(color_rgb, bytes):
        return EncodedColorFrame(stamp_ns=stamp_ns, encoded=color_rgb, decode=msg.jpeg_to_rgb, depth_mm=empty,
                                 intrinsics=intr, frame_id=frame_id, seq=seq)
    return RGBDFrame(stamp_ns=stamp_ns, color_rgb=color_rgb, depth_mm=empty, intrinsics=intr, frame_id=frame_id,
                     seq=seq)


def publish_hands(bus: Bus, tracker: HandTracker, rate: HandsRate | None = None) -> Publication:
    """Runs ``tracker`` on the color images of the camera_color key (latest frame wins) and publishes hands.

    With a ``rate``, the service's dialog state (the dialog_state key) sets its phase: the model runs
    on every frame only where the dialog takes hand commands (drivers/hands_rate.py).
    """

    seq = [0]
    pub: Publication

    def drop() -> None:
        pub.dropped += 1

    def sink(obs: HandsObservation) -> None:
        bus.publish("hands", msg.hands_to_json(obs), msg.JSON)
        pub.published += 1

    worker = HandsWorker(tracker, sink, drop, rate=rate)

    def on_color(decoded: tuple[int, str, np.ndarray | bytes]) -> None:
        seq[0] += 1
        try:
            frame = color_only_frame(decoded[0], decoded[1], decoded[2], seq[0])
        except msg.MessageError as exc:
            log.warning("hands: a camera image dropped: %s", exc)
            return
        worker.submit(frame)

    def stop() -> None:
        worker.stop()
        tracker.close()

    handles: list[Declared] = []
    pub = Publication("hands", stop, handles)
    worker.start()
    if rate is not None:
        def on_state(state: dict[str, Any]) -> None:
            rate.set_phase(state["state"])
        handles.append(bus.subscribe("dialog_state", on_state, lambda r: msg.decode_json(r.payload, "dialog_state")))
    handles.append(bus.subscribe("camera_color", on_color, lambda r: msg.color_from_cdr(r.payload)))
    handles.append(bus.subscribe("camera_color_jpeg", on_color, lambda r: msg.jpeg_from_cdr(r.payload)))
    handles.append(bus.declare_alive("hands"))
    return pub


class _Subscribed(Generic[M]):
    """Shared start/stop of the subscriber-backed drivers (``M``: the message they deliver)."""

    role = ""
    remote = True       # fed by another process over the bus

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._subs: list[Declared] = []
        self._sink: Sink[M] | None = None
        self.received = 0

    def _decode(self, rec: Received) -> M:
        raise NotImplementedError

    def _deliver(self, value: M) -> None:
        sink = self._sink
        if sink is not None:
            self.received += 1
            sink(value)

    def start(self, sink: Sink[M]) -> None:
        if self._sink is not None:
            raise DriverError(f"{type(self).__name__} already started")
        self._sink = sink
        self._subs.append(self.bus.subscribe(self.role, self._deliver, self._decode))

    def stop(self) -> None:
        self._sink = None
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                pass
        self._subs.clear()


class ZenohSpeech(_Subscribed[Utterance], Speech):
    """Utterances from the speech key (utterance JSON or plain UTF-8 text)."""

    role = "speech"

    def _decode(self, rec: Received) -> Utterance:
        return msg.utterance_from_json(rec.payload)


class ZenohHands(_Subscribed[HandsObservation], Driver[HandsObservation]):
    """Hands observations from the hands key."""

    kind = "hands"
    role = "hands"

    def _decode(self, rec: Received) -> HandsObservation:
        return msg.hands_from_json(rec.payload)


class ZenohSlam(_Subscribed[SlamPose], Slam):
    """SLAM poses from the slam_pose key (PoseStamped, or PoseWithCovarianceStamped via ``msgtype``)."""

    role = "slam_pose"

    def __init__(self, bus: Bus, msgtype: str = msg.POSE_STAMPED) -> None:
        super().__init__(bus)
        self.msgtype = msgtype

    def _decode(self, rec: Received) -> SlamPose:
        return msg.slam_pose_from_cdr(rec.payload, self.msgtype)


class ZenohBase(_Subscribed[BaseState], Base):
    """Base states from the base_odom key (halt rule applied here); goals go out on base_goal.

    A goal's end comes from the base_goal_status key (``action_msgs/GoalStatusArray``, as Nav2's
    ``navigate_to_pose`` action reports it): each goal that ended (succeeded, canceled, aborted) is delivered
    once, as a BaseState like the last odometry's with its ``goal_id`` and ``goal_status``. A goal of labelbot's
    carries its id in the UUID; a goal Nav2 numbered itself (one bt_navigator made from ``/goal_pose``) is taken
    to be the last goal sent when it is the newest Nav2 accepted.
    """

    role = "base_odom"

    def __init__(self, bus: Bus, halt: HaltDetector | None = None) -> None:
        super().__init__(bus)
        self.halt = halt or HaltDetector()
        self._last: BaseState | None = None
        self._last_goal: int | None = None
        self._reported: set[tuple[bytes, str]] = set()

    def _decode(self, rec: Received) -> BaseState:
        state = self.halt.update(msg.odometry_from_cdr(rec.payload, rec.attachment))
        self._last = state
        return state

    def start(self, sink: Sink) -> None:
        super().start(sink)
        self._subs.append(self.bus.subscribe("base_goal_status", self._on_status,
                                             lambda r: nav.goal_status_from_cdr(r.payload, r.attachment)))

    def _on_status(self, statuses: list[nav.GoalStatus]) -> None:
        theirs = [s for s in statuses if s.goal_id is None]
        newest = max(theirs, key=lambda s: s.accepted_ns) if theirs else None
        for s in statuses:
            if s.status not in nav.GOAL_ENDED or (s.uuid, s.status) in self._reported:
                continue
            gid = s.goal_id if s.goal_id is not None else (self._last_goal if s is newest else None)
            if gid is None:
                continue
            self._reported.add((s.uuid, s.status))
            last = self._last
            self._deliver(BaseState(stamp_ns=last.stamp_ns if last else s.accepted_ns,
                                    linear_mps=last.linear_mps if last else 0.0,
                                    angular_radps=last.angular_radps if last else 0.0,
                                    halted=last.halted if last else False,
                                    halted_since_ns=last.halted_since_ns if last else None,
                                    goal_id=gid, goal_status=s.status, goal_reason=s.reason))

    def send_goal(self, goal: BaseGoal) -> None:
        payload, att = msg.base_goal_to_cdr(goal, time.time_ns())
        self._last_goal = goal.goal_id
        self._reported = {k for k in self._reported if k[0] != nav.goal_uuid(goal.goal_id)}   # a new goal, that id
        self.bus.publish("base_goal", payload, attachment=att)

    def cancel(self) -> None:
        self.bus.delete("base_goal")


class ZenohCamera(Camera):
    """RGB-D frames reassembled from color, depth and camera_info with equal stamps; latest only.

    ``start`` waits up to ``start_timeout_s`` for the first camera_info (so ``intrinsics`` is valid
    after it) and raises DriverError if none comes.
    """

    KEEP = 8  # stamps kept while waiting for the other parts
    remote = True       # fed by another process over the bus

    def __init__(self, bus: Bus, start_timeout_s: float = 5.0) -> None:
        self.bus = bus
        self.start_timeout_s = start_timeout_s
        self._parts: OrderedDict[int, dict[str, Any]] = OrderedDict()
        self._intrinsics: CameraIntrinsics | None = None
        self._cond = threading.Condition()
        self._pending: RGBDFrame | None = None
        self._subs: list[Declared] = []
        self._thread: threading.Thread | None = None
        self._running = False
        self._seq = 0
        self.delivered = 0
        self.skipped = 0

    @property
    def intrinsics(self) -> CameraIntrinsics:
        with self._cond:
            if self._intrinsics is None:
                raise DriverError(f"no camera_info received yet on {self.bus.keys.key('camera_info')}")
            return self._intrinsics

    def _on_part(self, part: str, decoded: tuple[int, str, Any]) -> None:
        stamp = decoded[0]
        with self._cond:
            if part == "info":
                self._intrinsics = decoded[2]
                self._cond.notify_all()
            slot = self._parts.setdefault(stamp, {})
            slot[part] = decoded
            while len(self._parts) > self.KEEP:
                self._parts.popitem(last=False)
            if len(slot) < 3:
                return
            del self._parts[stamp]
            for old in [s for s in self._parts if s < stamp]:
                del self._parts[old]  # older incomplete frames will never be newest again
        try:
            self._seq += 1
            frame = msg.rgbd_from_parts(slot["color"], slot["depth"], slot["info"][2], self._seq)
        except msg.MessageError as exc:
            log.warning("dropped camera frame %d: %s", stamp, exc)
            return
        with self._cond:
            if self._pending is not None:
                self.skipped += 1
            self._pending = frame
            self._cond.notify_all()

    def start(self, sink: Sink[RGBDFrame]) -> None:
        if self._running:
            raise DriverError("ZenohCamera already started")
        self._running = True
        b = self.bus
        self._subs = [
            b.subscribe("camera_info", lambda d: self._on_part("info", d), lambda r: msg.camera_info_from_cdr(r.payload)),
            b.subscribe("camera_depth", lambda d: self._on_part("depth", d), lambda r: msg.depth_from_cdr(r.payload)),
            b.subscribe("camera_color", lambda d: self._on_part("color", d), lambda r: msg.color_from_cdr(r.payload)),
            b.subscribe("camera_color_jpeg", lambda d: self._on_part("color", d), lambda r: msg.jpeg_from_cdr(r.payload)),
        ]
        with self._cond:
            got = self._cond.wait_for(lambda: self._intrinsics is not None, timeout=self.start_timeout_s)
        if not got:
            self.stop()
            raise DriverError(f"no camera_info on {b.keys.key('camera_info')} within {self.start_timeout_s:g} s "
                              "(is a camera driver publishing? `labelbot driver camera`)")
        self._thread = threading.Thread(target=self._run, args=(sink,), name="zenoh-camera", daemon=True)
        self._thread.start()

    def _run(self, sink: Sink[RGBDFrame]) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or not self._running)
                frame, self._pending = self._pending, None
                if not self._running or frame is None:
                    return
            try:
                sink(frame)
                self.delivered += 1
            except Exception:
                log.exception("camera sink failed on frame %d", frame.stamp_ns)

    def stop(self) -> None:
        with self._cond:
            self._running = False
            self._cond.notify_all()
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                pass
        self._subs.clear()
        t, self._thread = self._thread, None
        if t is not None and t is not threading.current_thread():
            t.join(timeout=5.0)
