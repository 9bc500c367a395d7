"""Logs a person can read: labelbot's own INFO, third-party chatter only with ``--log-level debug``.

Two kinds of noise are quieted below debug level:

* Python loggers of libraries (``transitions`` logs three INFO lines per state change; absl);
* the native (C++) logs MediaPipe and LiteRT write straight to file descriptor 2 — ``INFO: [...cc:36]
  Creating LiteRT environment``, ``W0000 00:00:… inference_runner_litert.cc:…`` and friends. They
  bypass Python, so :func:`quiet_native_logs` puts a filter on fd 2: a pipe read by a thread that
  forwards every line except glog INFO/WARNING lines and LiteRT ``INFO:`` lines. glog errors, Python
  tracebacks and everything else pass unchanged; at exit the pipe is drained before the process ends.
"""
from __future__ import annotations

import atexit
import logging
import os
import re
import sys
import threading

FORMAT = "%(asctime)s %(name)s %(levelname)s %(message)s"
THIRD_PARTY = ("transitions", "absl", "matplotlib", "PIL", "open3d")
# LiteRT's own logger ("INFO: [environment.cc:36] …", "INFO: Created TensorFlow Lite XNNPACK delegate …"),
# glog INFO / WARNING ("I0000 00:00:1797….123 8696 file.cc:12] …", "W0000 …") and glog's preamble
NATIVE_NOISE = re.compile(rb"^(INFO: |[IW]\d{4} \d\d:\d\d:[\d.]+ +\d+ \S+:\d+\] |WARNING: Logging before InitGoogle)")

_filter: _FdFilter | None = None


def setup_logging(level: str = "info", fmt: str = FORMAT) -> None:
    """Root logging at ``level``; below debug, third-party INFO and native noise are filtered out."""
    numeric = getattr(logging, level.upper())
    logging.basicConfig(level=numeric, format=fmt)
    quiet = numeric > logging.DEBUG
    for name in THIRD_PARTY:
        logging.getLogger(name).setLevel(logging.WARNING if quiet else logging.NOTSET)
    if quiet:
        quiet_native_logs()


def is_native_noise(line: bytes) -> bool:
    return bool(NATIVE_NOISE.match(line))


class _FdFilter:
    def __init__(self) -> None:
        sys.stderr.flush()
        self.original = os.dup(2)
        read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 2)
        os.close(write_fd)
        self.read_fd = read_fd
        self.thread = threading.Thread(target=self._pump, name="stderr-filter", daemon=True)
        self.thread.start()
        atexit.register(self.close)

    def _pump(self) -> None:
        pending = b""
        while True:
            try:
                chunk = os.read(self.read_fd, 65536)
            except OSError:
                chunk = b""
            if not chunk:
                break
            pending += chunk
            *lines, pending = pending.split(b"\n")
            out = b"".join(line + b"\n" for line in lines if not is_native_noise(line))
            if out:
                self._write(out)
        if pending and not is_native_noise(pending):
            self._write(pending)
        os.close(self.read_fd)

    def _write(self, data: bytes) -> None:
        try:
            os.write(self.original, data)
        except OSError:
            pass

    def close(self) -> None:
        """Puts the original fd 2 back and forwards what is still in the pipe."""
        try:
            sys.stderr.flush()
        except (OSError, ValueError):
            pass
        os.dup2(self.original, 2)  # closes the pipe's last write end here: the pump sees end of file
        self.thread.join(timeout=2.0)


def quiet_native_logs() -> None:
    """Filters MediaPipe/LiteRT native INFO and warnings out of fd 2 (once per process)."""
    global _filter
    if _filter is not None:
        return
    try:
        _filter = _FdFilter()
    except OSError:  # no fd 2 (a daemon without stderr): nothing to filter
        _filter = None
