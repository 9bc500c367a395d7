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
from typing import Any

import numpy as np

from labelbot.drivers.interfaces import Base, Camera, Driver, Slam, Speech
from labelbot.drivers.sim.scene import SceneError  # noqa: F401 (the demo's errors, for its CLI)
from labelbot.service.dataset.atomic import atomic_write_json

log = logging.getLogger("labelbot.demo")

PHASES = {"idle": "name", "name": "name", "P0": "points", "P1": "points", "P2": "points", "P3": "points",
          "Aux1": "points", "Aux2": "points", "validate": "validate", "rejected": "validate",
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


class _Paced:
    """Wraps a sim driver so that, after each message is published, the demo waits for the service.

    It keeps the wrapped driver's interface (the zenoh publisher picks roles by interface).
    """

    def __init__(self, driver: Driver, kind: str, wait: Callable[[str, int], None], throttle=None):
        self._driver, self._kind, self._wait, self._throttle = driver, kind, wait, throttle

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

    def cancel(self) -> None:
        self._driver.cancel()


def _paced_class(kind: str):
    base = {"camera": Camera, "speech": Speech, "slam": Slam, "base": Base}.get(kind)
    if base is None:
        return type("PacedHands", (_Paced, Driver), {"kind": "hands"})
    return type(f"Paced{kind.title()}", (_Paced, base), {})


def _make_paced(driver, kind: str, wait, throttle=None):
    return _paced_class(kind)(driver, kind, wait, throttle)


def run_demo(scene: str | pathlib.Path = "paper_workspace", seed: int = 0, out_dir: str | pathlib.Path = "demo-out",
             method: str = "default", overrides: dict | None = None, robot: str = "robot",
             progress: Callable[[str], None] | None = print, moving_fps: float = 2.0,
             max_sim_s: float = 600.0, stall_s: float = 30.0,
             on_ready: Callable[[tuple[str, ...]], None] | None = None) -> DemoResult:
    """Runs one labeling session in simulation and writes dataset, truth, report and contact sheet.

    ``on_ready(endpoints)`` is called once the service is up, before the simulated person starts
    (``labelbot demo --screen`` starts the screen there)."""
    from labelbot.drivers.sim.drivers import make_sim_drivers
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    from labelbot.drivers.zenoh_io import publish_driver
    from labelbot.service.demo.report import contact_sheet, evaluate_session, write_report
    from labelbot.service.runtime.config import parse_config
    from labelbot.service.runtime.drivers import build_drivers
    from labelbot.service.runtime.node import ServiceNode, settings_from_config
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
    cfg = parse_config({
        "robot": {"name": robot},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]},
        "camera": {"driver": "zenoh"}, "hands": {"driver": "zenoh"}, "speech": {"driver": "zenoh"},
        "slam": {"driver": "zenoh", "stale_after_s": 1.0}, "base": {"driver": "zenoh"},
        "geometry": {"method": method}, "dataset": {"root": str(out)},
        "dialog": {"hold_s": hold_s},
    }, "labelbot demo")
    settings = settings_from_config(cfg, stops=stops_deg)
    sim_ns = lambda: int(round(clock.now_s * 1e9))  # noqa: E731

    service_box: dict[str, Any] = {}
    pacing = threading.Event()

    def wait_for(kind: str, stamp_ns: int) -> None:
        node = service_box.get("node")
        if node is None or not pacing.is_set():
            return
        done = node.service.done_ns
        key = KIND_OF[kind]
        deadline = time.monotonic() + stall_s
        while done.get(key, -1) < stamp_ns:
            if time.monotonic() > deadline:
                raise DemoError(f"the service did not handle the {kind} message of t={stamp_ns / 1e9:.3f} s "
                                f"within {stall_s:g} s (last error: {node.service.last_error})")
            time.sleep(0.0002)

    seen_state = {"state": None}
    events: list[dict] = []
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0) as robot_bus:
        service_bus.advertise()

        def on_state(body) -> None:
            seen_state["state"] = body.get("state")

        robot_bus.subscribe("dialog_state", on_state, lambda r: msg.decode_json(r.payload, "dialog_state"))
        node = ServiceNode(cfg, service_bus, build_drivers(cfg, service_bus), settings, clock=sim_ns)
        pubs = []
        try:
            camera = sim["camera"]
            for kind in ("slam", "base", "speech", "camera", "hands"):
                # hands come with the frames' stamps: while a frame is skipped, so are its hands
                throttle = None if kind != "hands" else (
                    lambda o: abs(o.stamp_ns / 1e9 - camera.last_emit_s) < 1e-9)
                pubs.append(publish_driver(robot_bus, _make_paced(sim[kind], kind, wait_for, throttle)))
            starter = threading.Thread(target=node.start, name="service-start", daemon=True)
            starter.start()
            dt = 1.0 / sc.camera.fps
            t_wait = time.monotonic() + 20.0
            while starter.is_alive():  # the camera subscriber waits for the first camera_info
                clock.advance(dt)
                time.sleep(0.05)
                if time.monotonic() > t_wait:
                    raise DemoError("the service did not start within 20 s")
            for kind in ("camera", "hands", "speech", "slam", "base"):
                if not service_bus.wait_alive(kind, 5.0):
                    raise DemoError(f"the simulated {kind} driver is not alive on the bus")
            if on_ready is not None:
                on_ready(tuple(service_bus.endpoints))
            service_box["node"] = node
            pacing.set()
            say(f"labelbot demo: scene '{sc.name}', seed {seed}, method {method}; "
                f"service on {', '.join(service_bus.endpoints)} (try `labelbot ctl status`)")
            result = _loop(node, world, clock, dt, seen_state, events, say, max_sim_s, stall_s)
        finally:
            pacing.clear()
            for p in pubs:
                try:
                    p.stop()
                except Exception:  # noqa: BLE001
                    log.exception("stopping a sim publication failed")
            node.stop()
    session_dir = pathlib.Path(node.service.session_dir) if node.service.session_dir else None
    phases = _phases(events, clock.now_s, time.monotonic() - wall0)
    if session_dir is None:
        raise DemoError(f"no dataset was written (dialog ended in {result['state']}; "
                        f"last error: {node.service.last_error})")
    truth = _truth(world, session_dir, result)
    atomic_write_json(out / "sim_truth.json", truth)
    shutil.copyfile(out / "sim_truth.json", session_dir / "sim_truth.json")
    report = evaluate_session(session_dir, truth)
    timings = node.service.halt_timings
    report.update({"scene": sc.name, "seed": seed, "method": method,
                   "checks_failed": result["rejections"], "sim_s": round(clock.now_s, 2),
                   "halt_wait_s": {k: {"mean": float(np.mean([t[k] for t in timings])) if timings else None,
                                       "max": max((t[k] for t in timings), default=None)}
                                   for k in ("settle_s", "capture_s")} | {"n": len(timings)}})
    wall = time.monotonic() - wall0
    phases["total"] = {"sim_s": round(clock.now_s, 2), "wall_s": round(wall, 2)}
    text = write_report(report, out, phases)
    contact_sheet(session_dir, out / "contact_sheet.jpg")
    return DemoResult(out, session_dir, report, text, phases, wall, len(node.service.views_saved),
                      clock.now_s, events)


