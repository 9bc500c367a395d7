"""Spoken prompts: one speech process at a time, never talking over itself.

A prompt that arrives while the robot is speaking waits; if several arrive meanwhile only the newest
is spoken (the older ones are out of date by then). The command is the ``[screen] tts`` list with the
text appended, e.g. ``espeak-ng -s 150 "Point at P0"`` (offline). ``mute`` or an empty command: silent.
``tts = ["azure"]`` speaks with Azure's neural voices instead (the ``azure`` extra; the key and region
come from the environment variables that ``[speech] azure_key_env`` / ``azure_region_env`` name, the
voice's language is ``[speech] language``), through the default audio output.
"""
from __future__ import annotations

import logging
import os
import shutil
import subprocess
import threading
import time
from collections.abc import Sequence
from typing import Any

from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.speech_azure import load_speech_sdk

log = logging.getLogger("labelbot.screen.tts")


class AzureVoice:
    """Azure text-to-speech: one prompt at a time, stoppable. ``sdk`` is the imported SDK module."""

    def __init__(self, sdk: Any, key: str, region: str, language: str) -> None:
        self.sdk = sdk
        config = sdk.SpeechConfig(subscription=key, region=region)
        config.speech_synthesis_language = language
        self.synthesizer = sdk.SpeechSynthesizer(speech_config=config)

    def speak(self, text: str) -> None:
        result = self.synthesizer.speak_text_async(text).get()
        if result.reason != self.sdk.ResultReason.SynthesizingAudioCompleted:
            details = getattr(result, "cancellation_details", None)
            log.warning("Azure text-to-speech failed: %s", getattr(details, "error_details", None) or result.reason)

    def stop(self) -> None:
        self.synthesizer.stop_speaking_async()


def azure_voice(key_env: str, region_env: str, language: str, sdk: Any = None) -> AzureVoice:
    """The Azure voice from the environment; ValueError naming the missing variable or extra."""
    key, region = os.environ.get(key_env), os.environ.get(region_env)
    if not key or not region:
        raise ValueError(f"[screen] tts = [\"azure\"] needs ${key_env} and ${region_env} set")
    if sdk is None:
        try:
            sdk = load_speech_sdk()
        except DriverError as exc:
            raise ValueError(str(exc)) from None
    return AzureVoice(sdk, key, region, language)


class Speaker:
    def __init__(self, command: Sequence[str], mute: bool = False, voice: AzureVoice | None = None) -> None:
        self.command = tuple(command)
        self.voice = voice
        self.enabled = (bool(self.command) or voice is not None) and not mute
        if self.enabled and voice is None and shutil.which(self.command[0]) is None:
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
            if text is None:           # (not stopping: wait_for saw a text)
                continue
            start = time.monotonic()
            if self.voice is not None:
                try:
                    self.voice.speak(text)
                except Exception as exc:  # noqa: BLE001 - a voice must never stop the screen
                    log.warning("text-to-speech failed: %s", exc)
                self.spoken.append((start, time.monotonic(), text))
                del self.spoken[:-50]
                continue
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
        if self.voice is not None:
            try:
                self.voice.stop()
            except Exception:  # noqa: BLE001 - closing goes on
                pass
        if self._thread is not None:
            self._thread.join(timeout=5)
