"""Azure speech wiring, with ONLY the vendor SDK replaced by a fake module object (no cloud calls)."""
from __future__ import annotations

import enum
import types

import pytest

from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.speech_azure import AzureSpeech, load_speech_sdk
from labelbot.drivers.vocabulary import Vocabulary


class ResultReason(enum.Enum):
    RecognizingSpeech = 2
    RecognizedSpeech = 3
    NoMatch = 0


class CancellationReason(enum.Enum):
    Error = 1
    EndOfStream = 2


class Signal:
    def __init__(self):
        self.handlers = []

    def connect(self, fn):
        self.handlers.append(fn)

    def fire(self, evt):
        for fn in self.handlers:
            fn(evt)


class Future:
    def __init__(self, fn=None):
        self.fn = fn

    def get(self):
        if self.fn:
            self.fn()


def make_fake_sdk(fail_start: bool = False):
    made = types.SimpleNamespace(configs=[], audio=[], recognizers=[], phrases=[])

    class SpeechConfig:
        def __init__(self, subscription, region):
            self.subscription, self.region = subscription, region
            self.speech_recognition_language = None
            made.configs.append(self)

    class AudioConfig:
        def __init__(self, use_default_microphone=False, filename=None):
            self.use_default_microphone, self.filename = use_default_microphone, filename
            made.audio.append(self)

    class SpeechRecognizer:
        def __init__(self, speech_config, audio_config):
            self.speech_config, self.audio_config = speech_config, audio_config
            self.recognizing, self.recognized = Signal(), Signal()
            self.canceled, self.session_stopped = Signal(), Signal()
            self.running = False
            made.recognizers.append(self)

        def start_continuous_recognition_async(self):
            def go():
                if fail_start:
                    raise RuntimeError("connection refused")
                self.running = True
            return Future(go)

        def stop_continuous_recognition_async(self):
            return Future(lambda: setattr(self, "running", False))

    class PhraseListGrammar:
        def __init__(self):
            self.phrases = []
            made.phrases.append(self)

        @classmethod
        def from_recognizer(cls, recognizer):
            return cls()

        def addPhrase(self, phrase):
            self.phrases.append(phrase)

    sdk = types.SimpleNamespace(SpeechConfig=SpeechConfig, audio=types.SimpleNamespace(AudioConfig=AudioConfig),
                                SpeechRecognizer=SpeechRecognizer, PhraseListGrammar=PhraseListGrammar,
                                ResultReason=ResultReason, CancellationReason=CancellationReason)
    return sdk, made


def result(text, reason, offset_ticks=0, duration_ticks=0):
    return types.SimpleNamespace(result=types.SimpleNamespace(text=text, reason=reason, offset=offset_ticks,
                                                              duration=duration_ticks))


def test_events_become_utterances_with_stamps():
    sdk, made = make_fake_sdk()
    vocab = Vocabulary(names=["multimeter", "tea pack"], owners=["park"], places=["room"])
    got = []
    speech = AzureSpeech(key="k123", region="westeurope", language="en-GB", vocabulary=vocab,
                         sdk_loader=lambda: sdk)
    speech.start(got.append)
    cfg, rec = made.configs[0], made.recognizers[0]
    assert (cfg.subscription, cfg.region, cfg.speech_recognition_language) == ("k123", "westeurope", "en-GB")
    assert made.audio[0].use_default_microphone and rec.running
    assert made.phrases[0].phrases == ["start", "space", "end", "multimeter", "tea pack", "park", "room"]

    rec.recognizing.fire(result("start multi", ResultReason.RecognizingSpeech, 10_000_000, 5_000_000))
    rec.recognized.fire(result("Start multimeter space park space room 104 end.", ResultReason.RecognizedSpeech,
                               10_000_000, 30_000_000))
    rec.recognized.fire(result("", ResultReason.NoMatch))
    assert [(u.text, u.is_final, u.source) for u in got] == [
        ("start multi", False, "azure"), ("Start multimeter space park space room 104 end.", True, "azure")]
    # offset + duration in 100 ns ticks after the start stamp: 1.5 s and 4.0 s
    assert got[1].stamp_ns - got[0].stamp_ns == 2_500_000_000

    speech.stop()
    assert not rec.running
    rec.recognized.fire(result("late", ResultReason.RecognizedSpeech))
    assert len(got) == 2
    speech.stop()


def test_cancel_with_error_reaches_owner_and_session_stop_ends_delivery(tmp_path):
    sdk, made = make_fake_sdk()
    errors, got = [], []
    speech = AzureSpeech(key="k", region="r", wav_path=str(tmp_path / "a.wav"), on_error=errors.append,
                         sdk_loader=lambda: sdk)
    speech.start(got.append)
    assert made.audio[0].filename == str(tmp_path / "a.wav")
    rec = made.recognizers[0]
    rec.canceled.fire(types.SimpleNamespace(cancellation_details=types.SimpleNamespace(
        reason=CancellationReason.Error, error_details="401 invalid subscription key")))
    assert errors == ["Azure speech canceled: 401 invalid subscription key"]
    assert speech.error == errors[0] and speech.session_stopped.is_set()
    rec.session_stopped.fire(types.SimpleNamespace())
    rec.recognized.fire(result("start x end", ResultReason.RecognizedSpeech))
    assert got == []
    speech.stop()


def test_key_and_region_from_env(monkeypatch):
    sdk, made = make_fake_sdk()
    monkeypatch.setenv("AZURE_SPEECH_KEY", "envkey")
    monkeypatch.setenv("AZURE_SPEECH_REGION", "eastus")
    speech = AzureSpeech(sdk_loader=lambda: sdk)
    speech.start(lambda u: None)
    assert (made.configs[0].subscription, made.configs[0].region) == ("envkey", "eastus")
    speech.stop()


def test_clear_errors(monkeypatch):
    monkeypatch.delenv("AZURE_SPEECH_KEY", raising=False)
    monkeypatch.delenv("AZURE_SPEECH_REGION", raising=False)
    sdk, _ = make_fake_sdk()
    with pytest.raises(DriverError, match=r"key \(AZURE_SPEECH_KEY\) and region"):
        AzureSpeech(sdk_loader=lambda: sdk).start(lambda u: None)
    failing, _ = make_fake_sdk(fail_start=True)
    with pytest.raises(DriverError, match="connection refused"):
        AzureSpeech(key="k", region="r", sdk_loader=lambda: failing).start(lambda u: None)


def test_missing_sdk_names_the_extra():
    try:
        import azure.cognitiveservices.speech  # noqa: F401
    except ImportError:
        with pytest.raises(DriverError, match=r"labelbot\[azure\]"):
            load_speech_sdk()
    else:
        assert load_speech_sdk() is not None
