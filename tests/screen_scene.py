"""A service for the screen tests that says what it is told: it publishes dialog states, prompts,
countdowns, a real camera frame (tests/data/rgbd_tum_single_frame, the yellow die on the desk) and its
camera info over loopback zenoh, declares the service's and the drivers' liveliness, and answers the
control ops with the real RemoteControl. So `labelbot screen` and the page run as they do beside the
real service, in whatever state a test needs, at once."""
from __future__ import annotations

import pathlib
import threading
from typing import Any

import cv2
import numpy as np

from labelbot.dialogs.flow import SPECS
from labelbot.service.adapters.remote import RemoteControl
from labelbot.service.geometry.cuboid import fit_default
from labelbot.wire import messages as msg
from labelbot.wire import navigation as nav
from labelbot.wire.bus import Bus, DefaultBusSettings, ZenohConfig, free_port
from labelbot.wire.types import POINT_NAMES, CameraIntrinsics

FRAME = pathlib.Path(__file__).parent / "data" / "rgbd_tum_single_frame"
INTRINSICS = CameraIntrinsics(width=640, height=480, K=np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]]),
                              distortion=np.zeros(8))
# the die's feature points picked in the frame (u, v, depth m), as a person would point at them
DIE_PX = {"P0": (127, 241, 2.02), "P1": (126, 209, 2.08), "P2": (167, 212, 2.06), "P3": (172, 199, 2.22),
          "Aux1": (140, 210, 2.075), "Aux2": (153, 211, 2.07)}
UP_CAMERA = np.array([0.0, -np.cos(np.radians(35)), -np.sin(np.radians(35))])   # the camera looks 35° down