def _loop(node, world, clock, dt, seen_state, events, say, max_sim_s, stall_s) -> dict:
    """Advances the world until the session is done; returns what happened."""
    service = node.service
    last_state = None
    rejections = 0
    label_t = None
    def goal_delivered() -> None:
        deadline = time.monotonic() + stall_s
        while service.goal_in_flight is not None and _world_goal(world) != service.goal_in_flight:
            if time.monotonic() > deadline:
                raise DemoError(f"goal {service.goal_in_flight} did not reach the simulated base")
            time.sleep(0.0005)

    while clock.now_s < max_sim_s:
        # a halt that waits for the previous view's write: the robot stands, and so does the
        # simulated clock (else wall-clock speed would decide when it drives on); the goal sent
        # once the write is done reaches the base at the same simulated time
        deadline = time.monotonic() + stall_s
        while service.holding_for_write:
            if time.monotonic() > deadline:
                raise DemoError("a view's write did not finish")
            time.sleep(0.0005)
        goal_delivered()
        clock.advance(dt)
        goal_delivered()   # goals the service sent while the clock was locked reach the base now
        state = str(service.dialog.state)
        deadline = time.monotonic() + stall_s
        while seen_state["state"] != state:
            if time.monotonic() > deadline:
                raise DemoError(f"the dialog state {state!r} was not published")
            time.sleep(0.0005)
            state = str(service.dialog.state)
        if state == last_state:
            continue
        world.set_dialog_state(state, clock.now_s)
        events.append({"state": state, "sim_s": clock.now_s, "wall_s": time.monotonic()})
        rejections += state == "rejected"
        if state == "ready" and label_t is None:
            label_t = clock.now_s
        say(f"  [{clock.now_s:6.1f} s] {state:<9} {service.prompt}")
        if state == "done" or (state == "idle" and service.views_saved):
            break  # the session is finished (done) or was aborted after some views
        last_state = state
    else:
        raise DemoError(f"the session did not finish within {max_sim_s:g} s of simulated time "
                        f"(state {service.dialog.state}, last error {service.last_error})")
    return {"state": str(service.dialog.state), "rejections": rejections, "label_t": label_t}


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


def _truth(world, session_dir: pathlib.Path, result: dict) -> dict:
    """sim_truth.json: the true objects, the true camera of every saved view, and of the labeling."""
    index = json.loads((session_dir / "dataset.json").read_text())
    t_label = result.get("label_t") or 0.0
    truth = world.truth(t_label)
    views = [{"id": v["id"], "stamp_ns": int(v["stamp_ns"]),
              "T_world_camera": world.T_world_camera_true(int(v["stamp_ns"]) / 1e9).tolist()}
             for v in index["views"]]
    return {
        "format": "labelbot-sim-truth", "version": 1,
        "scene": world.scene.name, "seed": world.seed, "target": truth["target"],
        "objects": [{"name": o["name"], "shape": o["shape"], "T_world_object": np.asarray(o["T_world_object"]).tolist(),
                     "dimensions_m": np.asarray(o["dimensions_m"]).tolist()} for o in truth["objects"]],
        "views": views,
        "label": {"t_s": t_label, "T_world_camera": np.asarray(truth["T_world_camera"]).tolist(),
                  "feature_points_world": {k: np.asarray(v).tolist() for k, v in truth["feature_points_world"].items()}},
    }
