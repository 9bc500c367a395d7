"""`ctl` talks to the robot you mean, and says which: services as real processes (tests/fake_service.py:
the real bus, discovery file and RemoteControl) and `labelbot ctl` as a real process, on loopback."""
from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from labelbot.wire import instances
from labelbot.wire.bus import free_port
from labelbot.wire.instances import Instance, find_service, local_instances, pick_instance

HERE = pathlib.Path(__file__).parent
BIN = pathlib.Path(sys.executable).with_name("labelbot")


class Services:
    """Fake services started in one runtime folder; stopped at the end."""

    def __init__(self, tmp_path: pathlib.Path) -> None:
        self.tmp = tmp_path
        self.env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
        (tmp_path / "run").mkdir(exist_ok=True)
        self.procs: list[subprocess.Popen] = []

    def config(self, robot: str, port: int, name: str) -> pathlib.Path:
        path = self.tmp / f"{name}.toml"
        path.write_text(f'[robot]\nname = "{robot}"\n[zenoh]\nlisten = ["tcp/127.0.0.1:{port}"]\n')
        return path

    def start(self, robot: str, name: str, connect: tuple[str, ...] = ()) -> tuple[str, int, pathlib.Path]:
        """(instance id, port, config file) of a new service."""
        port = free_port()
        cfg = self.config(robot, port, name)
        proc = subprocess.Popen([sys.executable, str(HERE / "fake_service.py"), str(cfg), name, *connect],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env=self.env)
        self.procs.append(proc)
        line = proc.stdout.readline()
        assert line.startswith("ready "), line + proc.stdout.read()[-2000:] if proc.poll() is not None else line
        return line.split()[1], port, cfg

    def ctl(self, *args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(BIN), "ctl", *args, "--timeout", "5"], env=self.env, capture_output=True,
                              text=True, timeout=90)

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    p.kill()


@pytest.fixture
def services(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path / "run"))
    s = Services(tmp_path)
    yield s
    s.stop()


def _answered(r: subprocess.CompletedProcess) -> str:
    """The ``session`` of the fake service that answered a `ctl status --json`."""
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)["session"]


@pytest.mark.slow
def test_two_services_of_one_robot_name_are_refused_and_listed(services):
    robot = f"twin{os.getpid()}"
    a, _, _ = services.start(robot, "a")
    b, _, _ = services.start(robot, "b")
    r = services.ctl("status", "--robot", robot)
    assert r.returncode == 5, r.stderr
    assert f"2 labelbot services of robot '{robot}' run on this machine" in r.stderr
    assert a in r.stderr and b in r.stderr and "--instance" in r.stderr
    # ctl abort cannot stop the wrong job: it names one
    r = services.ctl("abort", "--robot", robot, "--instance", b)
    assert r.returncode == 0 and r.stdout.splitlines()[0] == "abort: b aborted", r.stderr
    assert f"(instance {b})" in r.stdout.splitlines()[1]
    assert _answered(services.ctl("status", "--json", "--instance", a)) == "a"     # the robot from the file
    assert json.loads(services.ctl("status", "--json", "--instance", a).stdout)["aborts"] == 0
    # a unique start of the id, or its pid
    pid_b = next(i.pid for i in local_instances(robot) if i.instance == b)
    assert _answered(services.ctl("status", "--json", "--instance", str(pid_b))) == "b"
    r = services.ctl("status", "--instance", "nosuch")
    assert r.returncode == 3 and "no running labelbot service has instance 'nosuch'" in r.stderr


@pytest.mark.slow
def test_two_services_reachable_over_the_bus_are_refused(services):
    """Not on this machine's files but on the bus (b joined a's session): ctl asks who answers."""
    robot = f"bus{os.getpid()}"
    a, port_a, _ = services.start(robot, "a")
    b, _, _ = services.start(robot, "b", (f"tcp/127.0.0.1:{port_a}",))
    for path in (services.tmp / "run" / "labelbot").glob("*.json"):
        path.unlink()                                   # only the bus tells now
    r = services.ctl("status", "--robot", robot, "--connect", f"tcp/127.0.0.1:{port_a}")
    assert r.returncode == 5 and a in r.stderr and b in r.stderr, r.stderr
    r = services.ctl("status", "--json", "--robot", robot, "--connect", f"tcp/127.0.0.1:{port_a}", "--instance", b)
    assert _answered(r) == "b" and json.loads(r.stdout)["instance"]["instance"] == b


@pytest.mark.slow
def test_config_connects_where_the_file_says(services):
    """`ctl status --config FILE` answered from another service of the same robot name: no more."""
    robot = f"cfg{os.getpid()}"
    _, _, cfg_a = services.start(robot, "a")
    services.start(robot, "b")
    assert _answered(services.ctl("status", "--json", "--config", str(cfg_a))) == "a"
    # a file no service was started with: its endpoint
    port_b = next(int(i.endpoints[0].rsplit(":", 1)[1]) for i in local_instances(robot) if i.path and "b" in
                  json.loads(pathlib.Path(i.path).read_text())["config"].rsplit("/", 1)[1])
    other = services.config(robot, port_b, "copy-of-b")
    assert _answered(services.ctl("status", "--json", "--config", str(other))) == "b"


