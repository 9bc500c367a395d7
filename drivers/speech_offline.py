"""Offline speech recognition with pocketsphinx, constrained by a JSGF grammar built from the vocabulary.

Audio comes from a pluggable :class:`AudioSource` (16 kHz, mono, int16 little-endian PCM). A voice
activity endpointer (``pocketsphinx.Endpointer``) cuts the stream into utterances; each utterance is
decoded against the label grammar ``start <name…> [space <owner…>] [space <place…> <number…>] end`` and
delivered as a final :class:`Utterance` (``source="pocketsphinx"``).

``Utterance.stamp_ns`` is the end of speech on the host clock: ``time.time_ns()`` at ``start()`` plus
the audio time at which the endpointer closed the utterance (for a file read faster than real time
this is a synthetic but monotonic clock).
"""
from __future__ import annotations

import abc
import logging
import math
import pathlib
import threading
import time
import wave
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

from labelbot.drivers.interfaces import DriverError, Sink, Speech
from labelbot.drivers.vocabulary import KEYWORDS, Vocabulary
from labelbot.wire.types import Utterance

if TYPE_CHECKING:   # imported where they are used: the model loads, PortAudio must be present
    from pocketsphinx import Decoder, Endpointer, Hypothesis
    from sounddevice import RawInputStream

log = logging.getLogger(__name__)

SAMPLE_RATE_HZ = 16000
SAMPLE_BYTES = 2
_BYTES_PER_S = SAMPLE_BYTES * SAMPLE_RATE_HZ
# Word insertion probability far below pocketsphinx's 0.65: fewer spurious number words (measured on
# synthetic speech: word accuracy 0.90 -> 0.95).
DEFAULT_DECODER_OPTIONS: dict[str, Any] = {"wip": 0.01}
_MARGIN_S = 0.2  # audio kept before the first and after the last speech segment of an utterance


class AudioSource(abc.ABC):
    """A stream of 16 kHz mono int16 PCM. ``open`` may raise :class:`DriverError`."""

    sample_rate_hz: int = SAMPLE_RATE_HZ

    @abc.abstractmethod
    def open(self) -> None: ...

    @abc.abstractmethod
    def blocks(self, block_bytes: int) -> Iterator[bytes]:
        """Yields blocks of exactly ``block_bytes`` (the last one may be shorter) until the end or ``close``."""

    @abc.abstractmethod
    def close(self) -> None: ...


class WavFileSource(AudioSource):
    """A 16 kHz mono 16-bit WAV file. ``realtime=True`` paces blocks at the audio rate (like a microphone)."""

    def __init__(self, path: str | pathlib.Path, realtime: bool = False) -> None:
        self.path = pathlib.Path(path)
        self.realtime = realtime
        self._wav: wave.Wave_read | None = None
        self._closed = threading.Event()

    def open(self) -> None:
        try:
            w = wave.open(str(self.path), "rb")
        except FileNotFoundError:
            raise DriverError(f"audio file not found: {self.path}") from None
        except (wave.Error, EOFError) as e:
            raise DriverError(f"audio file {self.path} is not a readable WAV file: {e}") from None
        problems = []
        if w.getframerate() != SAMPLE_RATE_HZ:
            problems.append(f"rate {w.getframerate()} Hz (need {SAMPLE_RATE_HZ})")
        if w.getnchannels() != 1:
            problems.append(f"{w.getnchannels()} channels (need 1)")
        if w.getsampwidth() != SAMPLE_BYTES:
            problems.append(f"{8 * w.getsampwidth()}-bit samples (need 16)")
        if problems:
            w.close()
            raise DriverError(f"audio file {self.path}: {', '.join(problems)}; convert with "
                              f"'sox in.wav -r 16000 -c 1 -b 16 out.wav'")
        self._wav = w
        self._closed.clear()

    def blocks(self, block_bytes: int) -> Iterator[bytes]:
        if self._wav is None:
            raise DriverError("WavFileSource.blocks() called before open()")
        n_samples = block_bytes // SAMPLE_BYTES
        block_s = n_samples / SAMPLE_RATE_HZ
        t_next = time.monotonic()
        while not self._closed.is_set():
            data = self._wav.readframes(n_samples)
            if not data:
                return
            if self.realtime:
                t_next += block_s
                self._closed.wait(max(0.0, t_next - time.monotonic()))
            yield data

    def close(self) -> None:
        self._closed.set()
        if self._wav is not None:
            self._wav.close()
            self._wav = None


