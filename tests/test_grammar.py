"""Spoken label grammar: parsing, normalisation, the listener over time; property tests."""
from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labelbot.dialogs.grammar import FILLERS, LabelListener, LabelParse, normalize_numbers, parse_label, tokenize


@pytest.mark.parametrize("text, name, owner, place", [
    ("start multimeter space park space room 104 end", "multimeter", "park", "room 104"),
    ("Start, um, the Multimeter. Space Park. Space room one zero four. End.", "multimeter", "park",
     "room 104"),
    ("START red mug END", "red mug", None, None),
    ("start cup space kim end", "cup", "kim", None),
    ("well then, start drill please space lee space garage end thanks", "drill", "lee", "garage"),
    ("start screwdriver space park space room one hundred four end", "screwdriver", "park", "room 104"),
    ("start box space room one oh four end", "box", "room 104", None),
    ("start mug start kettle space ana end", "kettle", "ana", None),
    ("start a space b end", "a", "b", None),
])
def test_parse_label(text, name, owner, place):
    assert parse_label(text) == LabelParse("label", name, owner, place)


@pytest.mark.parametrize("spoken, digits", [
    ("room one zero four", "room 104"), ("room 104", "room 104"), ("one hundred four", "104"),
    ("twenty three", "23"), ("nineteen eighty four", "1984"), ("two thousand twenty", "2020"),
    ("zero zero seven", "007"), ("three twenty", "320"), ("twelve", "12"), ("a hundred", "a hundred"),
    ("oh no", "oh no"), ("shelf five b", "shelf 5 b"),
])
def test_numbers_are_normalised(spoken, digits):
    assert " ".join(normalize_numbers(spoken.split())) == digits


@pytest.mark.parametrize("text, reason_part", [
    ("end", "before 'start'"),
    ("start space park end", "name is empty"),
    ("start mug space space lab end", "owner is empty"),
    ("start mug space park space end", "place is empty"),
    ("start mug space a space b space c end", "more than 2 'space'"),
    ("start um uh end", "name is empty"),
])
def test_rejected_with_reason(text, reason_part):
    got = parse_label(text)
    assert got.status == "rejected"
    assert reason_part in got.reason


def test_incomplete_without_end_keeps_what_was_said():
    got = parse_label("start multimeter space park")
    assert (got.status, got.name, got.owner, got.place) == ("incomplete", "multimeter", "park", None)
    assert parse_label("hello robot").status == "incomplete"


def test_tokenize_drops_punctuation_and_fillers():
    assert tokenize("Um... the O'Brien-mug, PLEASE!") == ["the", "o'brien", "mug"]
    with pytest.raises(TypeError, match="str"):
        tokenize(None)


def test_listener_concatenates_finals_until_end():
    lis = LabelListener(timeout_s=8.0)
    assert lis.feed(0.0, "okay so", True) is None and not lis.active
    assert lis.feed(1.0, "start multi", False) is None
    assert lis.feed(1.5, "Start multimeter", True) is None and lis.active
    assert lis.current().name == "multimeter"
    assert lis.feed(3.0, "space park", True) is None
    assert lis.tick(9.0) is None  # 6 s since the last utterance
    got = lis.feed(10.0, "space room one zero four end", True)
    assert got == LabelParse("label", "multimeter", "park", "room 104")
    assert not lis.active


def test_listener_times_out_incomplete():
    lis = LabelListener(timeout_s=8.0)
    lis.feed(0.0, "start multimeter space park", True)
    lis.feed(5.0, "space room", False)  # a partial keeps it alive
    assert lis.tick(12.9) is None
    got = lis.tick(13.0)
    assert got.status == "incomplete" and got.name == "multimeter" and "8 s" in got.reason
    assert not lis.active and lis.tick(30.0) is None


def test_listener_rejects_end_before_start_and_too_many_spaces():
    lis = LabelListener()
    assert lis.feed(0.0, "end", True).status == "rejected"
    lis.feed(1.0, "start a space b space c", True)
    got = lis.feed(2.0, "space d", True)
    assert got.status == "rejected" and "space" in got.reason
    assert not lis.active


def test_listener_bad_timeout():
    with pytest.raises(ValueError, match="timeout_s"):
        LabelListener(timeout_s=0)


# Property tests: any label said in the grammar comes back, however it is split and cased.
KEYWORDS = {"start", "space", "end", "the", "a", "an", "oh", "zero", "hundred", "thousand"}
WORD = st.text(alphabet="bcdfghjklmnpqrstvwxyz", min_size=2, max_size=8).filter(
    lambda w: w not in KEYWORDS | FILLERS)
FIELD = st.lists(WORD, min_size=1, max_size=3).map(" ".join)


@settings(max_examples=150, deadline=None)
@given(name=FIELD, owner=st.none() | FIELD, place=st.none() | FIELD, upper=st.booleans(),
       punct=st.sampled_from(["", ",", ".", "!", " um", " uh,"]))
def test_property_said_label_comes_back(name, owner, place, upper, punct):
    if owner is None:
        place = None
    parts = ["start", name] + (["space", owner] if owner else []) + (["space", place] if place else [])
    text = (punct + " ").join(parts + ["end"])
    text = text.upper() if upper else text
    assert parse_label(text) == LabelParse("label", name, owner, place)


@settings(max_examples=100, deadline=None)
@given(name=FIELD, owner=FIELD, place=FIELD, cuts=st.lists(st.integers(1, 12), max_size=4))
def test_property_listener_is_independent_of_how_speech_is_split(name, owner, place, cuts):
    words = f"start {name} space {owner} space {place} end".split()
    chunks, pos = [], 0
    for cut in sorted(set(c for c in cuts if c < len(words))):
        chunks.append(words[pos:cut])
        pos = cut
    chunks.append(words[pos:])
    lis = LabelListener(timeout_s=5.0)
    results = [lis.feed(float(i), " ".join(c), True) for i, c in enumerate(chunks) if c]
    assert results[-1] == LabelParse("label", name, owner, place)
    assert all(r is None for r in results[:-1])
