"""Gesture classifier: synthetic template hands under many views, and real MediaPipe landmarks."""
from __future__ import annotations

import json

import numpy as np
import pytest
from handmodel import TEMPLATES, synthetic_hand

from labelbot.dialogs.gestures import GESTURES, classify, finger_extension

EXPECTED = {name: (name if name in GESTURES else "other") for name in TEMPLATES}


@pytest.mark.parametrize("template", sorted(TEMPLATES))
def test_template_classifies_under_roll_scale_mirror_tilt_noise(template):
    rng = np.random.default_rng(7)
    wrong = []
    for roll_deg in range(0, 360, 20):
        for mirror in (False, True):
            for tilt_x_deg, tilt_y_deg in ((0, 0), (25, -25), (-25, 25), (-20, -20)):
                scale_px = float(rng.uniform(25.0, 250.0))
                center = rng.uniform(0.0, 1000.0, 2)
                uv = synthetic_hand(template, roll_deg=roll_deg, scale_px=scale_px, center_px=center,
                                    mirror=mirror, tilt_x_deg=tilt_x_deg, tilt_y_deg=tilt_y_deg,
                                    noise_px=0.01 * scale_px, rng=rng)
                got = classify(uv)
                if got.name != EXPECTED[template]:
                    wrong.append((roll_deg, mirror, tilt_x_deg, tilt_y_deg, got.name))
    assert wrong == []


def test_result_is_invariant_to_similarity_transforms_and_mirror():
    base = synthetic_hand("pointing", tilt_x_deg=15.0, tilt_y_deg=-10.0)
    ref = classify(base)
    a = np.radians(123.0)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for moved in (base @ R.T * 3.7 + [50.0, -20.0], base * [-1.0, 1.0], base * [1.0, -1.0] + 9.0):
        got = classify(moved)
        assert got.name == ref.name
        assert got.score == pytest.approx(ref.score, abs=1e-9)
        for finger, value in ref.fingers.items():
            assert got.fingers[finger] == pytest.approx(value, abs=1e-9)


def test_each_gesture_has_a_distinct_finger_pattern():
    # The template of one gesture never satisfies another gesture's pattern.
    names = [g for g in GESTURES if g != "other"]
    results = {g: classify(synthetic_hand(g)) for g in names}
    assert {g: r.name for g, r in results.items()} == {g: g for g in names}
    assert all(0.5 < r.score <= 1.0 for r in results.values())
    ext = {g: finger_extension(synthetic_hand(g)) for g in names}
    assert ext["open_palm"]["thumb"] > 0.5 and ext["fist"]["thumb"] < 0.5
    assert ext["pointing"]["index"] > 0.5 and ext["thumb_up"]["index"] < 0.5


def test_3d_landmarks_are_accepted():
    uv = synthetic_hand("open_palm")
    xyz = np.column_stack([uv, np.zeros(21)])
    assert classify(xyz).name == "open_palm"


def test_score_is_the_margin_from_the_fence():
    # Blend a pointing hand into a victory sign: the middle finger rises through "undecided";
    # the "other" margin grows as the blend moves away from the fence.
    point, victory = synthetic_hand("pointing"), synthetic_hand("victory")
    blends = {t: classify(point + t * (victory - point)) for t in (0.0, 0.5, 0.6, 0.8, 1.0)}
    assert [blends[t].name for t in (0.0, 0.5)] == ["pointing", "pointing"]
    assert [blends[t].name for t in (0.6, 0.8, 1.0)] == ["other"] * 3
    assert blends[0.6].score < 0.2 < blends[0.8].score < blends[1.0].score


@pytest.mark.parametrize("bad, words", [
    (np.zeros((20, 2)), "shape"),
    (np.zeros((21, 4)), "shape"),
    (np.full((21, 2), np.nan), "NaN"),
    (np.zeros((21, 2)), "degenerate"),
])
def test_bad_landmarks_raise_clear_errors(bad, words):
    with pytest.raises(ValueError, match=words):
        classify(bad)


def test_real_photos_classify_as_labelled(data_dir):
    records = json.loads((data_dir / "hand_gestures" / "landmarks.json").read_text())
    checked = 0
    for file_name, record in records.items():
        parts = record["expected"].split("+")
        for i, hand in enumerate(record["hands"]):
            expected = hand.get("expected_gesture") or (parts[i] if len(parts) > i else parts[0])
            got = classify(np.asarray(hand["landmarks_px"]))
            assert got.name == expected, f"{file_name} hand {i}: {got}"
            assert got.score > 0.5, f"{file_name} hand {i}: weak margin {got.score:.2f}"
            checked += 1
    assert checked >= 12
