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
import pathlib
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from labelbot.drivers.interfaces import Base, Camera, Driver, Slam, Speech
from labelbot.drivers.sim.scene import SceneError  # noqa: F401 (the demo's errors, for its CLI)
from labelbot.service.dataset.atomic import atomic_write_json
from labelbot.wire.types import POINT_NAMES

log = logging.getLogger("labelbot.demo")

PHASES = {"idle": "name", "name": "name", "P0": "points", "P1": "points", "P2": "points", "P3": "points",
          "Aux1": "points", "Aux2": "points", "validate": "validate", "rejected": "validate",
          "touch": "touch", "proposing": "proposal", "proposal": "proposal", "more": "start scan",
          "ready": "start scan", "scan": "scan", "save": "scan", "paused": "paused", "done": "done"}
KIND_OF = {"camera": "frame", "hands": "hands", "speech": "speech", "slam": "slam", "base": "base"}


def describe_scenes() -> list[str]:
    """One line per built-in scene: its name, stops and objects (``labelbot demo --list-scenes``)."""
    from labelbot.drivers.sim.scene import Scene, list_scenes
    lines = []
    for name in list_scenes():
        sc = Scene.load(name)
        objs = ", ".join(o.name for o in sc.object_truths())
        lines.append(f"{name:<16} {len(sc.robot.stops)} stops; objects: {objs}")
    return lines


class DemoError(RuntimeError):
    """The demo could not complete; the message says which step and why."""


@dataclass
class DemoResult:
    out_dir: pathlib.Path
    session_dir: pathlib.Path | None
    report: dict
    text: str
    phases: dict
    wall_s: float
    views: int
    sim_s: float
    events: list = field(default_factory=list)
    views_lost: int = 0                 # views of the scan that were not saved (failed saves)
    lost_reason: str | None = None      # the first failure
    recording: dict | None = None       # the bag's path, size and counts ([record] enabled)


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

    def wait_goal_delivered(self, world) -> None:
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


class _Paced:
    """Wraps a sim driver so that, after each message is published, the demo waits for the service.

    It keeps the wrapped driver's interface (the zenoh publisher picks roles by interface).
    """

    def __init__(self, driver: Driver, kind: str, wait: Callable[[str, int], None], throttle=None,
                 commanded: Callable[[], None] | None = None):
        self._driver, self._kind, self._wait, self._throttle = driver, kind, wait, throttle
        self._commanded = commanded or (lambda: None)

    def start(self, sink) -> None:
        def paced(message) -> None:
            if self._throttle is not None and not self._throttle(message):
                return
            sink(message)
            self._wait(self._kind, int(getattr(message, "stamp_ns", 0)))
        self._driver.start(paced)

    def stop(self) -> None:
        self._driver.stop()

    # the rest of each interface goes straight to the wrapped driver
    @property
    def intrinsics(self):
        return self._driver.intrinsics

    def send_goal(self, goal) -> None:
        self._driver.send_goal(goal)
        self._commanded()

    def cancel(self) -> None:
        self._driver.cancel()
        self._commanded()


def _paced_class(kind: str):
    base = {"camera": Camera, "speech": Speech, "slam": Slam, "base": Base}.get(kind)
    if base is None:
        return type("PacedHands", (_Paced, Driver), {"kind": "hands"})
    return type(f"Paced{kind.title()}", (_Paced, base), {})


def _make_paced(driver, kind: str, wait, throttle=None, commanded=None):
    return _paced_class(kind)(driver, kind, wait, throttle, commanded)


