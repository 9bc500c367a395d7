"""Typed text as speech: lines from a stream (stdin, a file, any iterable of str) or ``feed()`` calls.

Each non-blank line becomes a final ``Utterance(source="typed")`` stamped with ``time.time_ns()``
when it is read (or the given ``stamp_ns``). ``feed`` is thread-safe (a zenoh subscriber may call it).
"""
from __future__ import annotations

import logging
import sys
import threading
import time
from collections.abc import Iterable

from labelbot.drivers.interfaces import DriverError, Sink, Speech
from labelbot.wire.types import Utterance

log = logging.getLogger(__name__)


class TypedSpeech(Speech):
    """``lines=None`` delivers only what ``feed`` is given; ``TypedSpeech.from_stdin()`` reads the terminal."""

    def __init__(self, lines: Iterable[str] | None = None, source: str = "typed") -> None:
        self.lines = lines
        self.source = source
        self._sink: Sink[Utterance] | None = None
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def from_stdin(cls) -> "TypedSpeech":
        return cls(sys.stdin)

    def start(self, sink: Sink[Utterance]) -> None:
        with self._lock:
            if self._sink is not None:
                raise DriverError("TypedSpeech already started")
            self._sink = sink
            self._stopping.clear()
        if self.lines is not None:
            self._thread = threading.Thread(target=self._read, name="speech-typed", daemon=True)
            self._thread.start()

    def feed(self, text: str, stamp_ns: int | None = None) -> bool:
        """Delivers one line; returns False (and delivers nothing) for blank text. Thread-safe."""
        if not isinstance(text, str):
            raise TypeError(f"typed text must be str, got {type(text).__name__}")
        clean = " ".join(text.split())
        if not clean:
            return False
        with self._lock:
            sink = self._sink
            if sink is None:
                raise DriverError("TypedSpeech.feed() before start() or after stop()")
            sink(Utterance(stamp_ns=time.time_ns() if stamp_ns is None else int(stamp_ns), text=clean,
                           is_final=True, source=self.source, confidence=None))
        return True

    def _read(self) -> None:
        assert self.lines is not None
        try:
            for line in self.lines:
                if self._stopping.is_set():
                    break
                self.feed(line)
        except DriverError:
            pass  # stopped while a line was being delivered
        except Exception:
            log.exception("typed speech input failed")

    def wait(self, timeout_s: float | None = None) -> bool:
        """Blocks until the line stream is exhausted; True if it is."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout_s)
        return not t.is_alive()

    def stop(self) -> None:
        """Stops delivery. A reader blocked on a terminal line is left to end on its own (daemon thread)."""
        self._stopping.set()
        with self._lock:
            self._sink = None
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(0.5)
            if not t.is_alive():
                self._thread = None
