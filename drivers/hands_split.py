"""Two-hand tracking at camera rate on a CPU: one single-hand tracker per image part, in parallel.

MediaPipe's HandLandmarker runs its per-hand landmark passes one after the other on one core;
with two hands that is ~30 ms per frame on our 2-core machine, just over the 33 ms budget of a
30 fps camera. :class:`SplitHandTracker` gives the same hands at ~19 ms: the image is cut at a
column between the two hands, each part (with an overlap) goes to its own one-hand tracker on its
own thread, and the results are put back into full-image pixels. The column follows the hands;
when fewer than two hands are found, a two-hand tracker on the whole image looks again every
``reacquire_every`` frames (hands that crossed, a second hand entering on the same side).

Same interface and output as :class:`~labelbot.drivers.hands.MediaPipeHandTracker`
(benchmarks/frame_pipeline.py measures both in the same run).
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Unpack

import numpy as np

from labelbot.drivers.hands import WRIST, Confidences, MediaPipeHandTracker, RunningMode, TrackerOptions, check_color_image
from labelbot.drivers.interfaces import HandTracker
from labelbot.wire.types import Hand, HandsObservation


def hand_span_px(hand: Hand) -> tuple[float, float]:
    """Smallest and largest u of a hand's landmarks (pixels)."""
    u = hand.landmarks_px[:, 0]
    return float(u.min()), float(u.max())


def _shifted(hand: Hand, du: float, z_scale: float) -> Hand:
    """A hand found in a part of the image, in the pixels of the whole image."""
    return Hand(handedness=hand.handedness, score=hand.score,
                landmarks_px=hand.landmarks_px + np.array([du, 0.0]),
                landmarks_z=hand.landmarks_z * z_scale, world_m=hand.world_m)


def _same_hand(a: Hand, b: Hand) -> bool:
    size = max(np.ptp(a.landmarks_px, axis=0).max(), 1.0)
    return float(np.linalg.norm(a.landmarks_px[WRIST] - b.landmarks_px[WRIST])) < 0.3 * size


