"""The offline recogniser on real synthesised speech (espeak-ng + sox), real pocketsphinx model and grammar."""
from __future__ import annotations

import subprocess
import threading

import pytest
from speech_util import concatenate, require_espeak, synthesize, word_accuracy

from labelbot.dialogs.grammar import parse_label
from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.speech_offline import PocketSphinxSpeech, WavFileSource, build_jsgf
from labelbot.drivers.vocabulary import Vocabulary
from labelbot.wire.types import Utterance

LABELS = [
    "start multimeter space park space room one zero four end",
    "start helium gas container space yaseen space lab two end",
    "start study table space kim end",
    "start battery charger space office three one five end",
    "start tea pack space lee space kitchen end",
    "start power supply space desk four end",
    "start storage box space choi space shelf twelve end",
    "start sensors set end",
]
# (voice, words per minute, word gap in 10 ms): three voices, three speeds, one with pauses between words
VOICES = [("en-us", 130, 0), ("en-gb-x-rp", 140, 0), ("en-us+klatt", 150, 8)]


def run_to_end(speech: PocketSphinxSpeech) -> list[Utterance]:
    got: list[Utterance] = []
    lock = threading.Lock()

    def sink(u: Utterance) -> None:
        with lock:
            got.append(u)

    speech.start(sink)
    assert speech.wait(120.0), "recogniser did not finish the file"
    speech.stop()
    assert speech.error is None, speech.error
    return got


@pytest.fixture(scope="module")
def session_wavs(tmp_path_factory):
    """One WAV per voice with all labels spoken one after another, 1.5 s apart."""
    require_espeak()
    root = tmp_path_factory.mktemp("speech")
    out = {}
    for voice, wpm, gap in VOICES:
        parts = [synthesize(text, root / f"{voice}_{i}.wav", voice=voice, speed_wpm=wpm, word_gap_10ms=gap)
                 for i, text in enumerate(LABELS)]
        out[voice] = concatenate(parts, root / f"{voice}_session.wav", gap_s=1.5)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("voice", [v[0] for v in VOICES])
def test_recognises_spoken_labels(session_wavs, voice):
    got = run_to_end(PocketSphinxSpeech(WavFileSource(session_wavs[voice])))
    finals = [u for u in got if u.is_final]
    assert len(finals) == len(LABELS), [u.text for u in finals]
    assert all(u.source == "pocketsphinx" for u in got)
    stamps = [u.stamp_ns for u in got]
    assert stamps == sorted(stamps)

    accuracies = [word_accuracy(ref, u.text) for ref, u in zip(LABELS, finals)]
    mean_accuracy = sum(accuracies) / len(accuracies)
    exact = 0
    for ref, u in zip(LABELS, finals):
        want, heard = parse_label(ref), parse_label(u.text)
        assert heard.status in ("label", "rejected", "incomplete")
        exact += (heard.status, heard.name, heard.owner, heard.place) == (want.status, want.name, want.owner,
                                                                         want.place)
    print(f"{voice}: word accuracy {mean_accuracy:.3f}, labels exact {exact}/{len(LABELS)}")
    # measured: 0.94-0.99 word accuracy, 4-7 of 8 labels exact (the paused voice is the weakest)
    assert mean_accuracy >= 0.9, [u.text for u in finals]
    assert exact >= len(LABELS) // 2, [u.text for u in finals]


def test_grammar_constrains_output_to_vocabulary(session_wavs):
    vocab = Vocabulary.default()
    got = run_to_end(PocketSphinxSpeech(WavFileSource(session_wavs["en-us"]), vocabulary=vocab))
    allowed = set(vocab.words())
    for u in got:
        assert set(u.text.split()) <= allowed, u.text
        assert u.text.split()[0] == "start"


