"""Starting ``labelbot screen`` as its own process (``labelbot demo --screen``, the tests)."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence


class ScreenProcess:
    """``labelbot screen`` in a child process; ``url`` once it serves. Use as a context manager."""

    def __init__(self, robot: str, connect: Sequence[str], port: int, config: str | None = None,
                 mute: bool = True, env: dict | None = None, echo: bool = False) -> None:
        cmd = [sys.executable, "-m", "labelbot.service.cli", "screen", "--robot", robot, "--port", str(port),
               "--log-level", "WARNING"]
        for ep in connect:
            cmd += ["--connect", ep]
        if config:
            cmd += ["--config", config]
        if mute:
            cmd.append("--mute")
        self.cmd = cmd
        self.env = dict(os.environ if env is None else env)
        self.echo = echo
        self.url: str | None = None
        self.output: list[str] = []
        self.proc: subprocess.Popen | None = None
        self._ready = threading.Event()

    def start(self, timeout_s: float = 60.0) -> "ScreenProcess":
        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=self.env)
        threading.Thread(target=self._read, name="screen-output", daemon=True).start()
        deadline = time.monotonic() + timeout_s
        while not self._ready.wait(0.1):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("labelbot screen did not start:\n" + "".join(self.output[-30:]))
        return self

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            if self.echo:
                print(line, end="", flush=True)
            if line.startswith("labelbot screen: serving "):
                self.url = line.split()[3]
                self._ready.set()

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        return self.proc.returncode

    def __enter__(self) -> "ScreenProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