class MicrophoneSource(AudioSource):
    """The default (or named) input device through ``sounddevice``; needs PortAudio and a microphone."""

    def __init__(self, device: int | str | None = None) -> None:
        self.device = device
        self._stream: RawInputStream | None = None
        self._closed = threading.Event()

    def open(self) -> None:
        try:
            import sounddevice  # needs the PortAudio shared library  # lazy: optional dependency (a microphone)
        except (ImportError, OSError) as e:
            raise DriverError(f"microphone input needs the 'sounddevice' package and PortAudio "
                              f"(apt install libportaudio2): {e}") from None
        try:
            self._stream = stream = sounddevice.RawInputStream(samplerate=SAMPLE_RATE_HZ, channels=1,
                                                               dtype="int16", device=self.device)
            stream.start()
        except Exception as e:  # PortAudioError and ValueError for a bad device  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            raise DriverError(f"cannot open microphone {self.device!r} at {SAMPLE_RATE_HZ} Hz mono: {e}") from None
        self._closed.clear()

    def blocks(self, block_bytes: int) -> Iterator[bytes]:
        stream = self._stream
        if stream is None:
            raise DriverError("MicrophoneSource.blocks() called before open()")
        n_samples = block_bytes // SAMPLE_BYTES
        while not self._closed.is_set():
            data, _overflowed = stream.read(n_samples)
            yield bytes(data)

    def close(self) -> None:
        self._closed.set()
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
            self._stream = None


def _jsgf_alternatives(phrases: tuple[str, ...] | list[str]) -> str:
    return " | ".join(phrases)


def build_jsgf(vocab: Vocabulary) -> str:
    """The label grammar as JSGF: ``start <name> [space <owner>] [space <place> <number>*] end``."""
    rules = ["#JSGF V1.0;", "grammar labelbot;"]
    label = "start <name>"
    rules.append(f"<name> = {_jsgf_alternatives(vocab.names)};")
    if vocab.owners:
        rules.append(f"<owner> = {_jsgf_alternatives(vocab.owners)};")
        label += " [space <owner>]"
    if vocab.places:
        if vocab.numbers:
            rules.append(f"<number> = {_jsgf_alternatives(vocab.number_words)};")
            rules.append(f"<place> = ({_jsgf_alternatives(vocab.places)}) <number>*;")
        else:
            rules.append(f"<place> = {_jsgf_alternatives(vocab.places)};")
        label += " [space <place>]"
    rules.append(f"public <label> = {label} end;")
    return "\n".join(rules) + "\n"


