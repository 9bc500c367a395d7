"""`labelbot demo`: the real service against a simulated robot world, over real zenoh sessions.

Two zenoh sessions on loopback: the *robot* session publishes the simulated camera, hands, speech,
SLAM and base exactly as real drivers would (`publish_driver`); the *service* session runs the same
:class:`ServiceNode` as `labelbot run`, with zenoh subscriber drivers.

Lockstep: the world's clock is advanced by this loop, and after each message a simulated driver
publishes, the loop waits until the service has handled it (dialog run, actions done). Goals and
the dialog state (which the simulated person reads, as a person reads the robot's display) are
applied between clock steps. So a run is deterministic for a seed, and as fast as rendering allows.
"""
from __future__ import annotations

import json
import logging
import math
import pathlib
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, NotRequired, Protocol, TypedDict, TypeVar

import numpy as np

from labelbot.drivers.interfaces import Base, Camera, Driver, Sink, Slam, Speech
from labelbot.drivers.sim.scene import Scene, SceneError  # noqa: F401 (the demo's errors, for its CLI)
from labelbot.service.dataset.atomic import atomic_write_json
from labelbot.service.demo.explain import check_outcome, outcome_text
from labelbot.service.demo.scan_report import scan_section
from labelbot.wire.instances import demo_robot_name
from labelbot.wire.navigation import grid_to_cdr
from labelbot.wire.types import (
    POINT_NAMES,
    BaseGoal,
    BaseState,
    CameraIntrinsics,
    HandsObservation,
    RGBDFrame,
    SlamPose,
    Utterance,
)

if TYPE_CHECKING:   # run_demo imports them when it runs (start-up cost)
    from labelbot.drivers.sim.drivers import SimClock, SimDrivers
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.drivers.zenoh_io import Publication
    from labelbot.service.adapters.node import ServiceNode
    from labelbot.service.config.sections import Config
    from labelbot.service.core.labeling_service import LabelingService
    from labelbot.wire.bus import Bus

M = TypeVar("M")
M_co = TypeVar("M_co", covariant=True)

log = logging.getLogger("labelbot.demo")

PHASES = {"idle": "name", "name": "name", "P0": "points", "P1": "points", "P2": "points", "P3": "points",
          "Aux1": "points", "Aux2": "points", "validate": "validate", "rejected": "validate", "give_up": "validate",
          "touch": "touch", "proposing": "proposal", "proposal": "proposal", "more": "start scan",
          "ready": "start scan", "scan": "scan", "save": "scan", "paused": "paused", "done": "done"}
KIND_OF = {"camera": "frame", "hands": "hands", "speech": "speech", "slam": "slam", "base": "base"}


def describe_scenes() -> list[str]:
    """One line per built-in scene: its name, stops and objects (``labelbot demo --list-scenes``)."""
    from labelbot.drivers.sim.scene import list_scenes  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    lines = []
    for name in list_scenes():
        sc = Scene.load(name)
        objs = ", ".join(o.name for o in sc.object_truths())
        lines.append(f"{name:<16} {len(sc.robot.stops)} stops; objects: {objs}")
    return lines


class DemoError(RuntimeError):
    """The demo could not complete; the message says which step and why."""


class NotTaught(DemoError):
    """The session ended with no object taught: the robot gave up on each (the 3° check rejected its points
    ``[dialog] max_rejections`` times); the message is the robot's reason, per object (``given_up``: name -> it).
    ``answers``: per object, the simulated person's answers to its proposals before it went to the six points
    (a benchmark counts a touch that ended so as not accepted on the first touch)."""

    def __init__(self, given_up: dict[str, str], answers: dict[str, list[dict[str, Any]]] | None = None) -> None:
        super().__init__("; ".join(f"the {name} was not taught: {why}" for name, why in given_up.items()))
        self.given_up = dict(given_up)
        self.answers = dict(answers or {})


class DemoEvent(TypedDict):
    """The dialog entered ``state`` at ``sim_s`` (simulated) / ``wall_s`` (monotonic wall clock);
    ``proposal_cpu_s``: the CPU the touch's proposal took, on the state after ``proposing``."""

    state: str
    sim_s: float
    wall_s: float
    proposal_cpu_s: NotRequired[float | None]


@dataclass
class DemoResult:
    out_dir: pathlib.Path
    session_dir: pathlib.Path | None
    report: dict[str, Any]
    text: str
    phases: dict[str, dict[str, float]]
    wall_s: float
    views: int
    sim_s: float
    events: list[DemoEvent] = field(default_factory=list)
    views_lost: int = 0                 # views of the scan that were not saved (failed saves)
    lost_reason: str | None = None      # the first failure
    recording: dict[str, Any] | None = None   # the bag's path, size and counts ([record] enabled)