def run_demo(scene: str | pathlib.Path = "paper_workspace", seed: int = 0, out_dir: str | pathlib.Path = "demo-out",
             method: str = "default", overrides: dict | None = None, robot: str = "robot",
             progress: Callable[[str], None] | None = print, moving_fps: float = 2.0,
             max_sim_s: float = 600.0, stall_s: float = 30.0,
             on_ready: Callable[[tuple[str, ...]], None] | None = None,
             config: dict | None = None, teach: str = "touch") -> DemoResult:
    """Runs one labeling session in simulation and writes dataset, truth, report and contact sheet.

    ``on_ready(endpoints)`` is called once the service is up, before the simulated person starts
    (``labelbot demo --screen`` starts the screen there). ``config`` adds sections to the service's
    config (``{"ros2": {"enabled": True}}`` for ``labelbot demo --ros2``)."""
    from labelbot.drivers.sim.drivers import make_sim_drivers
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.drivers.zenoh_io import publish_driver
    from labelbot.service.adapters.driver_factory import build_drivers
    from labelbot.service.adapters.node import ServiceNode, settings_from_config
    from labelbot.service.config.loader import parse_config
    from labelbot.service.demo.report import contact_sheet, write_report
    from labelbot.wire import messages as msg
    from labelbot.wire.bus import Bus, free_port

    say = progress or (lambda text: None)
    wall0 = time.monotonic()
    out = pathlib.Path(out_dir).expanduser()
    out.mkdir(parents=True, exist_ok=True)
    sc = Scene.load(scene, overrides)
    world = SimWorld(sc, seed)
    sim = make_sim_drivers(world, moving_fps=moving_fps)
    clock = sim["clock"]
    stops_deg = [[float(x), float(y), float(yaw)] for x, y, yaw in sc.robot.stops]
    hold_s = float(sc.person.hold_s)
    extra = dict(config or {})
    # a scan of known objects keeps its stops in the room (the robot's map of free space)
    extra["scan"] = {"area_m": [0.0, 0.0, float(sc.room_size_m[0]), float(sc.room_size_m[1])], **extra.get("scan", {})}
    cfg = parse_config({
        "robot": {"name": robot},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
        "camera": {"driver": "zenoh"}, "hands": {"driver": "zenoh"}, "speech": {"driver": "zenoh"},
        "slam": {"driver": "zenoh", "stale_after_s": 1.0}, "base": {"driver": "zenoh"},
        "geometry": {"method": method}, "dataset": {"root": str(out)},
        "dialog": {"hold_s": hold_s, "teach": teach}, **extra,
    }, "labelbot demo")
    settings = settings_from_config(cfg, stops=stops_deg)
    sim_ns = lambda: int(round(clock.now_s * 1e9))  # noqa: E731

    lockstep = Lockstep(stall_s)
    pacing = threading.Event()

    def wait_for(kind: str, stamp_ns: int) -> None:
        if pacing.is_set():
            lockstep.wait_handled(kind, stamp_ns)

    events: list[dict] = []
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0) as robot_bus:
        service_bus.advertise()

        def on_state(body) -> None:
            lockstep.state_published(body.get("state"))

        robot_bus.subscribe("dialog_state", on_state, lambda r: msg.decode_json(r.payload, "dialog_state"))
        drivers = build_drivers(cfg, service_bus)
        # the simulated camera's first frame builds the renderer's scene: on a loaded 2-core machine
        # that can take longer than a real camera's start-up allowance
        drivers["camera"].start_timeout_s = 60.0
        node = ServiceNode(cfg, service_bus, drivers, settings, clock=sim_ns, pacer=lockstep, record_stops=stops_deg)
        lockstep.last_error = lambda: node.service.board.last_error
        pubs = []
        try:
            camera = sim["camera"]
            for kind in ("slam", "base", "speech", "camera", "hands"):
                # hands come with the frames' stamps: while a frame is skipped, so are its hands
                throttle = None if kind != "hands" else (
                    lambda o: abs(o.stamp_ns / 1e9 - camera.last_emit_s) < 1e-9)
                pubs.append(publish_driver(robot_bus, _make_paced(sim[kind], kind, wait_for, throttle,
                                                                  lockstep.base_commanded)))
            start_error: list[BaseException] = []

            def start_node() -> None:
                try:
                    node.start()
                except BaseException as exc:  # noqa: BLE001 - reported by the demo below
                    start_error.append(exc)

            starter = threading.Thread(target=start_node, name="service-start", daemon=True)
            starter.start()
            dt = 1.0 / sc.camera.fps
            t_wait = time.monotonic() + 90.0
            while starter.is_alive():  # the camera subscriber waits for the first camera_info
                clock.advance(dt)
                time.sleep(0.05)
                if time.monotonic() > t_wait:
                    raise DemoError("the service did not start within 90 s")
            if start_error:
                raise DemoError(f"the service did not start: {start_error[0]}")
            for kind in ("camera", "hands", "speech", "slam", "base"):
                if not service_bus.wait_alive(kind, 5.0):
                    raise DemoError(f"the simulated {kind} driver is not alive on the bus")
            if on_ready is not None:
                on_ready(tuple(service_bus.endpoints))
            pacing.set()
            say(f"labelbot demo: scene '{sc.name}', seed {seed}, method {method}, teach by {teach}; "
                f"service on {', '.join(service_bus.endpoints)} (try `labelbot ctl status --robot {robot}`)")
            published = 0

            def on_done(session_dir: str) -> None:   # the simulated SLAM's corrected trajectory
                nonlocal published
                from labelbot.service.demo.corrections import publish_corrected
                if node.relabel is not None and publish_corrected(robot_bus, world, clock.now_s, session_dir,
                                                                  out, stall_s):
                    published += 1
            result = _loop(node, lockstep, world, clock, dt, events, say, max_sim_s, on_done)
            if published and not node.relabel.wait_idle(published, max(120.0, 4 * stall_s)):
                raise DemoError("the relabel from the corrected trajectory did not finish")
            completion = node.service.completion      # the sessions follow the map (its boxes moved too)
            if completion is not None and not completion.wait_idle(completion.request(), max(120.0, 4 * stall_s)):
                raise DemoError("the dataset's completion from the object map did not finish")
        finally:
            pacing.clear()
            for p in pubs:
                try:
                    p.stop()
                except Exception:  # noqa: BLE001
                    log.exception("stopping a sim publication failed")
            node.stop()
    session_dir = pathlib.Path(node.service.board.session_dir) if node.service.board.session_dir else None
    phases = _phases(events, clock.now_s, time.monotonic() - wall0)
    if session_dir is None:
        raise DemoError(f"no dataset was written (dialog ended in {result['state']}; "
                        f"last error: {node.service.board.last_error})")
    sessions = [pathlib.Path(p) for p in result.get("sessions") or []] or [session_dir]
    truth = _truth(world, sessions, result)
    atomic_write_json(out / "sim_truth.json", truth)
    for folder in sessions:
        shutil.copyfile(out / "sim_truth.json", folder / "sim_truth.json")
    one = len(sessions) == 1 and sc.person.teach
    report = _evaluate(sessions, session_dir, truth, None if one else list(sc.person.targets), published)
    timings = node.service.halt_timings
    report.update({"scene": sc.name, "seed": seed, "method": method, "teach": teach,
                   "checks_failed": result["rejections"], "sim_s": round(clock.now_s, 2),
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


def _evaluate(sessions: list[pathlib.Path], session_dir: pathlib.Path, truth: dict, targets: list[str] | None,
              published: int) -> dict:
    """The report: its first table of the labels on disk (after the final refit and the relabel), the
    scan's own labels (the first revision's files) after it, view by view, named so, and each
    session's revisions. ``targets``: the person's targets of a room of several sessions (None: one
    teaching session)."""
    from labelbot.service.demo.corrections import compare, revisions_of
    from labelbot.service.demo.report import evaluate_session, evaluate_sessions, session_targets

    def evaluate(original: bool) -> dict:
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


def _loop(node, lockstep: Lockstep, world, clock, dt, events, say, max_sim_s, on_done=None) -> dict:
    """Advances the world until the session is done; returns what happened."""
    service = node.service
    last_state = None
    rejections = 0
    label_t = None
    labels: dict[str, dict] = {}
    touched: dict[str, dict[str, list[float]]] = {}   # target -> point -> where the fingertip touched
    sessions: list[str] = []
    while clock.now_s < max_sim_s:
        # a halt that waits for the previous view's write: the robot stands, and so does the
        # simulated clock (else wall-clock speed would decide when it drives on); the goal sent
        # once the write is done reaches the base at the same simulated time
        lockstep.wait_released()
        lockstep.wait_goal_delivered(world)
        clock.advance(dt)
        lockstep.wait_goal_delivered(world)   # goals the service sent while the clock was locked reach the base now
        state = lockstep.wait_state_published(lambda: str(service.dialog.state))
        if state == last_state:
            continue
        next_target = state == "idle" and world.person.state == "done" and (world.targets_left > 0
                                                                             or world.scan_known_next)
        if (last_state in POINT_NAMES or last_state == "touch") and world.person.contact_world is not None:
            touched.setdefault(world.target.name, {})[last_state] = np.asarray(world.person.contact_world).tolist()
        if state in ("ready", "more") and label_t is None:
            label_t = clock.now_s
        if state in ("ready", "more") and world.target.name not in labels:   # the truth of each target's pointing
            labels[world.target.name] = dict(_label_truth(world, clock.now_s),
                                             touched_points_world=dict(touched.get(world.target.name, {})),
                                             answers=list(world.person.answers),
                                             touch=None if world.person.touch is None else world.person.touch.where)
        if state == "proposal":        # the person looks at the box the screen shows
            world.person.see_proposal((service.touch.shown or {}).get("box_2d_px"))
        world.set_dialog_state(state, clock.now_s)
        events.append({"state": state, "sim_s": clock.now_s, "wall_s": time.monotonic(),
                       **({"proposal_cpu_s": service.touch.last_cpu_s} if state in ("proposal", "P0")
                          and last_state == "proposing" else {})})
        rejections += state == "rejected"
        say(f"  [{clock.now_s:6.1f} s] {state:<9} {service.board.prompt}")
        if state == "done" and service.board.session_dir:
            sessions.append(service.board.session_dir)
            if on_done is not None:
                on_done(service.board.session_dir)
            if world.targets_left > 0 or world.scan_known_next:   # the person goes on (next object, known scan)
                last_state = state
                continue
        if state == "done" or (state == "idle" and not next_target
                               and (service.board.views_saved or last_state in ("ready", "more", "scan", "save"))):
            break  # the session is finished (done) or was aborted in its scan
        last_state = state
    else:
        raise DemoError(f"the session did not finish within {max_sim_s:g} s of simulated time "
                        f"(state {service.dialog.state}, last error {service.board.last_error})")
    return {"state": str(service.dialog.state), "rejections": rejections, "label_t": label_t,
            "sessions": sessions, "labels": labels, "touched": touched}


def _label_truth(world, t_s: float) -> dict:
    """The true camera and feature points of the target being labeled at ``t_s``."""
    truth = world.truth(t_s)
    return {"t_s": t_s, "T_world_camera": np.asarray(truth["T_world_camera"]).tolist(),
            "feature_points_world": {k: np.asarray(v).tolist() for k, v in truth["feature_points_world"].items()}}


def _world_goal(world) -> int | None:
    goals = world.base.goals
    return goals[-1][1].goal_id if goals else None


def _phases(events: list[dict], end_sim_s: float, wall_total_s: float) -> dict:
    out: dict[str, dict] = {}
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


def _truth(world, sessions: list[pathlib.Path], result: dict) -> dict:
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
    import cv2

    from labelbot.service.dataset.atomic import atomic_write_bytes
    rel = f"{TRUTH_INSTANCES}/{view_id}.png"
    ok, buf = cv2.imencode(".png", instances, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise DemoError(f"could not encode the true instance image of view {view_id}")
    (session / TRUTH_INSTANCES).mkdir(exist_ok=True)
    atomic_write_bytes(session / rel, buf.tobytes())
    return rel
