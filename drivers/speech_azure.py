"""Azure Speech continuous recognition (optional extra ``labelbot[azure]``).

Config: ``key``/``region`` (or env ``AZURE_SPEECH_KEY`` / ``AZURE_SPEECH_REGION``), ``language``
(default ``en-US``), phrase hints from the :class:`Vocabulary` (a ``PhraseListGrammar``), audio from the
default microphone or a WAV file. ``recognizing`` events become partial utterances
(``is_final=False``), ``recognized`` events final ones, ``canceled`` with an error is logged, stored in
``error`` and passed to ``on_error``; a stopped session ends delivery cleanly.

``Utterance.stamp_ns`` is the end of the phrase on the host clock: ``time.time_ns()`` when recognition
started plus the result's offset + duration (Azure reports them in 100 ns ticks from the stream start).
"""
from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from labelbot.drivers.interfaces import DriverError, Sink, Speech
from labelbot.drivers.vocabulary import Vocabulary
from labelbot.wire.types import Utterance

log = logging.getLogger(__name__)

TICK_NS = 100  # Azure offsets and durations are in 100 ns ticks


def load_speech_sdk() -> Any:
    """Imports ``azure.cognitiveservices.speech`` or raises a DriverError saying how to install it."""
    try:
        import azure.cognitiveservices.speech as speechsdk  # lazy: optional dependency (Azure speech)
    except ImportError as e:
        raise DriverError("Azure speech needs the optional extra: pip install 'labelbot[azure]' "
                          f"(azure-cognitiveservices-speech): {e}") from None
    return speechsdk


class AzureSpeech(Speech):
    """Continuous cloud recognition. Nothing connects before ``start``."""

    def __init__(self, key: str | None = None, region: str | None = None, language: str = "en-US",
                 vocabulary: Vocabulary | None = None, wav_path: str | None = None,
                 on_error: Callable[[str], None] | None = None,
                 sdk_loader: Callable[[], Any] = load_speech_sdk) -> None:
        self.key = key or os.environ.get("AZURE_SPEECH_KEY")
        self.region = region or os.environ.get("AZURE_SPEECH_REGION")
        self.language = language
        self.vocabulary = vocabulary or Vocabulary.default()
        self.wav_path = wav_path
        self.on_error = on_error
        self._sdk_loader = sdk_loader
        self._recognizer: Any = None
        self._sink: Sink[Utterance] | None = None
        self._t0_ns = 0
        self._lock = threading.Lock()
        self.session_stopped = threading.Event()
        self.error: str | None = None

    def start(self, sink: Sink[Utterance]) -> None:
        missing = [n for n, v in (("key (AZURE_SPEECH_KEY)", self.key), ("region (AZURE_SPEECH_REGION)", self.region))
                   if not v]
        if missing:
            raise DriverError(f"Azure speech is missing its {' and '.join(missing)}")
        if self._recognizer is not None:
            raise DriverError("AzureSpeech already started")
        sdk = self._sdk_loader()
        try:
            speech_config = sdk.SpeechConfig(subscription=self.key, region=self.region)
            speech_config.speech_recognition_language = self.language
            if self.wav_path is not None:
                audio_config = sdk.audio.AudioConfig(filename=str(self.wav_path))
            else:
                audio_config = sdk.audio.AudioConfig(use_default_microphone=True)
            recognizer = sdk.SpeechRecognizer(speech_config=speech_config, audio_config=audio_config)
            phrases = sdk.PhraseListGrammar.from_recognizer(recognizer)
            for phrase in self.vocabulary.phrase_hints():
                phrases.addPhrase(phrase)
        except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            raise DriverError(f"Azure speech setup failed (region {self.region!r}, language "
                              f"{self.language!r}): {e}") from None
        self._sdk = sdk
        recognizer.recognizing.connect(self._on_recognizing)
        recognizer.recognized.connect(self._on_recognized)
        recognizer.canceled.connect(self._on_canceled)
        recognizer.session_stopped.connect(self._on_session_stopped)
        with self._lock:
            self._sink = sink
            self._recognizer = recognizer
            self._t0_ns = time.time_ns()
            self.session_stopped.clear()
            self.error = None
        try:
            recognizer.start_continuous_recognition_async().get()
        except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            with self._lock:
                self._sink = None
                self._recognizer = None
            raise DriverError(f"Azure speech could not start recognition: {e}") from None

    def stop(self) -> None:
        with self._lock:
            recognizer, self._recognizer = self._recognizer, None
            self._sink = None
        if recognizer is not None:
            try:
                recognizer.stop_continuous_recognition_async().get()
            except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                log.warning("Azure speech stop failed: %s", e)

    # -- SDK callbacks (called on the SDK's threads) -------------------------------------------------
    def _deliver(self, result: Any, final: bool) -> None:
        text = " ".join(str(result.text or "").split())
        if not text:
            return
        end_ticks = int(getattr(result, "offset", 0) or 0) + int(getattr(result, "duration", 0) or 0)
        with self._lock:
            sink, t0_ns = self._sink, self._t0_ns
        if sink is not None:
            sink(Utterance(stamp_ns=t0_ns + end_ticks * TICK_NS, text=text, is_final=final, source="azure",
                           confidence=None))

    def _on_recognizing(self, evt: Any) -> None:
        self._deliver(evt.result, final=False)

    def _on_recognized(self, evt: Any) -> None:
        if evt.result.reason == self._sdk.ResultReason.RecognizedSpeech:
            self._deliver(evt.result, final=True)
        elif evt.result.reason == self._sdk.ResultReason.NoMatch:
            log.info("Azure speech: audio without recognisable words")

    def _on_canceled(self, evt: Any) -> None:
        details = evt.cancellation_details
        if details.reason == self._sdk.CancellationReason.Error:
            message = f"Azure speech canceled: {details.error_details or 'no details'}"
            self.error = message
            log.error(message)
            if self.on_error is not None:
                self.on_error(message)
        else:
            log.info("Azure speech canceled: %s", details.reason)
        self.session_stopped.set()

    def _on_session_stopped(self, evt: Any) -> None:
        log.info("Azure speech session stopped")
        with self._lock:
            self._sink = None
        self.session_stopped.set()