class Lockstep:
    """The demo's :class:`~labelbot.service.core.pacer.Pacer`: what the service reports, and waits on it.

    The service's worker calls ``handled``, ``hold`` and the ``goal_*`` methods; the simulated base
    (through :class:`_Paced`) reports delivered goals and the robot's bus the published dialog
    state. The demo's loop waits on one condition for any of them, at most ``stall_s`` each time.
    """

    def __init__(self, stall_s: float) -> None:
        self.stall_s = stall_s
        self._cond = threading.Condition()
        self._done: dict[str, int] = {}       # inbox kind -> stamp of the newest fully handled message
        self._holding = False                 # a halt or the end of the scan waits for a write
        self._goal: int | None = None         # the stop the base was sent to and has not reached
        self._seen_state: str | None = None   # the dialog state the robot's bus saw last
        self.last_error: Callable[[], str | None] = lambda: None

    # --- the Pacer (the service's worker thread) --------------------------------------------------
    def handled(self, kind: str, stamp_ns: int) -> None:
        with self._cond:
            self._done[kind] = max(self._done.get(kind, 0), stamp_ns)
            self._cond.notify_all()

    def hold(self, holding: bool) -> None:
        with self._cond:
            self._holding = holding
            self._cond.notify_all()

    def goal_sent(self, goal_id: int) -> None:
        with self._cond:
            self._goal = goal_id
            self._cond.notify_all()

    def goal_reached(self, goal_id: int) -> None:
        self.goal_cancelled()

    def goal_cancelled(self) -> None:
        with self._cond:
            self._goal = None
            self._cond.notify_all()

    # --- the simulated robot's side ------------------------------------------------------------
    def base_commanded(self) -> None:
        """The simulated base took a goal or a cancel."""
        with self._cond:
            self._cond.notify_all()

    def state_published(self, state: str | None) -> None:
        with self._cond:
            self._seen_state = state
            self._cond.notify_all()

    # --- the demo's waits ---------------------------------------------------------------------
    def _wait(self, done: Callable[[], bool], failure: Callable[[], str]) -> None:
        deadline = time.monotonic() + self.stall_s
        with self._cond:
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DemoError(failure())
                self._cond.wait(min(left, 0.05))

    def wait_handled(self, kind: str, stamp_ns: int) -> None:
        key = KIND_OF[kind]
        self._wait(lambda: self._done.get(key, -1) >= stamp_ns,
                   lambda: f"the service did not handle the {kind} message of t={stamp_ns / 1e9:.3f} s "
                           f"within {self.stall_s:g} s (last error: {self.last_error()})")

    def wait_released(self) -> None:
        self._wait(lambda: not self._holding, lambda: "a view's write did not finish")

    def wait_goal_delivered(self, world: SimWorld) -> None:
        self._wait(lambda: self._goal is None or _world_goal(world) == self._goal,
                   lambda: f"goal {self._goal} did not reach the simulated base")

    def wait_state_published(self, current: Callable[[], str]) -> str:
        """Waits until the robot's bus has seen the dialog's current state; returns it."""
        state = current()

        def seen() -> bool:
            nonlocal state
            state = current()
            return self._seen_state == state
        self._wait(seen, lambda: f"the dialog state {state!r} was not published")
        return state


class _Source(Protocol[M_co]):
    """What pacing needs of a sim driver: start with a sink, stop."""

    def start(self, sink: Sink[M_co]) -> None: ...

    def stop(self) -> None: ...


class _Paced(Generic[M]):
    """Wraps a sim driver so that, after each message is published, the demo waits for the service.

    Each subclass below keeps the wrapped driver's interface (the zenoh publisher picks roles by
    interface) and so its ``kind``.
    """

    kind: str

    def __init__(self, driver: _Source[M], wait: Callable[[str, int], None],
                 throttle: Callable[[M], bool] | None = None, commanded: Callable[[], None] | None = None) -> None:
        self._driver, self._wait, self._throttle = driver, wait, throttle
        self._commanded = commanded or (lambda: None)

    def start(self, sink: Sink[M]) -> None:
        def paced(message: M) -> None:
            if self._throttle is not None and not self._throttle(message):
                return
            sink(message)
            self._wait(self.kind, int(getattr(message, "stamp_ns", 0)))
        self._driver.start(paced)

    def stop(self) -> None:
        self._driver.stop()

    # the rest of each interface goes straight to the wrapped driver
    @property
    def intrinsics(self) -> CameraIntrinsics:
        assert isinstance(self._driver, Camera), "only a paced camera has intrinsics"
        return self._driver.intrinsics

    def send_goal(self, goal: BaseGoal) -> None:
        assert isinstance(self._driver, Base), "only a paced base takes goals"
        self._driver.send_goal(goal)
        self._commanded()

    def cancel(self) -> None:
        assert isinstance(self._driver, Base), "only a paced base takes goals"
        self._driver.cancel()
        self._commanded()