def test_grammar_has_label_structure():
    vocab = Vocabulary(names=["tea pack"], owners=["kim"], places=["room"], numbers=True)
    jsgf = build_jsgf(vocab)
    assert "public <label> = start <name> [space <owner>] [space <place>] end;" in jsgf
    assert "<place> = (room) <number>*;" in jsgf
    no_extras = build_jsgf(Vocabulary(names=["tea pack"], numbers=False))
    assert "public <label> = start <name> end;" in no_extras
    assert "<number>" not in no_extras


def test_missing_pronunciation_is_named(tmp_path):
    vocab = Vocabulary(names=["zorblaxer", "multimeter", "qwxtube"])
    speech = PocketSphinxSpeech(WavFileSource(tmp_path / "unused.wav"), vocabulary=vocab)
    with pytest.raises(DriverError, match="qwxtube, zorblaxer"):
        speech.start(lambda u: None)


def test_extra_pronunciation_is_recognised(tmp_path):
    require_espeak()
    vocab = Vocabulary(names=["zorblax", "toolbox"], pronunciations={"zorblax": "Z AO R B L AE K S"})
    wav = synthesize("start zorblax end", tmp_path / "z.wav")
    finals = [u for u in run_to_end(PocketSphinxSpeech(WavFileSource(wav), vocabulary=vocab)) if u.is_final]
    assert [u.text for u in finals] == ["start zorblax end"]


def test_wav_format_is_checked(tmp_path):
    require_espeak()
    wrong = tmp_path / "stereo44k.wav"
    subprocess.run(["sox", "-n", "-r", "44100", "-c", "2", "-b", "16", str(wrong), "trim", "0", "0.5"], check=True)
    with pytest.raises(DriverError, match=r"rate 44100 Hz .*2 channels.*sox"):
        WavFileSource(wrong).open()
    with pytest.raises(DriverError, match="not found"):
        WavFileSource(tmp_path / "nope.wav").open()
    (tmp_path / "junk.wav").write_bytes(b"not a wav at all")
    with pytest.raises(DriverError, match="not a readable WAV"):
        WavFileSource(tmp_path / "junk.wav").open()


def test_silence_gives_no_utterance(tmp_path):
    require_espeak()
    quiet = tmp_path / "quiet.wav"
    subprocess.run(["sox", "-R", "-n", "-r", "16000", "-c", "1", "-b", "16", str(quiet), "synth", "3", "whitenoise",
                    "vol", "0.003"], check=True)
    assert run_to_end(PocketSphinxSpeech(WavFileSource(quiet))) == []


def test_stop_is_idempotent_and_ends_realtime_source(session_wavs):
    speech = PocketSphinxSpeech(WavFileSource(session_wavs["en-us"], realtime=True))
    speech.start(lambda u: None)
    speech.stop()
    speech.stop()
    assert speech.wait(0.0)


def test_vocabulary_file_and_errors(tmp_path):
    from labelbot.drivers.vocabulary import VocabularyError

    default = Vocabulary.default()
    assert "multimeter" in default.names and "helium gas container" in default.names
    assert "yaseen" in default.owners and "room" in default.places
    assert default.phrase_hints()[:3] == ["start", "space", "end"]
    path = tmp_path / "v.toml"
    path.write_text('names = ["Red Mug", "red mug"]\nplaces = ["lab"]\n[pronunciations]\nmug = "M AH G"\n')
    vocab = Vocabulary.load(path)
    assert vocab.names == ("red mug",) and vocab.pronunciations == {"mug": "M AH G"}
    for text, message in [('names = ["box 4"]', "spell numbers"), ('names = ["start box"]', "reserved"),
                          ("owners = []", "needs a 'names'"), ('names = ["a"]\ncolour = 1', "unknown"),
                          ('names = ["a"]\n[pronunciations]\na = "m ah"', "invalid phones"), ("names = [", "TOML")]:
        path.write_text(text)
        with pytest.raises(VocabularyError, match=message):
            Vocabulary.load(path)
    with pytest.raises(VocabularyError, match="not found"):
        Vocabulary.load(tmp_path / "missing.toml")
