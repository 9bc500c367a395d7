"""`labelbot ctl resume`: a session a crash interrupted (lock left, scan.json not finished, stops 2
and 3 without a view) is repaired when the service starts, and `ctl resume` (a real process over
real zenoh) scans just those stops with the session's saved object, into the same session."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid

import scene_util as su
from fault_fakes import SinkBase, SinkHands, SinkSlam, SinkSpeech
from fault_fakes import SinkCamera as _SinkCamera

from labelbot.service.adapters.node import ServiceNode, settings_from_config
from labelbot.service.config.loader import parse_config
from labelbot.service.dataset.session import SessionWriter, load_session
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.spatial import invert_T
from labelbot.wire.types import BaseState, SlamPose

INTR = su.intrinsics(160, 120, 130.0)
OBJ = su.box_on_floor("Cup", [0.3, 0.2, 0.25], 2.0, 0.1, 0.3)
STOPS = [[1.0, 0.0, 0.0], [1.2, 0.4, -0.3], [1.2, -0.4, 0.3]]


class SinkCamera(_SinkCamera):
    @property
    def intrinsics(self):
        return INTR


class Base(SinkBase):
    def __init__(self) -> None:
        self.goals: list = []

    def send_goal(self, goal) -> None:
        self.goals.append(goal)


def _interrupted_session(root) -> str:
    T = su.camera_pose(0.6, 0.0, 1.0, 0.0, 0.35)
    with SessionWriter(root, INTR, [OBJ], session_id="20260101T000000Z-cup") as w:
        w.write_view(su.render([OBJ], T, INTR), T)
        w.write_view(su.render([OBJ], T, INTR), T)
        (w.path / "scan.json").write_text(json.dumps({"stops": STOPS, "saved_stops": [0, 1], "finished": False}))
        path = w.path
    (path / ".lock").write_text("")                 # the crash: the writer never closed it
    return str(path)


def test_ctl_resume_scans_the_stops_an_interrupted_session_lacks(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))   # where ctl finds the service
    root = tmp_path / "data"
    folder = _interrupted_session(root)
    cfg = parse_config({"robot": {"name": f"r{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()},
                        "dataset": {"root": str(root)}, "geometry": {"refine": False}})
    settings = settings_from_config(cfg)
    camera, slam, base = SinkCamera(), SinkSlam(), Base()
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    stop = threading.Event()
    with Bus(cfg) as bus:
        bus.advertise("test")
        node = ServiceNode(cfg, bus, {"camera": camera, "speech": SinkSpeech(), "slam": slam, "base": base,
                                      "hands": SinkHands()}, settings)
        node.start()
        svc = node.service

        def robot() -> None:          # drives to each goal, halts, and the camera and SLAM deliver there
            done = 0
            while not stop.is_set():
                if len(base.goals) > done:
                    goal = base.goals[done]
                    done += 1
                    now = time.time_ns()
                    base.sink(BaseState(now, 0.3, 0.0, False, None, goal.goal_id))
                    time.sleep(0.05)
                    halted = time.time_ns()
                    base.sink(BaseState(halted, 0.0, 0.0, True, halted, goal.goal_id))
                    T = su.camera_pose(goal.x_m, goal.y_m, 1.0, goal.yaw_rad, 0.35)
                    frame = su.render([OBJ], T, INTR)
                    for _ in range(10):
                        t = time.time_ns()
                        camera.sink(type(frame)(t, frame.color_rgb, frame.depth_mm, INTR))
                        slam.sink(SlamPose(t, T @ invert_T(settings.T_camerabase_camera)))
                        time.sleep(0.03)
                time.sleep(0.02)
        driver = threading.Thread(target=robot, daemon=True)
        driver.start()
        try:
            assert svc.status()["interrupted_sessions"] == [folder]
            r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "ctl", "resume", "--robot",
                                cfg.robot.name], capture_output=True, text=True, env=env, timeout=60)
            assert r.returncode == 0, r.stderr
            assert "resuming 20260101T000000Z-cup: stops 2, 3" in r.stdout
            scan_json = root / "20260101T000000Z-cup" / "scan.json"
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not json.loads(scan_json.read_text()).get("finished"):
                time.sleep(0.05)          # the writer thread writes it when the session closes
            assert [g.goal_id for g in base.goals] == [2, 3], base.goals
            summary = json.loads(scan_json.read_text())
            assert summary["finished"] and summary["saved_stops"] == [0, 1, 2, 3], summary
            assert len(load_session(folder).views) == 4
            r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "ctl", "resume", "--robot",
                                cfg.robot.name], capture_output=True, text=True, env=env, timeout=60)
            assert r.returncode == 1 and r.stderr.startswith("labelbot ctl: resume refused: "), r.stderr
        finally:
            stop.set()
            node.stop()