class _PacedCamera(_Paced[RGBDFrame], Camera):
    pass


class _PacedSpeech(_Paced[Utterance], Speech):
    pass


class _PacedSlam(_Paced[SlamPose], Slam):
    pass


class _PacedBase(_Paced[BaseState], Base):
    pass


class _PacedHands(_Paced[HandsObservation], Driver[HandsObservation]):
    kind = "hands"


@dataclass
class _DemoWorld:
    """The simulated robot the demo drives: its scene, world, drivers and their clock."""

    scene: Scene
    world: SimWorld
    sim: SimDrivers
    stops_deg: list[list[float]] | None     # the scene's stops, for ``[scan] plan = "list"`` (else None)

    @property
    def clock(self) -> SimClock:
        return self.sim["clock"]


def _service_config(sc: Scene, robot: str, out: pathlib.Path, method: str, config: dict[str, Any] | None,
                    teach: str, plan: str) -> Config:
    """The service's config in the demo: zenoh drivers for every input, on a free loopback port."""
    from labelbot.service.config.loader import parse_config  # lazy: start-up cost (see run_demo)
    from labelbot.wire.bus import free_port  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)

    extra = dict(config or {})
    # a scan of known objects keeps its stops in the room (the robot's map of free space); the plan
    extra["scan"] = {"area_m": [0.0, 0.0, float(sc.room_size_m[0]), float(sc.room_size_m[1])],
                     **({} if plan == "list" else {"plan": plan}), **extra.get("scan", {})}
    return parse_config({
        "robot": {"name": robot},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
        "camera": {"driver": "zenoh"}, "hands": {"driver": "zenoh"}, "speech": {"driver": "zenoh"},
        "slam": {"driver": "zenoh", "stale_after_s": 1.0}, "base": {"driver": "zenoh"},
        "geometry": {"method": method}, "dataset": {"root": str(out)},
        "dialog": {"hold_s": float(sc.person.hold_s), "teach": teach}, **extra,
    }, "labelbot demo")


def run_demo(scene: str | pathlib.Path = "paper_workspace", seed: int = 0, out_dir: str | pathlib.Path = "demo-out",
             method: str = "default", overrides: dict[str, Any] | None = None, robot: str | None = None,
             progress: Callable[[str], None] | None = print, moving_fps: float = 2.0,
             max_sim_s: float = 600.0, stall_s: float = 30.0,
             on_ready: Callable[[tuple[str, ...]], None] | None = None,
             config: dict[str, Any] | None = None, teach: str = "touch", plan: str = "coverage",
             publish_map: bool = True) -> DemoResult:
    """Runs one labeling session in simulation and writes dataset, truth, report and contact sheet.

    ``on_ready(endpoints)`` is called once the service is up, before the simulated person starts
    (``labelbot demo --screen`` starts the screen there). ``config`` adds sections to the service's
    config (``{"ros2": {"enabled": True}}`` for ``labelbot demo --ros2``); ``plan`` its ``[scan] plan`` (list: the
    scene's stops); ``publish_map``: the robot's map server publishes the room's map (``_MapServer``)."""
    # imported here, not at the top: `labelbot demo --list-scenes` needs none of them (start-up cost)
    from labelbot.drivers.sim.drivers import (
        make_sim_drivers,  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    )
    from labelbot.drivers.sim.world import SimWorld  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    from labelbot.service.adapters.driver_factory import (
        build_drivers,  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    )
    from labelbot.service.adapters.node import (  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
        ServiceNode,
        settings_from_config,
    )
    from labelbot.wire import messages as msg  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    from labelbot.wire.bus import Bus  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)

    say = progress or (lambda text: None)
    robot = robot or demo_robot_name()
    wall0 = time.monotonic()
    out = pathlib.Path(out_dir).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    sc = Scene.load(scene, overrides)
    world = SimWorld(sc, seed)
    demo = _DemoWorld(sc, world, make_sim_drivers(world, moving_fps=moving_fps),
                      [[float(x), float(y), float(yaw)] for x, y, yaw in sc.robot.stops] if plan == "list" else None)
    cfg = _service_config(sc, robot, out, method, config, teach, plan)
    settings = settings_from_config(cfg, stops=demo.stops_deg)
    clock = demo.clock
    sim_ns = lambda: int(round(clock.now_s * 1e9))  # noqa: E731
    lockstep = Lockstep(stall_s)
    events: list[DemoEvent] = []
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0) as robot_bus:
        service_bus.advertise("demo")

        def on_state(body: dict[str, Any]) -> None:
            lockstep.state_published(body.get("state"))

        robot_bus.subscribe("dialog_state", on_state, lambda r: msg.decode_json(r.payload, "dialog_state"))
        drivers = build_drivers(cfg, service_bus)
        # the simulated camera's first frame builds the renderer's scene: on a loaded 2-core machine
        # that can take longer than a real camera's start-up allowance
        drivers["camera"].start_timeout_s = 60.0
        node = ServiceNode(cfg, service_bus, drivers, settings, clock=sim_ns, pacer=lockstep,
                           record_stops=demo.stops_deg)
        lockstep.last_error = lambda: node.service.board.last_error
        session = _Session(demo, node, lockstep, service_bus, robot_bus, out, stall_s, publish_map)
        banner = (f"labelbot demo: scene '{sc.name}', seed {seed}, method {method}, teach by {teach}; "
                  f"service on {', '.join(service_bus.endpoints)} (try `labelbot ctl status --robot {robot}`)")
        session.run(events, say, max_sim_s, on_ready, banner)
    return _results(demo, node, session, events, out, seed, method, wall0, teach)


