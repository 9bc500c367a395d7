"""MediaPipe hand tracker and hands worker on real photos with the real model."""
from __future__ import annotations

import csv
import pathlib
import threading

import cv2
import numpy as np
import pytest

from labelbot.drivers.hands import HandsWorker, MediaPipeHandTracker, check_color_image
from labelbot.drivers.interfaces import DriverError
from labelbot.drivers.models import HAND_MODEL_ENV, hand_model_path
from labelbot.wire.types import CameraIntrinsics, RGBDFrame

PHOTOS = pathlib.Path(__file__).parent / "data" / "hand_gestures"
ROWS = {row["file"]: row for row in csv.DictReader((PHOTOS / "labels.csv").open(newline=""))}
# Photos whose handedness the data set asserts (medium confidence); hands listed left to right.
ASSERTED = sorted(f for f, r in ROWS.items() if r["handedness_confidence"] == "medium")


def real_hands(file: str) -> list[str]:
    """Real handedness left to right in the (unmirrored) photo, from labels.csv."""
    return ["right" if "right hand" in part else "left" for part in ROWS[file]["hands_left_to_right_in_image"].split("|")]


def upstream_boxes(file: str) -> list[tuple[float, float, float, float]]:
    boxes = []
    for part in ROWS[file]["upstream_boxes_xmin_ymin_xmax_ymax_class"].split(";"):
        u0, v0, u1, v1 = (float(x) for x in part.split()[:4])
        boxes.append((u0, v0, u1, v1))
    return boxes


def load_rgb(file: str) -> np.ndarray:
    bgr = cv2.imread(str(PHOTOS / file), cv2.IMREAD_COLOR)
    assert bgr is not None, file
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def still_tracker():
    with MediaPipeHandTracker(mode="image") as tracker:
        yield tracker


@pytest.fixture(scope="module")
def mirrored_tracker():
    with MediaPipeHandTracker(mode="image", mirrored_input=True) as tracker:
        yield tracker


@pytest.mark.parametrize("file", ASSERTED)
def test_unmirrored_photo_gives_the_real_hand(still_tracker, file):
    observation = still_tracker.detect(load_rgb(file), stamp_ns=123, frame_seq=7)
    assert [h.handedness for h in observation.hands] == real_hands(file)
    assert observation.stamp_ns == 123 and observation.frame_seq == 7


MIRROR_MISSES = {
    "point_index_01.jpg": "measured: MediaPipe finds no hand in the left-right flipped photo "
                          "(at detection confidence 0.5 down to 0.1); the unflipped photo is found",
}


@pytest.mark.parametrize("file", [
    pytest.param(f, marks=pytest.mark.xfail(reason=MIRROR_MISSES[f], strict=True)) if f in MIRROR_MISSES else f
    for f in ASSERTED])
def test_mirrored_input_gives_the_same_real_hand(mirrored_tracker, file):
    flipped = np.fliplr(load_rgb(file))
    observation = mirrored_tracker.detect(flipped, stamp_ns=0)
    # Flipping reverses the left-to-right order; the person's hands stay the same.
    assert [h.handedness for h in observation.hands] == real_hands(file)[::-1]


@pytest.mark.parametrize("file", ASSERTED)
def test_landmarks_lie_in_the_upstream_hand_boxes(still_tracker, file):
    rgb = load_rgb(file)
    observation = still_tracker.detect(rgb, stamp_ns=0)
    assert (observation.image_width, observation.image_height) == (rgb.shape[1], rgb.shape[0])
    boxes = upstream_boxes(file)
    assert len(observation.hands) == len(boxes)
    for hand, (u0, v0, u1, v1) in zip(observation.hands, boxes):
        assert hand.landmarks_px.shape == (21, 2) and hand.landmarks_z.shape == (21,)
        assert hand.world_m is not None and hand.world_m.shape == (21, 3)
        assert 0.0 <= hand.score <= 1.0
        centre_u, centre_v = hand.landmarks_px.mean(axis=0)
        assert u0 <= centre_u <= u1 and v0 <= centre_v <= v1
        # Metric hand: wrist to middle-finger knuckle is a few centimetres.
        assert 0.03 < np.linalg.norm(hand.world_m[9] - hand.world_m[0]) < 0.15


@pytest.mark.parametrize("file", ["no_hand_cats_and_dogs.jpg", "no_hand_pizza.jpg"])
def test_no_hands_where_there_are_none(still_tracker, file):
    assert still_tracker.detect(load_rgb(file), stamp_ns=0).hands == ()


def test_mirrored_landmarks_stay_in_the_given_image(still_tracker, mirrored_tracker):
    rgb = load_rgb("fist_02.jpg")
    plain = still_tracker.detect(rgb, stamp_ns=0).hands[0]
    flipped = mirrored_tracker.detect(np.fliplr(rgb), stamp_ns=0).hands[0]
    width = rgb.shape[1]
    # u' = (W - 1) - u under the pixel-centre convention; landmarks agree within a few pixels.
    assert np.median(np.abs((width - 1 - flipped.landmarks_px[:, 0]) - plain.landmarks_px[:, 0])) < 6.0
    assert np.median(np.abs(flipped.landmarks_px[:, 1] - plain.landmarks_px[:, 1])) < 6.0


