"""`labelbot ctl` as a real subprocess against a real zenoh session serving fake service handlers."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid

import pytest

from labelbot.service.adapters.remote import ControlClient, ControlError, NoServiceError, RemoteControl, format_status
from labelbot.service.config.loader import parse_config
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.instances import local_instances, runtime_dir

STATUS = {"state": "collecting", "object": "toolbox", "points": 4, "views_saved": 2,
          "drivers": {"camera": "ok", "slam": "stale"}, "last_error": None, "session": "s1"}


class FakeService:
    """What the lead wires to the real service; here it records what it was asked."""

    def __init__(self):
        self.calls = []
        self.lock = threading.Lock()

    def handlers(self):
        def rec(op):
            def h(*args):
                with self.lock:
                    self.calls.append((op, *args))
                if op == "abort":
                    raise RuntimeError("nothing to abort")
                return {"message": f"{op} done"}
            return h
        return {"status": lambda: dict(STATUS), "cancel": rec("cancel"), "abort": rec("abort"),
                "label": rec("label"), "shutdown": rec("shutdown")}


@pytest.fixture
def service(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    robot = f"r{uuid.uuid4().hex[:8]}"
    cfg = parse_config({"robot": {"name": robot}, "zenoh": {"port": free_port()}})
    fake = FakeService()
    with Bus(cfg) as bus:
        RemoteControl(bus, fake.handlers())
        path = bus.advertise("test")
        yield cfg, fake, path
    assert not path.exists()  # removed on close


def ctl(*args, tmp_path):
    env = {**os.environ, "XDG_RUNTIME_DIR": str(tmp_path)}
    return subprocess.run([sys.executable, "-m", "labelbot.service.cli", "ctl", *args], capture_output=True,
                          text=True, env=env, timeout=60)


def _status_of(stdout: str) -> dict:
    """`ctl status --json` without the service's identity (checked apart)."""
    body = json.loads(stdout)
    assert body.pop("instance")["pid"] == os.getpid()
    return body


def test_the_discovery_file_points_at_the_service(service, tmp_path):
    cfg, _, path = service
    assert path.parent == runtime_dir() == tmp_path / "labelbot"
    (found,) = local_instances(cfg.robot.name)
    assert found.endpoints == (f"tcp/127.0.0.1:{cfg.zenoh.port}",) and found.pid == os.getpid()
    assert found.kind == "test" and path.name == f"{found.instance}.json"


def test_ctl_status_json_finds_the_service_without_flags(service, tmp_path):
    cfg, _, _ = service
    r = ctl("status", "--json", "--robot", cfg.robot.name, tmp_path=tmp_path)
    assert r.returncode == 0, r.stderr
    assert _status_of(r.stdout) == STATUS
    r = ctl("status", "--robot", cfg.robot.name, tmp_path=tmp_path)
    service_line, rest = r.stdout.split("\n", 1)
    assert r.returncode == 0 and rest.strip() == format_status(STATUS)
    assert service_line.startswith(f"service: robot '{cfg.robot.name}': labelbot test, pid {os.getpid()}")
    lines = rest.splitlines()
    assert lines[0].split() == ["state:", "collecting"] and ["points:", "4/6"] in [ln.split() for ln in lines]
    assert "None" not in r.stdout and "last error:" in r.stdout


def test_status_text_is_tidy():
    text = format_status({"state": "idle", "object": None, "owner": None, "place": None, "points": 2,
                          "point_names": ["P0", "P1"], "views_saved": 0, "view_ids": [], "session": None,
                          "drivers": {"camera": "in-process"}, "stale_inputs": [], "prompt": "", "countdown": None,
                          "last_error": None, "processed_stamp_ns": 1797293312219783642, "extra_key": 5})
    lines = text.splitlines()
    assert "None" not in text and "[]" not in text
    assert "owner:" in text and any(ln.split() == ["owner:", "-"] for ln in lines)
    assert any(ln.split() == ["last", "frame:", "1797293312219783642", "ns"] for ln in lines)
    assert any(ln.split() == ["points:", "2/6", "(P0,", "P1)"] for ln in lines)
    assert any(ln.split() == ["extra", "key:", "5"] for ln in lines)
    # every value starts in one column, after a space
    cols = {ln.index(":") for ln in lines}
    assert all(ln[ln.index(":") + 1] == " " for ln in lines)
    starts = {len(ln) - len(ln[ln.index(":") + 1:].lstrip()) for ln in lines}
    assert len(starts) == 1 and cols


