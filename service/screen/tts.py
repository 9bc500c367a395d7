"""Spoken prompts: one speech process at a time, never talking over itself.

A prompt that arrives while the robot is speaking waits; if several arrive meanwhile only the newest
is spoken (the older ones are out of date by then). The command is the ``[screen] tts`` list with the
text appended, e.g. ``espeak-ng -s 150 "Point at P0"`` (offline). ``mute`` or an empty command: silent.
"""
from __future__ import annotations

import logging
import shutil
import subprocess
import threading
import time
from collections.abc import Sequence

log = logging.getLogger("labelbot.screen.tts")


class Speaker:
    def __init__(self, command: Sequence[str], mute: bool = False) -> None:
        self.command = tuple(command)
        self.enabled = bool(self.command) and not mute
        if self.enabled and shutil.which(self.command[0]) is None:
            log.warning("text-to-speech command %r is not installed; prompts are shown but not spoken",
                        self.command[0])
            self.enabled = False
        self.spoken: list[tuple[float, float, str]] = []   # (start, end monotonic s, text), newest last
        self._next: str | None = None
        self._cond = threading.Condition()
        self._stopping = False
        self._proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="labelbot-tts", daemon=True)
            self._thread.start()

    def say(self, text: str) -> None:
        text = " ".join(str(text).split())
        if not self.enabled or not text:
            return
        with self._cond:
            self._next = text          # replaces a prompt that has not been spoken yet
            self._cond.notify()

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or self._next is not None)
                if self._stopping:
                    return
                text, self._next = self._next, None
            start = time.monotonic()
            try:
                proc = subprocess.Popen([*self.command, text], stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
                with self._cond:
                    self._proc = proc
                _, err = proc.communicate()
                if proc.returncode not in (0, -15) and err:
                    log.warning("text-to-speech failed (%d): %s", proc.returncode, err.decode(errors="replace")[-200:])
            except OSError as exc:
                log.warning("text-to-speech could not run: %s", exc)
            finally:
                with self._cond:
                    self._proc = None
            self.spoken.append((start, time.monotonic(), text))
            del self.spoken[:-50]

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            proc = self._proc
            self._cond.notify_all()
        if proc is not None and proc.poll() is None:
            proc.terminate()
        if self._thread is not None:
            self._thread.join(timeout=5)
