"""`labelbot driver speech` (typed text from stdin) as a real process, received over real zenoh."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import uuid

from labelbot.drivers.zenoh_io import ZenohSpeech
from labelbot.service.config.loader import load_config
from labelbot.wire.bus import Bus, free_port

WAIT_S = 20.0


def test_typed_speech_driver_process(tmp_path):
    robot = f"d{uuid.uuid4().hex[:8]}"
    port = free_port()
    cfg_path = tmp_path / "typed.toml"
    cfg_path.write_text(f'[robot]\nname = "{robot}"\n[zenoh]\nport = {port}\n[speech]\ndriver = "typed"\n')
    cfg = load_config(cfg_path)
    got, cond = [], threading.Condition()

    def sink(u):
        with cond:
            got.append(u)
            cond.notify_all()

    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    with Bus(cfg) as bus:  # plays the service: listens on the config's endpoint
        speech = ZenohSpeech(bus)
        speech.start(sink)
        proc = subprocess.Popen([sys.executable, "-m", "labelbot.service.cli", "driver", "speech",
                                 "--config", str(cfg_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env)
        try:
            assert bus.wait_alive("speech", WAIT_S), proc.stderr.read() if proc.poll() is not None else "no token"
            proc.stdin.write("start multimeter space park end\n\n  start   tea pack end \n")
            proc.stdin.flush()
            with cond:
                cond.wait_for(lambda: len(got) >= 2, timeout=WAIT_S)
            assert [u.text for u in got] == ["start multimeter space park end", "start tea pack end"]
            assert all(u.source == "typed" and u.is_final for u in got)
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=WAIT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        assert "ready: speech" in out
        assert bus.wait_alive("speech", WAIT_S, present=False)
        speech.stop()


def test_driver_errors_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[speech]\ndriver = "whisper"\n')
    r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "driver", "speech", "--config", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "[speech] driver: 'whisper' is not one of" in r.stderr
    r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "driver", "slam"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "invalid choice: 'slam'" in r.stderr  # not offered: it comes through the bridge
    r = subprocess.run([sys.executable, "-m", "labelbot.service.cli", "driver", "--help"],
                       capture_output=True, text=True, timeout=60)
    assert "{camera,hands,speech}" in r.stdout and "zenoh-bridge-ros2dds" in r.stdout