def test_video_mode_tracks_and_keeps_the_frame_stamps():
    rgb = load_rgb("two_hands_palm_and_fist.jpg")
    stamps = [1_000_000_000, 1_000_000_500, 1_033_000_000, 900_000_000]  # same ms, then backwards
    with MediaPipeHandTracker(mode="video") as tracker:
        observations = [tracker.detect(rgb, s, frame_seq=i) for i, s in enumerate(stamps)]
    assert [o.stamp_ns for o in observations] == stamps
    assert [o.frame_seq for o in observations] == [0, 1, 2, 3]
    for o in observations:
        assert [h.handedness for h in o.hands] == ["right", "left"]


@pytest.mark.parametrize("bad, what", [
    (np.zeros((10, 10), np.uint8), "shape"),
    (np.zeros((10, 10, 4), np.uint8), "shape"),
    (np.zeros((10, 10, 3), np.float32), "uint8"),
    (np.zeros((0, 10, 3), np.uint8), "empty"),
    ([[1, 2, 3]], "numpy"),
])
def test_bad_images_are_named(bad, what):
    with pytest.raises(ValueError, match=what):
        check_color_image(bad)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="mode"):
        MediaPipeHandTracker(mode="live")
    with pytest.raises(ValueError, match="min_detection_confidence"):
        MediaPipeHandTracker(min_detection_confidence=1.5)


# --- model lookup ---------------------------------------------------------------------------

def test_model_lookup_order(tmp_path, monkeypatch):
    monkeypatch.delenv(HAND_MODEL_ENV, raising=False)
    installed = hand_model_path()
    assert installed.is_file() and installed.name == "hand_landmarker.task"
    env_model = tmp_path / "env.task"
    env_model.write_bytes(installed.read_bytes()[:64])
    monkeypatch.setenv(HAND_MODEL_ENV, str(env_model))
    assert hand_model_path() == env_model
    explicit = tmp_path / "explicit.task"
    explicit.write_bytes(b"x")
    assert hand_model_path(explicit) == explicit


def test_missing_model_says_how_to_get_it(tmp_path, monkeypatch):
    monkeypatch.delenv(HAND_MODEL_ENV, raising=False)
    with pytest.raises(DriverError, match="setup.sh"):
        hand_model_path(tmp_path / "nope.task")
    monkeypatch.setenv(HAND_MODEL_ENV, str(tmp_path / "gone.task"))
    with pytest.raises(DriverError, match=HAND_MODEL_ENV):
        hand_model_path()


def test_corrupt_model_is_a_driver_error(tmp_path):
    bad = tmp_path / "bad.task"
    bad.write_bytes(b"not a model")
    tracker = MediaPipeHandTracker(str(bad), mode="image")
    with pytest.raises(DriverError, match="bad.task"):
        tracker.open()


# --- latest-frame-wins worker -----------------------------------------------------------------

def make_frames(n: int, file: str = "fist_02.jpg") -> list[RGBDFrame]:
    rgb = load_rgb(file)
    h, w = rgb.shape[:2]
    intr = CameraIntrinsics.from_pinhole(w, h, 600.0, 600.0, w / 2, h / 2)
    depth = np.zeros((h, w), np.uint16)
    return [RGBDFrame(stamp_ns=5_000_000_000 + i * 33_333_333, color_rgb=rgb, depth_mm=depth,
                      intrinsics=intr, seq=i) for i in range(n)]


def test_worker_burst_accounts_for_every_frame():
    frames = make_frames(40)
    results = []
    drops = []
    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, results.append, lambda: drops.append(1))
        worker.start()
        for frame in frames:
            worker.submit(frame)
        worker.stop()
    assert len(results) + len(drops) == len(frames)
    assert worker.dropped == len(drops) and worker.processed == len(results) and worker.errors == 0
    stamps = [o.stamp_ns for o in results]
    assert stamps == sorted(set(stamps))
    submitted = {f.stamp_ns: f.seq for f in frames}
    assert all(o.stamp_ns in submitted and submitted[o.stamp_ns] == o.frame_seq for o in results)
    assert all([h.handedness for h in o.hands] == ["right"] for o in results)


def test_worker_replaces_a_waiting_frame_with_the_newest():
    frames = make_frames(12)
    first_result = threading.Event()
    release = threading.Event()
    last_done = threading.Event()
    results = []

    def slow_sink(observation):
        results.append(observation)
        if len(results) == 1:
            first_result.set()
            release.wait(30)
        if observation.stamp_ns == frames[-1].stamp_ns:
            last_done.set()

    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, slow_sink)
        worker.submit(frames[0])
        assert first_result.wait(60)
        for frame in frames[1:]:      # the worker is busy: each replaces the one waiting
            worker.submit(frame)
        release.set()
        assert last_done.wait(60)
        worker.stop()
    assert [o.stamp_ns for o in results] == [frames[0].stamp_ns, frames[-1].stamp_ns]
    assert worker.dropped == len(frames) - 2 and worker.submitted == len(frames)


def test_worker_survives_a_bad_frame():
    good, = make_frames(1)
    bad = RGBDFrame(stamp_ns=1, color_rgb=np.zeros((4, 4), np.uint8), depth_mm=np.zeros((4, 4), np.uint16),
                    intrinsics=good.intrinsics)
    done = threading.Event()
    results = []

    def sink(observation):
        results.append(observation)
        done.set()

    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, sink)
        worker.submit(bad)
        for _ in range(6000):          # wait until the bad frame was taken, so the good one is not a drop
            if worker.processed:
                break
            threading.Event().wait(0.01)
        worker.submit(good)
        assert done.wait(60)
        worker.stop()
    assert worker.errors == 1 and [o.stamp_ns for o in results] == [good.stamp_ns]
