"""`labelbot run` as a real process (replayed real RGB-D frames, the real MediaPipe model, typed
speech, SLAM over zenoh) controlled by `labelbot ctl` as another real process."""
from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import service_util as su_run

from labelbot.wire.bus import free_port

BIN = pathlib.Path(sys.executable).with_name("labelbot")


@pytest.fixture()
def service(tmp_path, data_dir):
    port = free_port()
    robot = f"t{os.getpid()}"
    cfg = su_run.replay_config(tmp_path, data_dir, robot, port)
    proc, env = su_run.start(cfg, tmp_path)
    yield proc, robot, env
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=10)


def test_run_serves_ctl_and_follows_remote_commands(service):
    proc, robot, env = service
    # ctl finds the service without endpoint flags (runtime file), and sees the inputs
    st = su_run.wait_status(env, robot, lambda s: s["drivers"].get("camera") == "in-process"
                     and s["drivers"].get("hands") == "in-process")
    assert st["state"] == "idle" and st["points"] == 0 and st["views_saved"] == 0
    assert set(st["drivers"]) == {"camera", "hands", "speech", "slam"}
    assert st["drivers"]["slam"] == "missing"  # nobody publishes SLAM poses in this test
    # a typed label over the control channel goes through the real grammar
    rc, out, err = su_run.ctl(env, robot, "label", "start multimeter space park space room one zero four end")
    assert rc == 0, err
    st = su_run.wait_status(env, robot, lambda s: s["state"] == "touch")     # the default teach: one touch
    assert (st["object"], st["owner"], st["place"]) == ("multimeter", "park", "room 104")
    assert st["prompt"] == "Touch the multimeter and close your left hand."
    rc, out, err = su_run.ctl(env, robot, "abort")
    assert rc == 0, err
    su_run.wait_status(env, robot, lambda s: s["state"] == "idle")
    rc, out, err = su_run.ctl(env, robot, "shutdown")
    assert rc == 0, err
    assert proc.wait(timeout=30) == 0


def test_run_stops_cleanly_on_sigterm(service):
    proc, robot, env = service
    su_run.wait_status(env, robot, lambda s: s["state"] == "idle")
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0
    rc, out, err = su_run.ctl(env, robot, "status")
    assert rc == 3 and "no labelbot service" in err


def test_run_rejects_a_bad_config_naming_the_key(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[camera]\ndriver = "kinnect"\n')
    out = subprocess.run([str(BIN), "run", "--config", str(cfg)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "[camera] driver: 'kinnect' is not one of" in out.stderr


REPO = pathlib.Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "deploy" / "examples" / "replay.toml"
NOISE = ("LiteRT", "XNNPACK", "inference_runner", "transitions.core", "InitGoogle", "Traceback")


def test_shipped_replay_example_runs_without_hardware(tmp_path):
    """deploy/examples/replay.toml as shipped (only the port changed, so parallel runs do not clash),
    run from a folder holding tests/data: reaches the dialog, answers ctl with the camera alive,
    says what it waits for, and keeps third-party INFO out of the log."""
    port = free_port()
    text = EXAMPLE.read_text()
    assert "port = 7447" in text
    cfg = tmp_path / "replay.toml"
    cfg.write_text(text.replace("port = 7447", f"port = {port}"))
    (tmp_path / "tests").mkdir()
    (tmp_path / "tests" / "data").symlink_to(REPO / "tests" / "data")
    robot = f"ex{os.getpid()}"
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
    (tmp_path / "run").mkdir()
    check = subprocess.run([str(BIN), "run", "--config", str(cfg), "--check-config"], cwd=tmp_path, env=env,
                           capture_output=True, text=True, timeout=60)
    assert check.returncode == 0 and "config OK" in check.stdout, check.stderr
    proc = subprocess.Popen([str(BIN), "run", "--config", str(cfg), "--robot", robot, "--waiting-every", "2"],
                            cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            env=env, text=True)
    try:
        st = su_run.wait_status(env, robot, lambda s: s["drivers"].get("camera") == "in-process"
                         and "camera" not in s["stale_inputs"] and s["state"] == "idle")
        assert st["drivers"]["slam"] == "missing"
        proc.stdin.write("start multimeter space park end\n")  # typed speech on stdin
        proc.stdin.flush()
        su_run.wait_status(env, robot, lambda s: s["state"] == "touch" and s["object"] == "multimeter")
        time.sleep(2.5)
        rc, out, err = su_run.ctl(env, robot, "shutdown")
        assert rc == 0, err
        log, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, log
    assert "waiting for a SLAM pose on labelbot/" in log
    assert "waiting for" in log and "a spoken label" in log
    assert "the person to touch the multimeter and close the left hand" in log
    for word in NOISE:
        assert word not in log, f"{word!r} in the log:\n{log}"
    assert sum("[touch]" in line for line in log.splitlines()) == 1  # one line per state change


@pytest.mark.parametrize("command", [["run"], ["driver", "camera"]])
def test_a_bad_driver_option_is_one_line_naming_the_key(tmp_path, command):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[camera]\ndriver = "replay"\n[camera.options]\npath = "rec"\n[speech]\ndriver = "typed"\n')
    out = subprocess.run([str(BIN), *command, "--config", str(cfg)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "Traceback" not in out.stderr, out.stderr
    assert "[camera.options] path: unknown option of driver 'replay'; its options are folder" in out.stderr