class _Session:
    """One run of the service against the simulated robot: publishing, start-up, the lockstep loop."""

    def __init__(self, demo: _DemoWorld, node: ServiceNode, lockstep: Lockstep, service_bus: Bus, robot_bus: Bus,
                 out: pathlib.Path, stall_s: float, publish_map: bool = True) -> None:
        self.demo, self.node, self.lockstep = demo, node, lockstep
        self.map_server = _MapServer(robot_bus, demo.world, publish_map)
        self.service_bus, self.robot_bus = service_bus, robot_bus
        self.out, self.stall_s = out, stall_s
        self.pacing = threading.Event()
        self.published = 0          # corrected trajectories published (each relabels a session)
        self.result: _LoopResult | None = None

    def run(self, events: list[DemoEvent], say: Callable[[str], None], max_sim_s: float,
            on_ready: Callable[[tuple[str, ...]], None] | None, banner: str) -> None:
        """Publishes the simulated drivers, starts the service and runs the session to its end."""
        from labelbot.drivers.zenoh_io import publish_driver  # lazy: start-up cost (see run_demo)
        node, demo, sim = self.node, self.demo, self.demo.sim
        camera = sim["camera"]

        def same_frame(obs: HandsObservation) -> bool:
            # hands come with the frames' stamps: while a frame is skipped, so are its hands
            return abs(obs.stamp_ns / 1e9 - camera.last_emit_s) < 1e-9

        wait, commanded = self._wait_for, self.lockstep.base_commanded
        paced: tuple[Driver[Any], ...] = (
            _PacedSlam(sim["slam"], wait, None, commanded), _PacedBase(sim["base"], wait, None, commanded),
            _PacedSpeech(sim["speech"], wait, None, commanded), _PacedCamera(camera, wait, None, commanded),
            _PacedHands(sim["hands"], wait, same_frame, commanded))
        pubs: list[Publication] = []
        try:
            for driver in paced:
                pubs.append(publish_driver(self.robot_bus, driver))
            dt = 1.0 / demo.scene.camera.fps
            self._start_service(dt)
            if on_ready is not None:
                on_ready(tuple(self.service_bus.endpoints))
            self.pacing.set()
            say(banner)
            self.map_server(demo.clock.now_s)
            self.result = _loop(node, self.lockstep, demo.world, demo.clock, dt, events, say, max_sim_s,
                                self._on_done, self.map_server)
            if self.published and not node.relabel.wait_idle(self.published, max(120.0, 4 * self.stall_s)):
                raise DemoError("the relabel from the corrected trajectory did not finish")
            completion = node.service.completion      # the sessions follow the map (its boxes moved too)
            if completion is not None and not completion.wait_idle(completion.request(), max(120.0, 4 * self.stall_s)):
                raise DemoError("the dataset's completion from the object map did not finish")
        finally:
            self.pacing.clear()
            for p in pubs:
                try:
                    p.stop()
                except Exception:  # noqa: BLE001
                    log.exception("stopping a sim publication failed")
            node.stop()

    def _wait_for(self, kind: str, stamp_ns: int) -> None:
        if self.pacing.is_set():
            self.lockstep.wait_handled(kind, stamp_ns)

    def _start_service(self, dt: float) -> None:
        """Starts the node on a thread while the clock runs (its camera waits for the first camera_info)."""
        start_error: list[BaseException] = []

        def start_node() -> None:
            try:
                self.node.start()
            except BaseException as exc:  # noqa: BLE001 - reported by the demo below
                start_error.append(exc)

        starter = threading.Thread(target=start_node, name="service-start", daemon=True)
        starter.start()
        t_wait = time.monotonic() + 90.0
        while starter.is_alive():  # the camera subscriber waits for the first camera_info
            self.demo.clock.advance(dt)
            time.sleep(0.05)
            if time.monotonic() > t_wait:
                raise DemoError("the service did not start within 90 s")
        if start_error:
            raise DemoError(f"the service did not start: {start_error[0]}")
        for kind in ("camera", "hands", "speech", "slam", "base"):
            if not self.service_bus.wait_alive(kind, 5.0):
                raise DemoError(f"the simulated {kind} driver is not alive on the bus")

    def _on_done(self, session_dir: str) -> None:
        """A session is done: the simulated SLAM publishes its corrected trajectory (relabel live)."""
        from labelbot.service.demo.corrections import (
            publish_corrected,  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
        )
        if self.node.relabel is not None and publish_corrected(self.robot_bus, self.demo.world, self.demo.clock.now_s,
                                                               session_dir, self.out, self.stall_s):
            self.published += 1


