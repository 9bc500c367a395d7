"""SplitHandTracker against the plain two-hand tracker, on real photos with the real model."""
from __future__ import annotations

import numpy as np
import pytest
from test_hands import load_rgb, real_hands

from labelbot.drivers.hands import INDEX_FINGERTIP, MediaPipeHandTracker
from labelbot.drivers.hands_split import SplitHandTracker

TWO_HANDS = ["two_hands_open_palms.jpg", "two_hands_fists.jpg", "two_hands_palm_and_fist.jpg"]
MS = 1_000_000


def stream(tracker, images, start_ns=0):
    return [tracker.detect(img, start_ns + i * 33 * MS, frame_seq=i) for i, img in enumerate(images)]


@pytest.fixture(scope="module")
def split_tracker():
    with SplitHandTracker() as tracker:
        yield tracker


@pytest.mark.parametrize("file", TWO_HANDS)
def test_same_hands_as_the_two_hand_tracker(file):
    rgb = load_rgb(file)
    with MediaPipeHandTracker(mode="video") as plain, SplitHandTracker() as split:
        expected = stream(plain, [rgb] * 6)[-1]
        got = stream(split, [rgb] * 6)
        assert split.split_frames >= 4, "the parts must do the work once both hands were seen"
    last = got[-1]
    assert [h.handedness for h in last.hands] == [h.handedness for h in expected.hands] == real_hands(file)
    for a, b in zip(last.hands, expected.hands):
        # same landmarks in whole-image pixels (both trackers crop around the hand themselves)
        assert np.linalg.norm(a.landmarks_px[INDEX_FINGERTIP] - b.landmarks_px[INDEX_FINGERTIP]) < 4.0
        assert np.median(np.linalg.norm(a.landmarks_px - b.landmarks_px, axis=1)) < 4.0
    assert (last.image_width, last.image_height) == (rgb.shape[1], rgb.shape[0])
    assert [o.frame_seq for o in got] == list(range(6))


def test_hands_that_change_sides_are_found_again():
    rgb = load_rgb("two_hands_palm_and_fist.jpg")
    flipped = np.ascontiguousarray(rgb[:, ::-1])
    with SplitHandTracker(reacquire_every=5) as tracker:
        stream(tracker, [rgb] * 4)
        after = stream(tracker, [flipped] * 12, start_ns=200 * MS)
    counts = [len(o.hands) for o in after]
    assert counts[-5:] == [2] * 5, counts
    # the fist (left hand) is now on the image's left
    tips = [h.landmarks_px[INDEX_FINGERTIP, 0] for h in after[-1].hands]
    assert tips == sorted(tips)


def test_one_hand_and_no_hand(split_tracker):
    one = stream(split_tracker, [load_rgb("point_index_02.jpg")] * 5, start_ns=1000 * MS)
    assert [len(o.hands) for o in one[1:]] == [1] * 4
    assert one[-1].hands[0].handedness == "right"
    none = stream(split_tracker, [load_rgb("no_hand_pizza.jpg")] * 3, start_ns=2000 * MS)
    assert [len(o.hands) for o in none] == [0, 0, 0]


@pytest.mark.parametrize("kwargs, what", [
    ({"overlap": 0.0}, "overlap"), ({"overlap": 0.6}, "overlap"), ({"min_part": 0.5}, "min_part"),
    ({"reacquire_every": 0}, "reacquire_every"), ({"mode": "image"}, "video"),
])
def test_bad_settings_are_named(kwargs, what):
    with pytest.raises(ValueError, match=what):
        SplitHandTracker(**kwargs)


def test_bad_image_is_named(split_tracker):
    with pytest.raises(ValueError, match="shape"):
        split_tracker.detect(np.zeros((4, 4), np.uint8), 0)
