"""Typed speech: lines from a real file and a real pipe, feed() from several threads."""
from __future__ import annotations

import os
import threading

import pytest

from labelbot.dialogs.grammar import parse_label
from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.speech_typed import TypedSpeech


def test_lines_from_file_become_final_utterances(tmp_path):
    path = tmp_path / "typed.txt"
    path.write_text("start multimeter space park space room one zero four end\n\n   \n"
                    "  start   tea pack end  \n", encoding="utf-8")
    got = []
    with path.open(encoding="utf-8") as f:
        speech = TypedSpeech(f)
        speech.start(got.append)
        assert speech.wait(10.0)
        speech.stop()
    assert [u.text for u in got] == ["start multimeter space park space room one zero four end", "start tea pack end"]
    assert all(u.source == "typed" and u.is_final for u in got)
    assert got[0].stamp_ns <= got[1].stamp_ns
    label = parse_label(got[0].text)
    assert (label.status, label.name, label.owner, label.place) == ("label", "multimeter", "park", "room 104")


def test_lines_from_pipe(tmp_path):
    r, w = os.pipe()
    got = []
    with os.fdopen(r, encoding="utf-8") as reader:
        speech = TypedSpeech(reader)
        speech.start(got.append)
        with os.fdopen(w, "w", encoding="utf-8") as writer:
            writer.write("start toolbox end\n")
        assert speech.wait(10.0)
        speech.stop()
    assert [u.text for u in got] == ["start toolbox end"]


def test_feed_is_thread_safe_and_keeps_given_stamps():
    got = []
    speech = TypedSpeech()
    speech.start(got.append)

    def worker(k: int) -> None:
        for i in range(50):
            speech.feed(f"start box {k} {i} end", stamp_ns=k * 1000 + i)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    speech.stop()
    assert len(got) == 200
    assert sorted(u.stamp_ns for u in got) == sorted(k * 1000 + i for k in range(4) for i in range(50))


def test_feed_rules():
    speech = TypedSpeech()
    with pytest.raises(DriverError, match="before start"):
        speech.feed("start x end")
    got = []
    speech.start(got.append)
    assert speech.feed("  \t ") is False
    with pytest.raises(TypeError, match="str"):
        speech.feed(b"start x end")  # type: ignore[arg-type]
    speech.stop()
    speech.stop()
    with pytest.raises(DriverError, match="after stop"):
        speech.feed("start x end")
    assert got == []