def _results(demo: _DemoWorld, node: ServiceNode, session: _Session, events: list[DemoEvent],
             out: pathlib.Path, seed: int, method: str, wall0: float, teach: str) -> DemoResult:
    """The truth, the report and the contact sheet of a finished run."""
    from labelbot.service.demo.report import (  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
        contact_sheet,
        write_report,
    )
    world, clock, result = demo.world, demo.clock, session.result
    assert result is not None, "the session ran to its end"
    session_dir = pathlib.Path(node.service.board.session_dir) if node.service.board.session_dir else None
    phases = _phases(events, clock.now_s, time.monotonic() - wall0)
    if session_dir is None and result["given_up"]:
        raise NotTaught(result["given_up"], result["given_up_answers"])
    if session_dir is None:
        raise DemoError(f"no dataset was written (dialog ended in {result['state']}; "
                        f"last error: {node.service.board.last_error})")
    sessions = [pathlib.Path(p) for p in result["sessions"]] or [session_dir]
    truth = _truth(world, sessions, result)
    atomic_write_json(out / "sim_truth.json", truth)
    for folder in sessions:
        shutil.copyfile(out / "sim_truth.json", folder / "sim_truth.json")
    sc = demo.scene
    one = len(sessions) == 1 and sc.person.teach
    report = _evaluate(sessions, session_dir, truth, None if one else list(sc.person.targets), session.published)
    report["scan"] = scan_section(world, sessions, truth, _scan_travel(world, events, clock.now_s))
    timings = node.service.halt_timings
    report.update({"scene": sc.name, "seed": seed, "method": method, "teach": teach,
                   "not_taught": dict(result["given_up"]), "not_taught_answers": dict(result["given_up_answers"]),
                   "checks_failed": result["rejections"], "checks": result["checks"], "sim_s": round(clock.now_s, 2),
                   "halt_wait_s": {k: {"mean": float(np.mean([t[k] for t in timings])) if timings else None,
                                       "max": max((t[k] for t in timings), default=None)}
                                   for k in ("settle_s", "capture_s")} | {"n": len(timings)}})
    wall = time.monotonic() - wall0
    phases["total"] = {"sim_s": round(clock.now_s, 2), "wall_s": round(wall, 2)}
    text = write_report(report, out, phases)
    contact_sheet(session_dir, out / "contact_sheet.jpg")
    scan = node.service.scan_summary or {}
    failures = list(scan.get("failures") or [])
    recording = node.recorder.stats() if node.recorder is not None else None
    return DemoResult(out, session_dir, report, text, phases, wall, len(node.service.board.views_saved),
                      clock.now_s, events, len(failures), failures[0] if failures else None, recording)