class PocketSphinxSpeech(Speech):
    """Grammar-constrained offline recogniser. Construct cheaply; the model loads in ``start``.

    ``vad_mode`` 0..3 is the endpointer's aggressiveness, ``vad_window_s`` the decision window;
    ``min_speech_s`` drops shorter blips (coughs, clicks). Pauses shorter than ``max_pause_s`` inside a
    label do not split it. ``decoder_options`` are extra pocketsphinx config values (e.g. ``wip``).
    """

    def __init__(self, source: AudioSource, vocabulary: Vocabulary | None = None, vad_mode: int = 0,
                 vad_window_s: float = 0.3, vad_ratio: float = 0.9, min_speech_s: float = 0.3,
                 max_pause_s: float = 1.0, max_utterance_s: float = 20.0,
                 decoder_options: dict[str, Any] | None = None,
                 hmm_dir: str | None = None, dict_path: str | None = None) -> None:
        if not 0 <= vad_mode <= 3:
            raise ValueError(f"vad_mode must be 0..3, got {vad_mode}")
        if vad_window_s <= 0 or not 0 < vad_ratio < 1:
            raise ValueError(f"vad_window_s must be > 0 and vad_ratio in (0, 1), got {vad_window_s}, {vad_ratio}")
        self.source = source
        self.vocabulary = vocabulary or Vocabulary.default()
        self.vad_mode = vad_mode
        self.vad_window_s = vad_window_s
        self.vad_ratio = vad_ratio
        self.min_speech_s = min_speech_s
        self.max_pause_s = max_pause_s
        self.max_utterance_s = max_utterance_s
        self.decoder_options = {**DEFAULT_DECODER_OPTIONS, **(decoder_options or {})}
        self._last_confidence: float | None = None
        self.hmm_dir = hmm_dir
        self.dict_path = dict_path
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self._lock = threading.Lock()
        self.error: BaseException | None = None  # set if the capture thread died

    # -- setup ---------------------------------------------------------------------------------
    def _make_decoder(self) -> Decoder:
        import pocketsphinx  # lazy: start-up cost (the offline recogniser's model)

        hmm = self.hmm_dir or pocketsphinx.get_model_path("en-us/en-us")
        dic = self.dict_path or pocketsphinx.get_model_path("en-us/cmudict-en-us.dict")
        try:
            decoder = pocketsphinx.Decoder(hmm=hmm, dict=dic, lm=None, loglevel="FATAL", **self.decoder_options)
        except Exception as e:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
            raise DriverError(f"pocketsphinx could not load the acoustic model {hmm} / dictionary {dic}: {e}") from None
        missing = []
        for word in self.vocabulary.words():
            phones = self.vocabulary.pronunciations.get(word)
            if phones is not None:
                try:
                    decoder.add_word(word, phones, update=False)
                except RuntimeError as e:
                    raise DriverError(f"pronunciation {phones!r} for {word!r} rejected: {e}") from None
            elif decoder.lookup_word(word) is None:
                missing.append(word)
        if missing:
            raise DriverError(f"words not in the pocketsphinx dictionary and without a pronunciation in the "
                              f"vocabulary: {', '.join(missing)} (add them under [pronunciations])")
        try:
            decoder.add_jsgf_string(name="label", jsgf_string=build_jsgf(self.vocabulary))
            decoder.activate_search("label")
        except (ValueError, RuntimeError, KeyError) as e:
            raise DriverError(f"pocketsphinx rejected the label grammar: {e}") from None
        return decoder

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self, sink: Sink[Utterance]) -> None:
        with self._lock:
            if self._thread is not None:
                raise DriverError("PocketSphinxSpeech already started")
            import pocketsphinx  # lazy: start-up cost (the offline recogniser's model)

            decoder = self._make_decoder()
            endpointer = pocketsphinx.Endpointer(window=self.vad_window_s, ratio=self.vad_ratio,
                                                 vad_mode=self.vad_mode, sample_rate=SAMPLE_RATE_HZ)
            self.source.open()
            self._stopping.clear()
            self.error = None
            self._thread = threading.Thread(target=self._run, args=(sink, decoder, endpointer),
                                            name="speech-pocketsphinx", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        with self._lock:
            self._stopping.set()
            self.source.close()
            if self._thread is not None:
                self._thread.join()
                self._thread = None

    def wait(self, timeout_s: float | None = None) -> bool:
        """Blocks until the source is exhausted (file sources); True if the thread has ended."""
        t = self._thread
        if t is None:
            return True
        t.join(timeout_s)
        return not t.is_alive()

    # -- worker ----------------------------------------------------------------------------------
    def _run(self, sink: Sink[Utterance], decoder: Decoder, endpointer: Endpointer) -> None:
        """Groups VAD segments into one utterance until ``max_pause_s`` of silence passes or
        ``max_utterance_s`` is reached (a grammar decode of partial audio always "completes" the label,
        so the closing ``end`` cannot tell that the speaker is done). The decoder sees the raw audio
        from the first segment's start to the last one's end (pauses included). Each closed segment that
        does not complete the label gives a partial (``is_final=False``) result."""
        t0_ns = time.time_ns()

        def emit(pcm: bytes, end_s: float, final: bool) -> None:
            text = self._decode(decoder, pcm)
            if text is not None:
                sink(Utterance(stamp_ns=t0_ns + int(round(end_s * 1e9)), text=text, is_final=final,
                               source="pocketsphinx", confidence=self._last_confidence))

        grouper = _SegmentGrouper(endpointer, emit, keep_s=2.0 * self.vad_window_s + _MARGIN_S,
                                  max_pause_s=self.max_pause_s, max_utterance_s=self.max_utterance_s)
        try:
            for block in self.source.blocks(endpointer.frame_bytes):
                if self._stopping.is_set():
                    return
                if not grouper.feed(block):
                    break
            if not self._stopping.is_set():
                grouper.finish()
        except Exception as e:  # keep the reason for the owner; the thread must not die silently
            self.error = e
            log.exception("pocketsphinx speech thread failed")

    def _decode(self, decoder: Decoder, pcm: bytes) -> str | None:
        duration_s = len(pcm) / (SAMPLE_BYTES * SAMPLE_RATE_HZ)
        if duration_s < self.min_speech_s:
            log.debug("dropped %.2f s blip", duration_s)
            return None
        decoder.start_utt()
        decoder.process_raw(pcm, full_utt=True)
        decoder.end_utt()
        hyp = decoder.hyp()
        if hyp is None or not hyp.hypstr.strip():
            log.info("no label recognised in %.2f s of speech", duration_s)
            return None
        self._last_confidence = _posterior(decoder, hyp)
        return " ".join(hyp.hypstr.split())


class _SegmentGrouper:
    """The endpointer's speech segments -> utterances, block by block: the audio an open utterance may
    still need (``history``, whose first byte is at audio time ``history_t0_s``), the open utterance's
    span, and when to decode it (``emit(pcm, end_s, final)``)."""

    def __init__(self, endpointer: Endpointer, emit: Callable[[bytes, float, bool], None], *, keep_s: float,
                 max_pause_s: float, max_utterance_s: float) -> None:
        self.endpointer = endpointer
        self.emit = emit
        self.keep_s = keep_s
        self.max_pause_s = max_pause_s
        self.max_utterance_s = max_utterance_s
        self.history = bytearray()
        self.history_t0_s = 0.0
        self.audio_s = 0.0                      # audio time read so far
        self.utt_start_s: float | None = None   # start of the open utterance
        self.utt_end_s = 0.0                    # end of its last closed segment

    def feed(self, block: bytes) -> bool:
        """One block of audio; False when it was the stream's last (a short block)."""
        ep = self.endpointer
        self.history += block
        self.audio_s += len(block) / _BYTES_PER_S
        was_in_speech = ep.in_speech
        if len(block) < ep.frame_bytes:
            if was_in_speech and ep.end_stream(block) is not None:
                if self.utt_start_s is None:
                    self.utt_start_s = ep.speech_start
                self.utt_end_s = self.audio_s
            return False
        if ep.process(block) is None:
            if self.utt_start_s is not None and self.audio_s - self.utt_end_s >= self.max_pause_s:
                self._deliver(final=True)
        elif not was_in_speech and ep.in_speech:
            if self.utt_start_s is None:
                self.utt_start_s = ep.speech_start
        elif was_in_speech and not ep.in_speech:
            self.utt_end_s = ep.speech_end
            log.debug("speech segment ends at %.2f s", self.utt_end_s)
            self._deliver(final=self.utt_end_s - (self.utt_start_s or 0.0) >= self.max_utterance_s)
        self._forget()
        return True

    def finish(self) -> None:
        """The stream ended: an open utterance is decoded as final."""
        if self.utt_start_s is not None:
            if self.endpointer.in_speech:
                self.utt_end_s = self.audio_s
            self._deliver(final=True)

    def _clip(self, a_s: float, b_s: float) -> bytes:
        a = max(0, int((a_s - self.history_t0_s) * SAMPLE_RATE_HZ)) * SAMPLE_BYTES
        b = max(0, int((b_s - self.history_t0_s) * SAMPLE_RATE_HZ)) * SAMPLE_BYTES
        return bytes(self.history[a:b])

    def _deliver(self, final: bool) -> None:
        assert self.utt_start_s is not None
        pcm = self._clip(self.utt_start_s - _MARGIN_S, min(self.audio_s, self.utt_end_s + _MARGIN_S))
        self.emit(pcm, self.utt_end_s, final)
        if final:
            self.utt_start_s = None

    def _forget(self) -> None:
        """Drops the audio no open utterance can need."""
        start_s = self.utt_start_s
        horizon_s = (start_s - _MARGIN_S) if start_s is not None else self.audio_s - self.keep_s
        drop = int(max(0.0, horizon_s - self.history_t0_s) * SAMPLE_RATE_HZ) * SAMPLE_BYTES
        if drop:
            del self.history[:drop]
            self.history_t0_s += drop / _BYTES_PER_S


def _posterior(decoder: Decoder, hyp: Hypothesis) -> float | None:
    """Hypothesis posterior in 0..1 when pocketsphinx computed one, else None."""
    try:
        p = float(decoder.logmath.exp(hyp.prob))
    except Exception:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
        return None
    return p if math.isfinite(p) and 0.0 <= p <= 1.0 else None


__all__ = ["AudioSource", "WavFileSource", "MicrophoneSource", "PocketSphinxSpeech", "build_jsgf", "KEYWORDS"]
