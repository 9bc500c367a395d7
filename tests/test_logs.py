"""Quiet logs: native MediaPipe/LiteRT lines on fd 2 and third-party INFO are filtered below debug."""
from __future__ import annotations

import subprocess
import sys

from labelbot.service.adapters.logs import is_native_noise
from labelbot.service.adapters.waiting import WaitingReporter, waiting_for
from labelbot.wire.keys import Keys

PROGRAM = r"""
import logging, os, sys
from labelbot.service.adapters.logs import setup_logging
setup_logging(sys.argv[1])
os.write(2, b"INFO: [environment.cc:36] Creating LiteRT environment with options\n")
os.write(2, b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\n")
os.write(2, b"WARNING: Logging before InitGoogle() is written to STDERR\n")
os.write(2, b"W0000 00:00:1797293224.983712    8696 inference_runner_litert.cc:1433] Input tensor memory\n")
os.write(2, b"E0000 00:00:1797293224.983712    8696 calculator.cc:12] a real native error\n")
logging.getLogger("transitions.core").info("Finished processing state idle exit callbacks.")
logging.getLogger("labelbot.service").info("our own line")
print("a python line on stderr", file=sys.stderr)
raise SystemExit(3)
"""


def _run(level: str):
    return subprocess.run([sys.executable, "-c", PROGRAM, level], capture_output=True, text=True, timeout=60)


def test_native_and_third_party_info_is_off_by_default():
    r = _run("info")
    assert r.returncode == 3
    assert "LiteRT" not in r.stderr and "XNNPACK" not in r.stderr and "InitGoogle" not in r.stderr
    assert "inference_runner" not in r.stderr and "Finished processing" not in r.stderr
    assert "a real native error" in r.stderr and "our own line" in r.stderr and "a python line on stderr" in r.stderr


def test_debug_brings_it_back():
    r = _run("debug")
    assert "LiteRT" in r.stderr and "inference_runner" in r.stderr and "Finished processing" in r.stderr


def test_noise_pattern_keeps_real_lines():
    assert is_native_noise(b"I0000 00:00:1797293224.1 12 gl_context.cc:1] x")
    assert not is_native_noise(b"2026-01-01 10:00:00,000 labelbot.run INFO listening")
    assert not is_native_noise(b"Traceback (most recent call last):")


def test_waiting_for_names_driver_slam_and_label():
    keys = Keys("r1")
    st = {"state": "idle", "drivers": {"camera": "missing", "hands": "in-process", "slam": "missing"}}
    what = waiting_for(st, keys)
    assert any("camera driver" in w and "labelbot/r1/camera/color/camera_info" in w for w in what)
    assert any("SLAM pose on labelbot/r1/slam/pose" in w for w in what)
    assert any("spoken label" in w for w in what)
    assert waiting_for({"state": "scan", "drivers": {"slam": "alive"}}) == []


def test_waiting_for_names_what_the_one_touch_waits_for():
    assert waiting_for({"state": "touch", "object": "mug", "drivers": {}}) == \
        ["the person to touch the mug and close the left hand"]
    assert "proposed box" in waiting_for({"state": "proposal", "drivers": {}})[0]
    assert "next object's name" in waiting_for({"state": "more", "drivers": {}})[0]
    assert waiting_for({"state": "proposing", "drivers": {}}) == []      # busy: the proposal is being made


def test_reporter_logs_at_start_on_change_and_repeats(caplog):
    status = {"state": "idle", "drivers": {}}
    statuses = []
    rep = WaitingReporter(lambda: status, repeat_s=5.0, on_change=statuses.append)
    with caplog.at_level("INFO", logger="labelbot.service"):
        assert rep.tick(0.0)                 # at start
        assert not rep.tick(1.0)             # unchanged, not yet repeat_s
        assert rep.tick(5.0)                 # repeated while it waits
        status = {"state": "P0", "drivers": {}}
        assert rep.tick(0.0)                 # changed
        status = {"state": "scan", "drivers": {}}
        assert not rep.tick(100.0)           # busy: nothing to wait for
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0].startswith("waiting for a spoken label") and len(lines) == 3
    assert statuses[-1] == "working"