def _evaluate(sessions: list[pathlib.Path], session_dir: pathlib.Path, truth: dict[str, Any], targets: list[str] | None,
              published: int) -> dict[str, Any]:
    """The report: its first table of the labels on disk (after the final refit and the relabel), the
    scan's own labels (the first revision's files) after it, view by view, named so, and each
    session's revisions. ``targets``: the person's targets of a room of several sessions (None: one
    teaching session)."""
    from labelbot.service.demo.corrections import (  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
        compare,
        revisions_of,
    )
    from labelbot.service.demo.report import (  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
        evaluate_session,
        evaluate_sessions,
        session_targets,
    )

    def evaluate(original: bool) -> dict[str, Any]:
        if targets is None:
            return evaluate_session(session_dir, truth, original)
        return evaluate_sessions(sessions, truth, session_targets(sessions, targets), original)
    report = evaluate(original=False)
    report["revisions"] = revisions_of(sessions)
    if any(report["revisions"].values()):
        scan_labels = evaluate(original=True)
        report["scan_labels"] = {"objects": scan_labels["objects"]}
        report["relabel"] = compare(scan_labels, report, published)
    return report


class _LoopResult(TypedDict):
    state: str
    rejections: int
    checks: list[dict[str, Any]]
    label_t: float | None
    sessions: list[str]
    labels: dict[str, dict[str, Any]]
    touched: dict[str, dict[str, list[float]]]
    given_up: dict[str, str]     # target -> why the robot gave up on it (nothing saved for it)
    given_up_answers: dict[str, list[dict[str, Any]]]   # target -> the person's answers to its proposals


def _loop(node: ServiceNode, lockstep: Lockstep, world: SimWorld, clock: SimClock, dt: float,
          events: list[DemoEvent], say: Callable[[str], None], max_sim_s: float,
          on_done: Callable[[str], None] | None = None,
          on_step: Callable[[float], None] | None = None) -> _LoopResult:
    """Advances the world until the session is done; returns what happened."""
    service = node.service
    last_state: str | None = None
    checks: list[dict[str, Any]] = []       # each round's 3° check, explained (service/demo/explain.py)
    label_t: float | None = None
    labels: dict[str, dict[str, Any]] = {}
    touched: dict[str, dict[str, list[float]]] = {}   # target -> point -> where the fingertip touched
    sessions: list[str] = []
    given_up: dict[str, str] = {}
    given_up_answers: dict[str, list[dict[str, Any]]] = {}
    while clock.now_s < max_sim_s:
        # a halt that waits for the previous view's write: the robot stands, and so does the
        # simulated clock (else wall-clock speed would decide when it drives on); the goal sent
        # once the write is done reaches the base at the same simulated time
        lockstep.wait_released()
        lockstep.wait_goal_delivered(world)
        clock.advance(dt)
        if on_step is not None:
            on_step(clock.now_s)
        lockstep.wait_goal_delivered(world)   # goals the service sent while the clock was locked reach the base now
        state = lockstep.wait_state_published(lambda: str(service.dialog.state))
        if state == last_state:
            continue
        next_target = state == "idle" and world.person.state == "done" and (world.targets_left > 0
                                                                             or world.scan_known_next)
        if next_target and world.targets_left > 0:
            _bring_robot(world, clock, dt, lockstep, on_step)
        if last_state is not None and (last_state in POINT_NAMES or last_state == "touch") \
                and world.person.contact_world is not None:   # the touch that was confirmed
            touched.setdefault(world.target.name, {})[last_state] = np.asarray(world.person.contact_world).tolist()
        if state == "give_up":      # the 3° check rejected max_rejections rounds: nothing saved for this target
            given_up[world.target.name] = str(service.dialog.last_error)
            given_up_answers[world.target.name] = list(world.person.answers)
        elif state in ("ready", "more") and last_state != "give_up":   # a target taught
            label_t = clock.now_s if label_t is None else label_t
            _note_label(labels, world, clock.now_s, touched)
        if state == "proposal":        # the person looks at the box the screen shows
            world.person.see_proposal((service.touch.shown or {}).get("box_2d_px"))
        world.set_dialog_state(state, clock.now_s)
        events.append({"state": state, "sim_s": clock.now_s, "wall_s": time.monotonic()})
        if state in ("proposal", "P0", "touch") and last_state == "proposing":   # touch: a second one asked
            events[-1]["proposal_cpu_s"] = service.touch.last_cpu_s
        say(f"  [{clock.now_s:6.1f} s] {state:<9} {service.board.prompt}")
        if state in ("rejected", "give_up", "ready"):          # the 3° check, explained (service/demo/explain.py)
            checks.append(_explained_check(service, world, touched.get(world.target.name, {}), checks, clock.now_s))
            say(f"              {outcome_text(checks[-1])}")
        if state == "done" and service.board.session_dir:
            sessions.append(service.board.session_dir)
            if on_done is not None:
                on_done(service.board.session_dir)
            if world.targets_left > 0 or world.scan_known_next:   # the person goes on (next object, known scan)
                last_state = state
                continue
        if _session_over(state, last_state, next_target, bool(service.board.views_saved)):
            break
        last_state = state
    else:
        raise DemoError(f"the session did not finish within {max_sim_s:g} s of simulated time "
                        f"(state {service.dialog.state}, last error {service.board.last_error})")
    return {"state": str(service.dialog.state), "rejections": sum(not c["accepted"] for c in checks),
            "checks": checks, "label_t": label_t, "sessions": sessions, "labels": labels, "touched": touched,
            "given_up": given_up, "given_up_answers": given_up_answers}


