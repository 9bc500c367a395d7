"""`labelbot demo --scene tiny` as a real process for the end-to-end tests of its --ros2 / --foxglove."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import time

BIN = pathlib.Path(sys.executable).with_name("labelbot")


def wait_for(pred, timeout_s: float, what: str):
    """``pred()`` once it is truthy, polled every 0.3 s; AssertionError naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.3)
    raise AssertionError(f"timed out waiting for {what}")


def start_demo(tmp_path: pathlib.Path, robot: str, *flags: str) -> tuple[subprocess.Popen, int]:
    """`labelbot demo --scene tiny` with its own runtime folder; returns the process and the port its
    service session listens on (from the discovery file the demo writes)."""
    from labelbot.wire.instances import local_instances
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
    (tmp_path / "run").mkdir(exist_ok=True)
    proc = subprocess.Popen([str(BIN), "demo", "--scene", "tiny", "--robot", robot, "--out", str(tmp_path / "out"),
                             "--quiet", *flags], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    old = os.environ.get("XDG_RUNTIME_DIR")
    os.environ["XDG_RUNTIME_DIR"] = env["XDG_RUNTIME_DIR"]
    try:
        found = wait_for(lambda: local_instances(robot) or proc.poll() is not None, 120, "the demo's discovery file")
    finally:
        if old is None:
            os.environ.pop("XDG_RUNTIME_DIR", None)
        else:
            os.environ["XDG_RUNTIME_DIR"] = old
    assert isinstance(found, list), f"the demo ended early: {proc.communicate()[0][-2000:]}"
    return proc, int(found[0].endpoints[0].rsplit(":", 1)[1])


def finish_demo(proc: subprocess.Popen) -> str:
    try:
        out, _ = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0, out[-3000:]
    return out


def kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)