class SplitHandTracker(HandTracker):
    """Up to two hands per frame with two one-hand trackers on the image's left and right parts.

    ``overlap`` is the fraction of the image width each part reaches past the cut, so a hand near
    the cut is whole in at least one part (a hand seen in both is kept once). The cut stays within
    ``[min_part, 1 - min_part]`` of the width. Lifecycle: the models load on the first
    :meth:`detect` (or :meth:`open`); :meth:`close` ends the threads. One caller at a time.
    """

    def __init__(self, model_path: str | None = None, *, overlap: float = 0.12, min_part: float = 0.25,
                 reacquire_every: int = 15, mode: RunningMode = "video", num_hands: int = 2,
                 mirrored_input: bool = False, **options: Unpack[Confidences]) -> None:
        if mode != "video":
            raise ValueError("SplitHandTracker tracks a stream: mode must be 'video'")
        if not 0.0 < overlap < 0.5:
            raise ValueError(f"overlap must be in (0, 0.5), got {overlap}")
        if not 0.0 < min_part < 0.5:
            raise ValueError(f"min_part must be in (0, 0.5), got {min_part}")
        if reacquire_every < 1:
            raise ValueError(f"reacquire_every must be >= 1, got {reacquire_every}")
        del num_hands                       # always two: one per part, two in the whole image
        self.overlap, self.min_part, self.reacquire_every = overlap, min_part, reacquire_every
        self._parts = (MediaPipeHandTracker(model_path, num_hands=1, mirrored_input=mirrored_input, **options),
                       MediaPipeHandTracker(model_path, num_hands=1, mirrored_input=mirrored_input, **options))
        self._whole = MediaPipeHandTracker(model_path, num_hands=2, mirrored_input=mirrored_input, **options)
        self.model_path = self._whole.model_path
        self._pool: ThreadPoolExecutor | None = None
        self._cut: float | None = None      # fraction of the width; None = look at the whole image
        self._last_cut = 0.5                # the cut before the whole image was looked at
        self._short_frames = 0              # frames in a row with fewer than two hands
        self.whole_frames = 0               # frames the whole-image tracker ran (for benchmarks)
        self.split_frames = 0

    def open(self) -> None:
        for tracker in (*self._parts, self._whole):
            tracker.open()
        if self._pool is None:
            self._pool = ThreadPoolExecutor(2, thread_name_prefix="hands-part")

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        for tracker in (*self._parts, self._whole):
            tracker.close()

    def detect(self, color_rgb: np.ndarray, stamp_ns: int, frame_seq: int = 0) -> HandsObservation:
        """Hands in one RGB frame of a stream, left to right by wrist u, in whole-image pixels."""
        image = check_color_image(color_rgb)
        self.open()
        height, width = image.shape[:2]
        if self._cut is None:
            hands = list(self._whole.detect(image, stamp_ns, frame_seq).hands)
            self.whole_frames += 1
        else:
            hands = self._detect_split(image, stamp_ns, frame_seq)
            self.split_frames += 1
        hands.sort(key=lambda h: float(h.landmarks_px[WRIST, 0]))
        self._place_cut(hands, width)
        return HandsObservation(stamp_ns=int(stamp_ns), hands=tuple(hands), image_width=width,
                                image_height=height, frame_seq=int(frame_seq))

    def _detect_split(self, image: np.ndarray, stamp_ns: int, frame_seq: int) -> list[Hand]:
        width = image.shape[1]
        cut = int(round(self._cut * width))
        reach = int(round(self.overlap * width))
        left_end, right_start = min(width, cut + reach), max(0, cut - reach)
        left_img = np.ascontiguousarray(image[:, :left_end])
        right_img = np.ascontiguousarray(image[:, right_start:])
        pool = self._pool
        assert pool is not None, "detect() opens the tracker"
        futures = (pool.submit(self._parts[0].detect, left_img, stamp_ns, frame_seq),
                   pool.submit(self._parts[1].detect, right_img, stamp_ns, frame_seq))
        left, right = (f.result() for f in futures)
        hands = [_shifted(h, 0.0, left_end / width) for h in left.hands]
        for h in right.hands:
            h = _shifted(h, float(right_start), (width - right_start) / width)
            twin = next((k for k, g in enumerate(hands) if _same_hand(g, h)), None)
            if twin is None:
                hands.append(h)
            elif h.score > hands[twin].score:
                hands[twin] = h
        return hands

    def _place_cut(self, hands: list[Hand], width: int) -> None:
        """Moves the cut between the hands, or hands the next frame to the whole-image tracker."""
        lo, hi = self.min_part * width, (1.0 - self.min_part) * width
        reach = self.overlap * width
        if len(hands) >= 2:
            self._short_frames = 0
            (_, a_max), (b_min, _) = hand_span_px(hands[0]), hand_span_px(hands[1])
            cut = min(max(0.5 * (a_max + b_min), lo), hi)
            # each hand must be whole in its part
            fits = a_max < cut + reach and b_min > cut - reach
            if not fits:
                self._cut = None
            elif self._cut is None or abs(cut - self._cut * width) > 0.5 * reach:
                self._cut = cut / width      # hysteresis: a moving cut costs the parts their tracking
            return
        self._short_frames += 1
        if self._cut is None:
            self._cut = self._last_cut       # nothing or one hand: back to the parts
        elif self._short_frames % self.reacquire_every == 0:
            self._last_cut, self._cut = self._cut, None   # look at the whole image once
            return
        if hands:                            # keep a single hand away from the cut
            u_min, u_max = hand_span_px(hands[0])
            cut = self._cut * width
            if u_min < cut + reach and u_max > cut - reach:
                cut = u_max + 0.5 * reach if 0.5 * (u_min + u_max) < cut else u_min - 0.5 * reach
                self._cut = min(max(cut, lo), hi) / width


def hand_tracker(model_path: str | None = None, *, split: bool = True, mirrored_input: bool = False,
                 **options: Unpack[TrackerOptions]) -> HandTracker:
    """The stream tracker the service uses: split (the default) or MediaPipe's own two-hand tracker."""
    if split and options.get("num_hands", 2) == 2 and options.get("mode", "video") == "video":
        return SplitHandTracker(model_path, mirrored_input=mirrored_input, **options)
    return MediaPipeHandTracker(model_path, mirrored_input=mirrored_input, **options)