@pytest.mark.slow
def test_without_a_robot_name_the_only_service_here_answers_and_says_so(services):
    robot = instances.demo_robot_name(12345)
    a, _, _ = services.start(robot, "a")
    r = services.ctl("status")                          # the default robot name 'robot' runs nowhere
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith(f"service: robot '{robot}': labelbot test --config ") and f"(instance {a})" in r.stdout
    services.start(f"other{os.getpid()}", "b")
    r = services.ctl("status")
    assert r.returncode == 5 and "no labelbot service of robot 'robot' runs here, but 2 others do" in r.stderr


@pytest.mark.slow
def test_a_killed_service_leaves_no_service_behind(services):
    """kill -9 leaves the discovery file: readers see its process is gone and remove it."""
    robot = f"dead{os.getpid()}"
    a, _, _ = services.start(robot, "a")
    (path,) = (services.tmp / "run" / "labelbot").glob("*.json")
    services.procs[0].send_signal(signal.SIGKILL)
    services.procs[0].wait(timeout=10)
    assert path.exists()
    r = services.ctl("status", "--robot", robot)
    assert r.returncode == 3 and "no labelbot service" in r.stderr
    assert not path.exists() and local_instances(robot) == []


def test_a_reused_pid_is_not_the_service(tmp_path, monkeypatch):
    """The pid of a killed service now belongs to another process (its start time differs): stale."""
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    me = Instance.new("r1", ["tcp/127.0.0.1:7447"], "run")
    assert me.is_live()
    imposter = Instance(**{**me.to_json(), "instance": "h-1-abcd", "endpoints": ("tcp/127.0.0.1:7447",),
                           "process_start_s": me.process_start_s - 3600})
    path = instances.write_discovery(imposter)
    live = instances.write_discovery(me)
    assert [i.instance for i in local_instances("r1")] == [me.instance]
    assert not path.exists() and live.exists()
    instances.remove_discovery(me)
    assert not live.exists()


def test_the_discovery_file_follows_systemd_and_is_readable_by_all(tmp_path, monkeypatch):
    run = tmp_path / "run-labelbot"
    run.mkdir()
    monkeypatch.setenv("RUNTIME_DIRECTORY", str(run))
    me = Instance.new("r1", ["tcp/127.0.0.1:7447"], "run")
    path = instances.write_discovery(me)
    assert path == run / f"{me.instance}.json" and oct(path.stat().st_mode & 0o777) == "0o644"
    # another user's ctl (no RUNTIME_DIRECTORY, its own XDG_RUNTIME_DIR) falls back to the system dir
    monkeypatch.delenv("RUNTIME_DIRECTORY")
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    monkeypatch.setattr(instances, "SYSTEM_RUNTIME_DIR", run)
    target = find_service("r1", True, ("tcp/127.0.0.1:9",))
    assert target.endpoints == ("tcp/127.0.0.1:7447",) and target.instance == me


def test_an_instance_is_picked_by_id_start_or_pid():
    a = Instance("h-10-aaaa", "r", "h", 10, 1, 0.0)
    b = Instance("h-11-aabb", "r", "h", 11, 2, 0.0)
    assert pick_instance([a, b], "h-10-aaaa") == a and pick_instance([a, b], "11") == b
    assert pick_instance([a, b], "h-11") == b
    with pytest.raises(instances.AmbiguousService):
        pick_instance([a, b], "h-1")
    with pytest.raises(instances.UnknownInstance, match="running here"):
        pick_instance([a, b], "x")


def test_run_refuses_a_demo_robot_name(tmp_path):
    r = subprocess.run([str(BIN), "run", "--robot", "demo-4242", "--check-config"], capture_output=True, text=True,
                       timeout=120, env=dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path)))
    assert r.returncode == 2 and "has the form of labelbot demo's robot names" in r.stderr
    assert instances.is_demo_robot_name(instances.demo_robot_name())
    assert not instances.is_demo_robot_name("demo-bot")


def test_the_identity_says_who_it_is():
    me = Instance.new("turtle", ["tcp/127.0.0.1:7447"], "demo", config=__file__)
    line = me.describe()
    assert line.startswith("robot 'turtle': labelbot demo --config ") and f"pid {os.getpid()}" in line
    assert me.instance.split("-")[-2] == str(os.getpid()) and me.config == str(pathlib.Path(__file__).resolve())
    assert Instance.from_json(json.loads(json.dumps(me.to_json()))) == me
    with pytest.raises(ValueError):
        Instance.from_json({"robot": "x"})
    assert time.time() - me.started_ns / 1e9 < 60