def die_points() -> dict[str, list[float]]:
    K = INTRINSICS.K
    return {n: [(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z] for n, (u, v, z) in DIE_PX.items()}


def die_box() -> dict[str, Any]:
    box = fit_default({k: np.asarray(v) for k, v in die_points().items()}, UP_CAMERA)
    return {"dimensions_m": box.dimensions_m.tolist(), "T_camera_object": box.T_frame_object.tolist()}


# a coverage scan of the die on a 4 x 3 m floor: stop 1 visited, 2 refused, 3 the next, 4 ahead; 2 of its 4
# sides seen; the grid the camera's alone (no map published)
PLAN_NOTE = "no safe stop sees die +y (40% at most) well enough (>= 90% of a face within 60 deg)"
GRID_WORDS = "the floor grid is the camera's depth (12 frames) only: no map published on the map key"


def scan_plan(active: bool = True) -> dict[str, Any]:
    T = np.eye(4)
    T[:3, 3] = [2.0, 1.5, 0.15]
    return {"plan": "coverage", "active": active, "next_stop": 3 if active else None, "refused": [2],
            "stops": [{"stop": 1, "x_m": 1.0, "y_m": 1.5, "yaw_rad": 0.0},
                      {"stop": 2, "x_m": 2.0, "y_m": 0.45, "yaw_rad": 1.5708},
                      {"stop": 3, "x_m": 3.0, "y_m": 1.5, "yaw_rad": 3.1416},
                      {"stop": 4, "x_m": 2.6, "y_m": 2.4, "yaw_rad": -2.16}],
            "targets": [{"id": "die", "dimensions_m": [0.4, 0.3, 0.3], "T_world_object": T.tolist()}],
            "coverage": {"die": {"faces": {"+x": 0.2, "-x": 1.0, "+y": 0.0, "-y": 0.95, "+z": 0.5},
                                 "sides_covered": 2, "sides": 4, "complete": False}},
            "coverage_target": 0.9, "note": PLAN_NOTE, "floor_grid": GRID_WORDS}


def floor_grid() -> nav.OccupancyGrid:
    """4 x 3 m at 5 cm: walls, a table at (1.2, 2.4), the floor the camera has not seen yet unknown."""
    cells = np.zeros((60, 80), np.int8)
    cells[[0, -1], :] = 100
    cells[:, [0, -1]] = 100
    cells[44:56, 16:32] = 100
    cells[1:-1, 64:69] = -1
    return nav.OccupancyGrid(1, 0.05, (0.0, 0.0, 0.0), cells)


def status(state: str, **extra: Any) -> dict[str, Any]:
    """A service status in ``state``: the label said, the points of the states before it taken."""
    taught = state not in ("idle", "name")
    pointed = state in ("validate", "rejected", "ready", "scan", "save", "done")
    index = POINT_NAMES.index(state) if state in POINT_NAMES else (len(POINT_NAMES) if pointed else 0)
    names = list(POINT_NAMES[:index])
    pts = die_points()
    body: dict[str, Any] = {
        "state": state, "object": "die" if taught else None, "owner": "lab" if taught else None,
        "place": "desk 2" if taught else None, "points": len(names), "point_names": names, "views_saved": 0,
        "session": None, "drivers": {k: "alive" for k in ("camera", "hands", "speech", "slam", "base")},
        "stale_inputs": [], "prompt": SPECS[state].prompt if state in SPECS else "", "countdown": None,
        "last_error": None, "processed_stamp_ns": 0, "points_m": {n: pts[n] for n in names}, "check": None,
        "box_camera": None}
    body.update(extra)
    return body


class ScriptedService:
    """The service's side of the bus, scripted (use as a context manager)."""

    def __init__(self, robot: str, port: int | None = None) -> None:
        cfg = DefaultBusSettings(ZenohConfig(listen=(f"tcp/127.0.0.1:{port or free_port()}",)), robot)
        self.bus = Bus(cfg)
        self.status: dict[str, Any] = status("idle")
        self.ops: list[tuple[str, str | None]] = []
        self._stop = threading.Event()
        self._countdown: dict[str, Any] | None = None
        self._lock = threading.Lock()
        rgb = cv2.cvtColor(cv2.imread(str(FRAME / "TUM_color.png")), cv2.COLOR_BGR2RGB)
        self._frame = rgb

    @property
    def endpoints(self) -> tuple[str, ...]:
        return self.bus.endpoints

    def __enter__(self) -> "ScriptedService":
        self.bus.open()
        for kind in ("camera", "hands", "speech", "slam", "base"):
            self.bus.declare_alive(kind)
        handlers = {op: (lambda op=op: self._op(op)) for op in ("cancel", "abort", "scan")}
        self.remote = RemoteControl(self.bus, {"status": lambda: dict(self.status), **handlers,
                                               "label": lambda text: self._op("label", text)})
        self._thread = threading.Thread(target=self._camera, name="scripted-camera", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.remote.close()
        self.bus.close()

    def _op(self, op: str, text: str | None = None) -> dict[str, Any]:
        self.ops.append((op, text))
        return {"message": f"{op} taken"}

    def _camera(self) -> None:
        stamp = 1
        while not self._stop.wait(0.2):
            stamp += 200_000_000
            self.bus.publish("camera_info", msg.camera_info_to_cdr(stamp, INTRINSICS))
            self.bus.publish("camera_color", msg.color_to_cdr(stamp, self._frame))
            with self._lock:
                cd = self._countdown
            if cd is not None:
                self.bus.publish("countdown", msg.encode_json("countdown", dict(cd, stamp_ns=stamp)), msg.JSON)

    def show(self, state: str, countdown: dict[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
        """Publishes the status of ``state`` (``extra`` fields on top), its prompt and, while given,
        a countdown repeated with each camera frame."""
        self.status = status(state, **extra)
        with self._lock:
            self._countdown = countdown
        self.bus.publish("dialog_state", msg.encode_json("dialog_state", dict(self.status, stamp_ns=1)), msg.JSON)
        self.bus.publish("prompt", msg.encode_json("prompt", {"stamp_ns": 1, "text": self.status["prompt"]}), msg.JSON)
        if state in ("scan", "save", "done"):      # the last saved view, as the service sends it
            self.bus.publish("preview", msg.preview_to_cdr(1, self._frame))
        return self.status

    def publish_plan(self, plan: dict[str, Any], grid: nav.OccupancyGrid | None = None) -> None:
        """The scan's plan (key scan_plan) and, when given, the floor grid (key floor_grid), as the service
        publishes them."""
        if grid is not None:
            self.bus.publish("floor_grid", nav.grid_to_cdr(grid))
        self.bus.publish("scan_plan", msg.encode_json("scan_plan", dict(plan, stamp_ns=1)), msg.JSON)
