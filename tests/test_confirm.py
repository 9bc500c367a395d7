"""Confirmation gate: right-hand command + left fist held for hold_s, driven by classified hands."""
from __future__ import annotations

import numpy as np
import pytest
from handmodel import synthetic_hand

from labelbot.dialogs.confirm import ConfirmGate
from labelbot.dialogs.gestures import GestureResult, classify

FPS = 30.0


def hand(gesture: str | None, roll_deg: float = 0.0, mirror: bool = False) -> GestureResult | None:
    """A classified synthetic hand (the classifier runs for real)."""
    if gesture is None:
        return None
    return classify(synthetic_hand(gesture, roll_deg=roll_deg, mirror=mirror))


def feed(gate: ConfirmGate, frames: list[tuple[str | None, str | None]], t0_s: float = 0.0):
    """Feed (right, left) gesture names at FPS; returns the outputs."""
    cache: dict = {}
    outs = []
    for i, (r, l) in enumerate(frames):
        right = cache.setdefault(("r", r), hand(r, 10.0))
        left = cache.setdefault(("l", l), hand(l, -15.0, mirror=True))
        outs.append(gate.update(t0_s + i / FPS, right, left))
    return outs


def fired(outs) -> list[str]:
    return [o.fired for o in outs if o.fired]


@pytest.mark.parametrize("gesture, command", [("pointing", "point"), ("open_palm", "cancel"),
                                              ("thumb_up", "scan")])
def test_fires_once_after_hold(gesture, command):
    gate = ConfirmGate(hold_s=1.0)
    outs = feed(gate, [(gesture, "fist")] * int(3 * FPS))
    assert fired(outs) == [command]
    first = next(i for i, o in enumerate(outs) if o.fired)
    assert first == int(FPS)  # frame 30 is the first at >= 1.0 s after frame 0
    assert all(o.pending == command for o in outs[:first])


def test_countdown_is_published_while_held():
    gate = ConfirmGate(hold_s=1.0)
    outs = feed(gate, [("pointing", "fist")] * 20)
    remaining = [o.remaining_s for o in outs]
    progress = [o.progress for o in outs]
    assert remaining[0] == pytest.approx(1.0) and progress[0] == pytest.approx(0.0)
    assert all(a > b for a, b in zip(remaining, remaining[1:]))
    assert all(a < b for a, b in zip(progress, progress[1:]))
    assert remaining[-1] == pytest.approx(1.0 - 19 / FPS)
    assert all(o.since_s == 0.0 for o in outs)


def test_rearms_only_after_release():
    gate = ConfirmGate(hold_s=0.5)
    held = [("pointing", "fist")] * int(2 * FPS)
    outs = feed(gate, held + [("pointing", None)] + held)
    assert fired(outs) == ["point", "point"]


@pytest.mark.parametrize("breaker", [("other_right", "fist"), ("pointing", "open_palm"),
                                     (None, "fist"), ("pointing", None), ("open_palm", "fist")])
def test_one_frame_breaking_the_pattern_resets_the_count(breaker):
    right, left = breaker
    right = "victory" if right == "other_right" else right
    gate = ConfirmGate(hold_s=1.0)
    # 0.9 s held, one breaking frame, 0.9 s held again: never 1.0 s of "point" in a row.
    part = [("pointing", "fist")] * 27
    outs = feed(gate, part + [(right, left)] + part)
    assert "point" not in fired(outs)
    assert outs[28].progress == pytest.approx(0.0)


def test_nothing_fires_without_the_left_fist():
    gate = ConfirmGate(hold_s=0.3)
    for left in (None, "open_palm", "pointing", "thumb_up"):
        assert fired(feed(gate, [("pointing", left)] * int(2 * FPS))) == []


def test_swapped_hands_do_not_fire():
    # A left-hand pointer confirmed by a right fist is not the command of the paper.
    gate = ConfirmGate(hold_s=0.3)
    assert fired(feed(gate, [("fist", "pointing")] * int(2 * FPS))) == []


def test_low_scores_are_ignored():
    gate = ConfirmGate(hold_s=0.2, min_score=0.9)
    weak = GestureResult("pointing", 0.6, {})
    fist = GestureResult("fist", 0.95, {})
    outs = [gate.update(i / FPS, weak, fist) for i in range(30)]
    assert fired(outs) == [] and all(o.pending is None for o in outs)


def test_changed_primary_restarts_the_hold():
    gate = ConfirmGate(hold_s=1.0)
    outs = feed(gate, [("pointing", "fist")] * 20 + [("open_palm", "fist")] * 40)
    assert fired(outs) == ["cancel"]
    assert outs[20].pending == "cancel" and outs[20].since_s == pytest.approx(20 / FPS)


def test_irregular_frame_times_use_the_stamps():
    gate = ConfirmGate(hold_s=1.0)
    r, l = hand("pointing"), hand("fist", mirror=True)
    stamps = np.cumsum(np.random.default_rng(3).uniform(0.01, 0.2, 40))
    outs = [gate.update(float(t), r, l) for t in stamps]
    i = next(k for k, o in enumerate(outs) if o.fired)
    assert stamps[i] - stamps[0] >= 1.0 > stamps[i - 1] - stamps[0]


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="hold_s"):
        ConfirmGate(hold_s=0.0)
    with pytest.raises(ValueError, match="min_score"):
        ConfirmGate(min_score=1.5)
