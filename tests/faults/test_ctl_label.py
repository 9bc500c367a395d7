"""`labelbot ctl label` reports the dialog's verdict (before: 'accepted' for labels the dialog then
rejected). The real service on a real zenoh session, ctl as a real process."""
from __future__ import annotations

import os
import subprocess
import sys
import uuid

import pytest
from fault_fakes import SinkCamera, SinkHands, SinkSlam, SinkSpeech

from labelbot.service.adapters.node import ServiceNode, settings_from_config
from labelbot.service.config.loader import parse_config
from labelbot.wire.bus import Bus, free_port


@pytest.fixture
def node(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    cfg = parse_config({"robot": {"name": f"r{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()},
                        "dataset": {"root": str(tmp_path / "data")}})
    with Bus(cfg) as bus:
        bus.advertise("test")
        n = ServiceNode(cfg, bus, {"camera": SinkCamera(), "speech": SinkSpeech(), "slam": SinkSlam(),
                                   "hands": SinkHands()}, settings_from_config(cfg))
        n.start()
        try:
            yield cfg, n, tmp_path
        finally:
            n.stop()


def ctl(cfg, tmp_path, *args):
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    return subprocess.run([sys.executable, "-m", "labelbot.service.cli", "ctl", *args, "--robot", cfg.robot.name],
                          capture_output=True, text=True, env=env, timeout=60)


def test_ctl_label_reports_the_dialogs_verdict(node):
    cfg, n, tmp_path = node
    r = ctl(cfg, tmp_path, "label", "start toolbox space " + "x" * 80 + " end")   # an owner too long
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stderr.startswith("labelbot ctl: label refused: remote label not used:") and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and n.service.dialog.state == "idle"
    r = ctl(cfg, tmp_path, "label", "start multimeter space park space room one zero four end")
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0] == "label: label set: multimeter; park; room 104"
    assert r.stdout.splitlines()[1].startswith(f"service: robot '{cfg.robot.name}': labelbot test")
    assert n.service.dialog.state == "touch"     # the default teach: one touch
    r = ctl(cfg, tmp_path, "label", "start multimeter space park")                     # no 'end'
    assert r.returncode == 1 and "label refused:" in r.stderr, r.stderr
