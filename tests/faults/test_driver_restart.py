"""A driver killed (SIGKILL) and started again mid-session: `labelbot driver camera` with the replay
config as a real process, the real service on real zenoh. The dialog pauses when the frames stop
(the status says the camera is missing/stale) and carries on when the restarted driver delivers."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time
import uuid

from fault_fakes import SinkHands, SinkSlam, SinkSpeech

from labelbot.drivers.zenoh_io import ZenohCamera
from labelbot.service.adapters.node import ServiceNode, settings_from_config
from labelbot.service.config.loader import load_config
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.types import Utterance

ROOT = pathlib.Path(__file__).resolve().parents[2]
WAIT_S = 30.0


def _until(predicate, timeout_s=WAIT_S) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _camera_driver(cfg_path, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "labelbot.service.cli", "driver", "camera", "--config",
                             str(cfg_path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)


def test_camera_driver_killed_and_restarted_mid_session(tmp_path):
    text = (ROOT / "deploy" / "examples" / "replay.toml").read_text()
    text = text.replace('name = "robot"', f'name = "d{uuid.uuid4().hex[:8]}"')
    text = text.replace("port = 7447", f"port = {free_port()}")
    text = text.replace('folder = "tests/data/rgbd_slambook2"', f'folder = "{ROOT / "tests/data/rgbd_slambook2"}"')
    text = text.replace('root = "labelbot-data"', f'root = "{tmp_path / "data"}"')
    cfg_path = tmp_path / "replay.toml"
    cfg_path.write_text(text)
    cfg = load_config(cfg_path)
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    with Bus(cfg) as bus:
        driver = _camera_driver(cfg_path, env)
        node = None
        try:
            assert bus.wait_alive("camera", WAIT_S), "the camera driver did not come up"
            speech = SinkSpeech()
            node = ServiceNode(cfg, bus, {"camera": ZenohCamera(bus, start_timeout_s=WAIT_S), "speech": speech,
                                          "slam": SinkSlam(), "hands": SinkHands()}, settings_from_config(cfg))
            node.start()
            svc = node.service
            speech.sink(Utterance(stamp_ns=time.time_ns(), text="start", is_final=True))
            assert _until(lambda: svc.dialog.state == "name" and svc.status()["drivers"]["camera"] == "alive")
            # the token comes before the first frame (on a loaded machine by seconds)
            assert _until(lambda: svc.frames.latest() is not None), svc.status()
            seen = svc.frames.latest().stamp_ns

            os.kill(driver.pid, signal.SIGKILL)           # mid-session
            driver.wait(timeout=WAIT_S)
            assert _until(lambda: svc.dialog.state == "paused"), svc.status()
            assert _until(lambda: svc.status()["drivers"]["camera"] in ("missing", "stale"))

            driver = _camera_driver(cfg_path, env)
            assert _until(lambda: svc.dialog.state == "name"), svc.status()
            assert _until(lambda: svc.status()["drivers"]["camera"] == "alive"), svc.status()
            assert svc.frames.latest().stamp_ns > seen and svc.status()["stale_inputs"] == []
            assert svc.status()["dropped_stamps"] == {}
        finally:
            if node is not None:
                node.stop()
            if driver.poll() is None:
                driver.send_signal(signal.SIGTERM)
                try:
                    driver.wait(timeout=WAIT_S)
                except subprocess.TimeoutExpired:
                    driver.kill()