def _note_label(labels: dict[str, dict[str, Any]], world: SimWorld, now_s: float,
                touched: dict[str, dict[str, list[float]]]) -> None:
    """The truth of the target just taught, its pointing and the person's answers (once per target)."""
    if world.target.name not in labels:
        labels[world.target.name] = dict(_label_truth(world, now_s),
                                         touched_points_world=dict(touched.get(world.target.name, {})),
                                         answers=list(world.person.answers),
                                         touch=None if world.person.touch is None else world.person.touch.where)


def _session_over(state: str, last_state: str | None, next_target: bool, views_saved: bool) -> bool:
    """The session is finished (done), was aborted in its scan, or ended with its object given up."""
    return state == "done" or (state == "idle" and not next_target
                               and (views_saved or last_state in ("ready", "more", "scan", "save", "give_up")))


class _MapServer:
    """The simulated robot's map server: the room's map on the map key, every 10 s of simulated time (none when
    ``enabled`` is false: ``labelbot demo --no-map``)."""

    def __init__(self, bus: Bus, world: SimWorld, enabled: bool = True) -> None:
        self.bus, self.world, self.next_s, self.enabled = bus, world, 0.0, enabled

    def __call__(self, t_s: float) -> None:
        if self.enabled and t_s >= self.next_s:
            self.bus.publish("map", grid_to_cdr(self.world.room_map(t_s)))
            self.next_s = t_s + 10.0


def _scan_travel(world: SimWorld, events: list[DemoEvent], end_s: float) -> dict[str, Any]:
    """The base's travel during the scans that reached ``done``, each from entering ``scan`` to ``done``
    (drives between them, e.g. an operator's goal to the next object, are not counted)."""
    windows: list[tuple[float, float]] = []
    start: float | None = None
    for e in events:
        if e["state"] in ("scan", "save", "paused"):
            start = e["sim_s"] if start is None else start
        elif start is not None:
            if e["state"] == "done":
                windows.append((start, e["sim_s"]))
            start = None
    b = world.base
    per = [{"driven_m": round(b.driven_m(t1) - b.driven_m(t0), 3),
            "turned_deg": round(math.degrees(b.turned_rad(t1) - b.turned_rad(t0)), 1), "scan_s": round(t1 - t0, 2)}
           for t0, t1 in windows]
    return {"driven_m": round(sum(w["driven_m"] for w in per), 3), "turned_deg": round(sum(w["turned_deg"] for w in per), 1),
            "scan_s": round(sum(w["scan_s"] for w in per), 2), "scans": per, "driven_total_m": round(b.driven_m(end_s), 3)}


def _bring_robot(world: SimWorld, clock: SimClock, dt: float, lockstep: Lockstep,
                 on_step: Callable[[float], None] | None) -> None:
    """Before the next target is taught: an operator's goal brings the robot where the scene says it is taught
    from (``[person] teach_from``; the service has no goal then and ignores the drive)."""
    spec = world.scene.person.teach_from
    k = world.taught                      # the next target's index; teach_from holds targets[1:]
    if not 0 < k <= len(spec):
        return
    x, y, yaw_deg = spec[k - 1]
    world.send_goal(BaseGoal(900 + k, x, y, math.radians(yaw_deg)), clock.now_s)
    give_up = clock.now_s + 120.0
    while not world.base_state(clock.now_s).halted or world.base.moving(clock.now_s):
        lockstep.wait_released()
        clock.advance(dt)
        if on_step is not None:
            on_step(clock.now_s)
        if clock.now_s > give_up:
            raise DemoError(f"the robot did not reach the teaching pose of target {k + 1} ({x}, {y})")