def test_ctl_label_cancel_and_failures(service, tmp_path):
    cfg, fake, _ = service
    r = ctl("label", "start storage box space lee end", "--robot", cfg.robot.name, tmp_path=tmp_path)
    assert r.returncode == 0 and r.stdout.splitlines()[0] == "label: label done"
    assert r.stdout.splitlines()[1].startswith(f"service: robot '{cfg.robot.name}'")
    r = ctl("cancel", "--robot", cfg.robot.name, "--json", tmp_path=tmp_path)
    assert r.returncode == 0 and _status_of(r.stdout) == {"message": "cancel done"}
    assert fake.calls == [("label", "start storage box space lee end"), ("cancel",)]
    r = ctl("abort", "--robot", cfg.robot.name, tmp_path=tmp_path)
    assert r.returncode == 1 and "RuntimeError: nothing to abort" in r.stderr
    r = ctl("scan", "--robot", cfg.robot.name, tmp_path=tmp_path)  # state collecting: nothing fitted
    assert r.returncode == 1 and "scan refused: no box is fitted yet (state collecting, 4/6 points of toolbox)" in r.stderr
    r = ctl("scan", "--robot", cfg.robot.name, "--json", tmp_path=tmp_path)
    body = json.loads(r.stdout)
    assert r.returncode == 1 and body["ok"] is False and body["exit_code"] == 1 and "no box is fitted" in body["error"]
    assert ("scan",) not in fake.calls
    r = ctl("label", "--robot", cfg.robot.name, tmp_path=tmp_path)
    assert r.returncode == 2 and "label needs the label text" in r.stderr


def test_ctl_explicit_connect(service, tmp_path):
    cfg, _, _ = service
    r = ctl("status", "--json", "--robot", cfg.robot.name, "--connect", f"tcp/127.0.0.1:{cfg.zenoh.port}",
            tmp_path=tmp_path / "elsewhere")
    assert r.returncode == 0 and json.loads(r.stdout)["object"] == "toolbox"


def test_no_service_exit_3_says_where_it_looked(tmp_path):
    port = free_port()
    r = ctl("status", "--robot", "nobody", "--timeout", "1", "--connect", f"tcp/127.0.0.1:{port}",
            tmp_path=tmp_path)
    assert r.returncode == 3
    assert "no labelbot service for robot 'nobody'" in r.stderr and f"127.0.0.1:{port}" in r.stderr
    r = ctl("status", "--robot", "nobody", "--timeout", "1", tmp_path=tmp_path)
    assert r.returncode == 3 and "no discovery file of robot 'nobody' in" in r.stderr and str(tmp_path) in r.stderr
    r = ctl("status", "--json", "--robot", "nobody", "--timeout", "1", tmp_path=tmp_path)
    body = json.loads(r.stdout)
    assert r.returncode == 3 and body["ok"] is False and body["exit_code"] == 3 and "no labelbot service" in body["error"]


def test_client_in_process_and_bad_requests(service):
    cfg, _, _ = service
    with Bus(cfg, listen=[], connect=cfg.zenoh.listen_endpoints) as bus:
        client = ControlClient(bus, "test")
        assert client.request("status")["views_saved"] == 2
        with pytest.raises(ControlError, match="needs a non-empty 'text'"):
            client.request("label", "  ")
        raw = bus.query("control", b"garbage", 5.0)
        assert json.loads(raw)["ok"] is False and "bad request" in json.loads(raw)["error"]
    other = parse_config({"robot": {"name": "ghost"}, "zenoh": {"port": cfg.zenoh.port}})
    with Bus(other, listen=[], connect=cfg.zenoh.listen_endpoints) as bus:
        with pytest.raises(NoServiceError, match="robot 'ghost'"):
            ControlClient(bus).request("status", timeout_s=0.5)


def test_status_is_served_apart_from_control(service):
    """The status queryable and heartbeat on the status key: what a read-only client may be allowed."""
    cfg, _, _ = service
    beats = []
    with Bus(cfg, listen=[], connect=cfg.zenoh.listen_endpoints) as bus:
        bus.subscribe("status", beats.append)
        assert bus.wait_alive("service", 5.0)
        assert json.loads(bus.query("status", b"", 5.0))["object"] == "toolbox"
        deadline = time.monotonic() + 5.0
        while not beats and time.monotonic() < deadline:
            time.sleep(0.05)
        assert beats and json.loads(beats[0].payload)["schema"] == "labelbot/status/v1"
        status = ControlClient(bus, "test").request("status")
        assert status.pop("instance")["robot"] == cfg.robot.name and status == STATUS


def test_ctl_connect_obeys_the_remote_access_rule(tmp_path):
    for ep in ("tcp/192.168.1.20:7447", "tcp/127.attacker.example:7462"):
        r = ctl("status", "--connect", ep, "--timeout", "1", tmp_path=tmp_path)
        assert r.returncode == 2 and f"[zenoh] connect: {ep!r} is not a loopback address" in r.stderr
