"""`labelbot run` as a real process without hardware, for the tests: replayed real RGB-D frames
(tests/data/rgbd_slambook2), the real MediaPipe model, typed speech on stdin, SLAM over zenoh, no base."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import time

BIN = pathlib.Path(sys.executable).with_name("labelbot")


def replay_config(tmp_path: pathlib.Path, data_dir: pathlib.Path, robot: str, port: int,
                  rate_hz: float = 10.0, hands_extra: str = "", extra: str = "") -> pathlib.Path:
    """A config file for a hardware-free service of ``robot`` listening on ``tcp/127.0.0.1:<port>``;
    ``hands_extra`` goes into [hands], ``extra`` (whole sections) at the end."""
    cfg = tmp_path / "labelbot.toml"
    cfg.write_text(f"""
[robot]
name = "{robot}"
[zenoh]
listen = ["tcp/127.0.0.1:{port}"]
[camera]
driver = "replay"
[camera.options]
folder = "{(data_dir / 'rgbd_slambook2').as_posix()}"
rate_hz = {rate_hz}
loop = true
restamp = true
[hands]
driver = "mediapipe"
{hands_extra}
[speech]
driver = "typed"
[slam]
driver = "zenoh"
[base]
driver = "none"
[dataset]
root = "{(tmp_path / 'data').as_posix()}"
{extra}
""")
    return cfg


def start(cfg: pathlib.Path, tmp_path: pathlib.Path, *args: str, output: bool = True) -> tuple[subprocess.Popen, dict]:
    """`labelbot run --config cfg [args]` with its own runtime folder; returns (process, env). With
    ``output`` its stdin and its log (stdout + stderr) are pipes the test must read; else both go nowhere."""
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
    pipe = subprocess.PIPE if output else subprocess.DEVNULL
    proc = subprocess.Popen([str(BIN), "run", "--config", str(cfg), *args], stdin=pipe,
                            stdout=pipe, stderr=subprocess.STDOUT if output else subprocess.DEVNULL, env=env, text=True)
    return proc, env


def ctl(env: dict, robot: str, *args: str, timeout: float = 60) -> tuple[int, str, str]:
    """`labelbot ctl ARGS --robot ROBOT` as a process: (exit code, stdout, stderr)."""
    out = subprocess.run([str(BIN), "ctl", *args, "--robot", robot, "--timeout", "5"], env=env,
                         capture_output=True, text=True, timeout=timeout)
    return out.returncode, out.stdout, out.stderr


def wait_status(env: dict, robot: str, pred, timeout_s: float = 60.0) -> dict:
    """The service's `ctl status --json` once ``pred`` holds for it; AssertionError with the last one."""
    deadline, last = time.monotonic() + timeout_s, None
    while time.monotonic() < deadline:
        rc, out, _ = ctl(env, robot, "status", "--json")
        if rc == 0:
            last = json.loads(out)
            if pred(last):
                return last
        time.sleep(0.5)
    raise AssertionError(f"status never matched; last: {last}")