def _explained_check(service: LabelingService, world: SimWorld, touched: dict[str, list[float]],
                     before: list[dict[str, Any]], t_s: float) -> dict[str, Any]:
    """The newest 3° check with the simulation's why (the points as measured and as the person touched
    them, against the true edge; the scene's deliberate mistake, in the round it was made)."""
    person = world.person
    made = person.mistake_made and not any(c.get("mistake") for c in before)
    status = service.status()
    return check_outcome(status.get("check"), touched, person.features, person.spec.mistake if made else None,
                         status.get("points_m"), world.T_world_camera_true(t_s))


def _label_truth(world: SimWorld, t_s: float) -> dict[str, Any]:
    """The true camera and feature points of the target being labeled at ``t_s``."""
    truth = world.truth(t_s)
    return {"t_s": t_s, "T_world_camera": np.asarray(truth["T_world_camera"]).tolist(),
            "feature_points_world": {k: np.asarray(v).tolist() for k, v in truth["feature_points_world"].items()}}


def _world_goal(world: SimWorld) -> int | None:
    goals = world.base.goals
    return goals[-1][1].goal_id if goals else None


def _phases(events: list[DemoEvent], end_sim_s: float, wall_total_s: float) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for i, e in enumerate(events):
        nxt = events[i + 1] if i + 1 < len(events) else None
        sim = (nxt["sim_s"] if nxt else end_sim_s) - e["sim_s"]
        wall = (nxt["wall_s"] - e["wall_s"]) if nxt else 0.0
        phase = PHASES.get(e["state"], e["state"])
        if phase == "done":
            continue
        p = out.setdefault(phase, {"sim_s": 0.0, "wall_s": 0.0})
        p["sim_s"] = round(p["sim_s"] + sim, 2)
        p["wall_s"] = round(p["wall_s"] + wall, 2)
    return out


def _truth(world: SimWorld, sessions: list[pathlib.Path], result: _LoopResult) -> dict[str, Any]:
    """sim_truth.json: the true objects, the true camera of every saved view (with each object's true
    visibility from the renderer's object ids), and of the labeling."""
    t_label = result.get("label_t") or 0.0
    truth = world.truth(t_label)
    views = []
    for folder in sessions:
        index = json.loads((folder / "dataset.json").read_text())
        for v in index["views"]:
            t = int(v["stamp_ns"]) / 1e9
            instances = world.instance_image(t)
            seen = world.object_visibility(t, instances)
            views.append({"id": v["id"], "session": folder.name, "stamp_ns": int(v["stamp_ns"]),
                          "T_world_camera": world.T_world_camera_true(t).tolist(),
                          "objects": [{"name": o.name, "visibility": round(f, 4)}
                                      for o, f in zip(world.objects, seen)],
                          "instances": _write_truth_instances(folder, v["id"], instances)})
    return {
        "format": "labelbot-sim-truth", "version": 1,
        "scene": world.scene.name, "seed": world.seed, "target": truth["target"],
        "instance_ids": "views[].instances: a PNG per view, relative to the view's session folder; "
                        "0 = no object (room, person, nothing), i + 1 = objects[i]",
        "objects": [{"name": o["name"], "shape": o["shape"], "T_world_object": np.asarray(o["T_world_object"]).tolist(),
                     "dimensions_m": np.asarray(o["dimensions_m"]).tolist()} for o in truth["objects"]],
        "views": views,
        "label": {"t_s": t_label, "T_world_camera": np.asarray(truth["T_world_camera"]).tolist(),
                  "feature_points_world": {k: np.asarray(v).tolist() for k, v in truth["feature_points_world"].items()},
                  # where the fingertip touched when each point was confirmed (the person's own error included)
                  "touched_points_world": (result.get("touched") or {}).get(truth["target"], {})},
        # per taught target (several in a room): its own labeling camera and feature points
        "labels": result.get("labels") or {},
    }


TRUTH_INSTANCES = "sim_truth_instances"   # in a session folder: the renderer's instance PNG per view


def _write_truth_instances(session: pathlib.Path, view_id: str, instances: np.ndarray) -> str:
    """Writes the true instance image of a view into its session folder; returns its relative path."""
    import cv2  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)

    from labelbot.service.dataset.atomic import (
        atomic_write_bytes,  # lazy: start-up cost (`labelbot demo --list-scenes` needs none of it)
    )
    rel = f"{TRUTH_INSTANCES}/{view_id}.png"
    ok, buf = cv2.imencode(".png", instances, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise DemoError(f"could not encode the true instance image of view {view_id}")
    (session / TRUTH_INSTANCES).mkdir(exist_ok=True)
    atomic_write_bytes(session / rel, buf.tobytes())
    return rel
