"""Thin driver wrappers over :class:`SimWorld` that implement drivers/interfaces.py.

All drivers share one :class:`SimClock`. In lockstep mode the caller advances the clock
(``clock.advance(dt_s)``) and every due event of every started driver is delivered, in global
time order, from the caller's thread before ``advance`` returns; the world is stepped to each
event's time first. ``clock.run_realtime()`` instead advances it from a background thread
at wall-clock pace (for interactive use). Stamps are sim time in ns.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Generic, Self, TypedDict, TypeVar

import numpy as np

from labelbot.drivers.interfaces import Base, Camera, DriverError, HandTracker, Sink, Slam, Speech
from labelbot.drivers.sim.world import SimWorld
from labelbot.wire.types import BaseGoal, BaseState, CameraIntrinsics, HandsObservation, RGBDFrame, SlamPose, Utterance

M = TypeVar("M")


class SimClock:
    """Sim time shared by the world and its drivers."""

    def __init__(self, world: SimWorld, start_s: float = 0.0) -> None:
        self.world = world
        self.now_s = float(start_s)
        self._lock = threading.RLock()
        self._sources: list["_Periodic"] = []
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def lock(self) -> threading.RLock:
        return self._lock

    def _register(self, src: "_Periodic") -> None:
        with self._lock:
            if src not in self._sources:
                self._sources.append(src)

    def _unregister(self, src: "_Periodic") -> None:
        with self._lock:
            if src in self._sources:
                self._sources.remove(src)

    def advance(self, dt_s: float) -> float:
        """Move sim time forward by ``dt_s``, delivering every event that falls due; returns the new time."""
        if dt_s < 0 or not np.isfinite(dt_s):
            raise ValueError(f"clock.advance needs a finite dt_s >= 0, got {dt_s}")
        with self._lock:
            target = self.now_s + dt_s
            while True:
                due = [(s.next_s, i, s) for i, s in enumerate(self._sources) if s.next_s <= target + 1e-12]
                if not due:
                    break
                t, _, src = min(due, key=lambda d: (d[0], d[1]))
                self.now_s = max(self.now_s, t)
                self.world.step(self.now_s)
                src.fire(t)
            self.now_s = target
            self.world.step(target)
            return self.now_s

    def run_realtime(self, speed: float = 1.0, tick_s: float = 0.01) -> None:
        """Advance from a background thread at ``speed`` × wall-clock rate until :meth:`stop_realtime`."""
        if self._thread is not None:
            return
        self._stop.clear()

        def loop() -> None:
            last = time.monotonic()
            while not self._stop.wait(tick_s):
                now = time.monotonic()
                self.advance((now - last) * speed)
                last = now

        self._thread = threading.Thread(target=loop, name="sim-clock", daemon=True)
        self._thread.start()

    def stop_realtime(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None


class _Periodic:
    """An event source firing at ``k / rate_hz`` (plus ``offset_s``)."""

    def __init__(self, clock: SimClock, rate_hz: float, emit: Callable[[float], None], offset_s: float = 0.0) -> None:
        self.clock, self.rate_hz, self.emit, self.offset_s = clock, rate_hz, emit, offset_s
        k = np.ceil((clock.now_s - offset_s) * rate_hz - 1e-9)
        self.k = int(max(k, 0))

    @property
    def next_s(self) -> float:
        return self.k / self.rate_hz + self.offset_s

    def fire(self, t_s: float) -> None:
        self.k += 1
        self.emit(t_s)


class _SimDriver(Generic[M]):
    """Start/stop plumbing shared by the sim drivers (``M``: the message they deliver)."""

    kind: str           # declared only: each driver's interface (or class) gives its kind
    rate_hz: float = 10.0
    offset_s: float = 0.0

    def __init__(self, world: SimWorld, clock: SimClock) -> None:
        self.world, self.clock = world, clock
        self._src: _Periodic | None = None
        self._sink: Sink[M] | None = None

    def start(self, sink: Sink[M]) -> None:
        if self._src is not None:
            raise DriverError(f"sim {self.kind} driver already started")
        self._sink = sink
        self._src = _Periodic(self.clock, self.rate_hz, self._emit, self.offset_s)
        self.clock._register(self._src)

    def stop(self) -> None:
        if self._src is not None:
            self.clock._unregister(self._src)
            self._src = None

    def _emit(self, t_s: float) -> None:  # pragma: no cover - overridden
        raise NotImplementedError

    def _deliver(self, message: M) -> None:
        """To the sink (a driver fires only while started, so it has one)."""
        assert self._sink is not None, "a sim driver fires only while started"
        self._sink(message)


class SimCamera(_SimDriver[RGBDFrame], Camera):
    """RGB-D frames rendered at the scene's ``fps``.

    ``moving_fps``: while the base drives, render only this many frames a second (rendering is
    the simulation's cost, and the service uses no frames while the robot moves). None = always ``fps``.
    """

    def __init__(self, world: SimWorld, clock: SimClock, moving_fps: float | None = None) -> None:
        super().__init__(world, clock)
        self.rate_hz = world.scene.camera.fps
        self.moving_fps = moving_fps
        self.last_emit_s = -np.inf

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.world.intrinsics

    def _emit(self, t_s: float) -> None:
        if (self.moving_fps and self.world.base.moving(t_s)
                and t_s - self.last_emit_s < 1.0 / self.moving_fps - 1e-9):
            return
        self.last_emit_s = t_s
        self._deliver(self.world.render(t_s))


class SimHands(_SimDriver[HandsObservation]):
    """HandsObservation per camera frame (same stamps and seq), as a hand tracker would report."""

    kind = "hands"

    def __init__(self, world: SimWorld, clock: SimClock) -> None:
        super().__init__(world, clock)
        self.rate_hz = world.scene.camera.fps

    def _emit(self, t_s: float) -> None:
        self._deliver(self.world.hands(t_s))

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class SimHandTracker(HandTracker):
    """A HandTracker that ignores the pixels and reports the simulated person's hands at that stamp."""

    def __init__(self, world: SimWorld) -> None:
        self.world = world

    def detect(self, color_rgb: np.ndarray, stamp_ns: int, frame_seq: int = 0) -> HandsObservation:
        return self.world.hands(stamp_ns / 1e9)


class SimSpeech(_SimDriver[Utterance], Speech):
    """The person's utterances (partials and finals), polled at 20 Hz."""

    rate_hz = 20.0

    def _emit(self, t_s: float) -> None:
        for u in self.world.utterances(t_s):
            self._deliver(u)


class SimSlam(_SimDriver[SlamPose], Slam):
    """Camera-base poses at the SLAM rate, each delivered ``latency_s`` after its stamp."""

    def __init__(self, world: SimWorld, clock: SimClock) -> None:
        super().__init__(world, clock)
        self.rate_hz = world.scene.slam.rate_hz
        self.offset_s = world.scene.slam.latency_s

    def _emit(self, t_s: float) -> None:
        self._deliver(self.world.slam_pose(t_s))


class SimBase(_SimDriver[BaseState], Base):
    """Base state at 20 Hz; goals go to the simulated base at the clock's current time."""

    rate_hz = 20.0

    def _emit(self, t_s: float) -> None:
        self._deliver(self.world.base_state(t_s))

    def send_goal(self, goal: BaseGoal) -> None:
        with self.clock.lock:
            self.world.send_goal(goal, self.clock.now_s)

    def cancel(self) -> None:
        with self.clock.lock:
            self.world.cancel_goal(self.clock.now_s)


class SimDrivers(TypedDict):
    clock: SimClock
    camera: SimCamera
    hands: SimHands
    speech: SimSpeech
    slam: SimSlam
    base: SimBase


def make_sim_drivers(world: SimWorld, clock: SimClock | None = None, moving_fps: float | None = None) -> SimDrivers:
    """One of each sim driver on a shared clock: keys clock, camera, hands, speech, slam, base."""
    clock = clock or SimClock(world)
    return {"clock": clock, "camera": SimCamera(world, clock, moving_fps), "hands": SimHands(world, clock),
            "speech": SimSpeech(world, clock), "slam": SimSlam(world, clock), "base": SimBase(world, clock)}
