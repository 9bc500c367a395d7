"""Hand tracking with MediaPipe Tasks' HandLandmarker, and the latest-frame-wins hands worker.

Handedness convention (measured on the unmirrored photos in tests/data/hand_gestures, see
docs/hands.md): with mediapipe 1.2.x, the label MediaPipe reports for an UNMIRRORED image (a robot
camera facing the person) already names the person's real hand. So ``mirrored_input=False`` keeps
MediaPipe's label and ``mirrored_input=True`` (a selfie-flipped stream) swaps it.

Pixels follow docs/conventions.md: u right, v down, centre of the top-left pixel at (0, 0), in the
image that was passed in (a mirrored input keeps its own pixel frame; only handedness is corrected).
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, TypedDict

import numpy as np

from labelbot.drivers.hands_rate import HandsRate
from labelbot.drivers.interfaces import DriverError, HandTracker, Sink
from labelbot.drivers.models import hand_model_path
from labelbot.wire.types import Hand, HandsObservation, RGBDFrame

if TYPE_CHECKING:   # mediapipe loads its native runtime at import: only the tracker's first use pays for it
    from mediapipe.tasks.python.vision import HandLandmarker, HandLandmarkerResult

log = logging.getLogger(__name__)

RunningMode = Literal["image", "video"]


class Confidences(TypedDict, total=False):
    """MediaPipe's thresholds, as keyword options of the trackers (and of the config's hands options)."""

    min_detection_confidence: float
    min_presence_confidence: float
    min_tracking_confidence: float


class TrackerOptions(Confidences, total=False):
    """The keyword options :func:`~labelbot.drivers.hands_split.hand_tracker` takes besides its own."""

    mode: RunningMode
    num_hands: int


N_LANDMARKS = 21
INDEX_FINGERTIP = 8
WRIST = 0

# Skeleton edges between the 21 MediaPipe landmarks (for drawing).
HAND_CONNECTIONS: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 4),             # thumb
    (0, 5), (5, 6), (6, 7), (7, 8),             # index
    (5, 9), (9, 10), (10, 11), (11, 12),        # middle
    (9, 13), (13, 14), (14, 15), (15, 16),      # ring
    (13, 17), (0, 17), (17, 18), (18, 19), (19, 20),  # little + palm
)

_SWAP = {"left": "right", "right": "left"}


# the largest image handed to the model (the Azure Kinect's largest color mode is 12.6 MP);
# beyond it MediaPipe needs gigabytes and can crash the process
MAX_IMAGE_PIXELS = 50_000_000


def check_color_image(color_rgb: np.ndarray) -> np.ndarray:
    """A C-contiguous ``(H, W, 3) uint8`` RGB image, or ValueError naming what is wrong."""
    if not isinstance(color_rgb, np.ndarray):
        raise ValueError(f"color image must be a numpy array, got {type(color_rgb).__name__}")
    if color_rgb.ndim != 3 or color_rgb.shape[2] != 3:
        raise ValueError(f"color image must have shape (H, W, 3) RGB, got {color_rgb.shape}")
    if color_rgb.dtype != np.uint8:
        raise ValueError(f"color image must be uint8, got {color_rgb.dtype}")
    if color_rgb.shape[0] == 0 or color_rgb.shape[1] == 0:
        raise ValueError(f"color image is empty: {color_rgb.shape}")
    if color_rgb.shape[0] * color_rgb.shape[1] > MAX_IMAGE_PIXELS:
        raise ValueError(f"color image is {color_rgb.shape[1]}x{color_rgb.shape[0]} pixels; at most "
                         f"{MAX_IMAGE_PIXELS / 1e6:g} MP are tracked")
    return np.ascontiguousarray(color_rgb)


class MediaPipeHandTracker(HandTracker):
    """Detects up to ``num_hands`` hands per color image with MediaPipe's HandLandmarker.

    ``mode="video"`` for a stream (tracking between frames; timestamps are taken from
    ``stamp_ns`` in ms and forced strictly increasing), ``mode="image"`` for unrelated stills.
    The model is loaded on the first :meth:`detect` (or :meth:`open`); use one tracker per thread.
    """

    def __init__(self, model_path: str | None = None, *, mode: RunningMode = "video", num_hands: int = 2,
                 min_detection_confidence: float = 0.5, min_presence_confidence: float = 0.5,
                 min_tracking_confidence: float = 0.5, mirrored_input: bool = False) -> None:
        if mode not in ("image", "video"):
            raise ValueError(f"mode must be 'image' or 'video', got {mode!r}")
        if num_hands < 1:
            raise ValueError(f"num_hands must be >= 1, got {num_hands}")
        for name, value in (("min_detection_confidence", min_detection_confidence),
                            ("min_presence_confidence", min_presence_confidence),
                            ("min_tracking_confidence", min_tracking_confidence)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        self.model_path = hand_model_path(model_path)
        self.mode: RunningMode = mode
        self.num_hands = num_hands
        self.min_detection_confidence = min_detection_confidence
        self.min_presence_confidence = min_presence_confidence
        self.min_tracking_confidence = min_tracking_confidence
        self.mirrored_input = mirrored_input
        self._landmarker: HandLandmarker | None = None
        self._last_video_ms: int | None = None

    def open(self) -> HandLandmarker:
        """Loads the model (done automatically by the first detect); returns it."""
        if self._landmarker is not None:
            return self._landmarker
        from mediapipe.tasks.python import BaseOptions, vision  # lazy: start-up cost (mediapipe, only where it is used)

        running_mode = vision.RunningMode.VIDEO if self.mode == "video" else vision.RunningMode.IMAGE
        options = vision.HandLandmarkerOptions(
            base_options=BaseOptions(model_asset_path=str(self.model_path)),
            running_mode=running_mode,
            num_hands=self.num_hands,
            min_hand_detection_confidence=self.min_detection_confidence,
            min_hand_presence_confidence=self.min_presence_confidence,
            min_tracking_confidence=self.min_tracking_confidence,
        )
        try:
            self._landmarker = vision.HandLandmarker.create_from_options(options)
        except (ValueError, RuntimeError) as exc:
            raise DriverError(f"cannot load the hand model {self.model_path}: {exc}") from exc
        return self._landmarker

    def detect(self, color_rgb: np.ndarray, stamp_ns: int, frame_seq: int = 0) -> HandsObservation:
        """Hands in one RGB image; the observation carries the given ``stamp_ns`` and ``frame_seq``.

        Hands are ordered left to right in the image (by wrist u).
        """
        import mediapipe as mp  # lazy: start-up cost (mediapipe, only where it is used)

        image = check_color_image(color_rgb)
        landmarker = self.open()
        mp_image = mp.Image(image_format=mp.ImageFormat.SRGB, data=image)
        if self.mode == "video":
            result = landmarker.detect_for_video(mp_image, self._video_timestamp_ms(stamp_ns))
        else:
            result = landmarker.detect(mp_image)
        height_px, width_px = image.shape[:2]
        hands = [self._to_hand(result, i, width_px, height_px) for i in range(len(result.hand_landmarks))]
        hands.sort(key=lambda h: float(h.landmarks_px[WRIST, 0]))
        return HandsObservation(stamp_ns=int(stamp_ns), hands=tuple(hands), image_width=width_px,
                                image_height=height_px, frame_seq=int(frame_seq))

    def close(self) -> None:
        if self._landmarker is not None:
            self._landmarker.close()
            self._landmarker = None

    def _video_timestamp_ms(self, stamp_ns: int) -> int:
        # MediaPipe VIDEO mode needs strictly increasing ms; equal or older stamps
        # (two frames in one ms, a replay restarting) are nudged forward.
        stamp_ms = int(stamp_ns) // 1_000_000
        if self._last_video_ms is not None and stamp_ms <= self._last_video_ms:
            stamp_ms = self._last_video_ms + 1
        self._last_video_ms = stamp_ms
        return stamp_ms

    def _to_hand(self, result: HandLandmarkerResult, i: int, width_px: int, height_px: int) -> Hand:
        category = result.handedness[i][0]
        side = category.category_name.strip().lower()
        if side not in _SWAP:
            raise DriverError(f"MediaPipe reported an unknown handedness label {category.category_name!r}")
        if self.mirrored_input:
            side = _SWAP[side]
        normalized = np.array([[p.x, p.y, p.z] for p in result.hand_landmarks[i]], dtype=np.float64)
        # Normalized x/y span the image edges; shift by half a pixel to the pixel-centre convention.
        landmarks_px = normalized[:, :2] * np.array([width_px, height_px]) - 0.5
        world_m = None
        if i < len(result.hand_world_landmarks):
            world_m = np.array([[p.x, p.y, p.z] for p in result.hand_world_landmarks[i]], dtype=np.float64)
        return Hand(handedness=side, score=float(category.score), landmarks_px=landmarks_px,
                    landmarks_z=normalized[:, 2].copy(), world_m=world_m)


class HandsWorker:
    """Runs a tracker on its own thread over camera frames, latest frame wins.

    :meth:`submit` puts a frame in a one-slot mailbox; a frame still waiting there is replaced
    and counted as dropped (``drop_counter()`` is called once per drop), so latency stays bounded
    when the model is slower than the camera. Each processed frame's :class:`HandsObservation`
    (stamped with the SOURCE frame's ``stamp_ns`` and ``seq``) goes to ``sink``.
    With a ``rate`` (:class:`~labelbot.drivers.hands_rate.HandsRate`) the frames it does not want
    are not queued and count as ``skipped``: ``processed + dropped + skipped == submitted``.
    """

    def __init__(self, tracker: HandTracker, sink: Sink[HandsObservation],
                 drop_counter: Callable[[], None] | None = None, name: str = "hands-worker",
                 rate: HandsRate | None = None) -> None:
        self._tracker = tracker
        self.rate = rate
        self._sink = sink
        self._drop_counter = drop_counter
        self._cond = threading.Condition()
        self._pending: RGBDFrame | None = None
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.submitted = 0
        self.processed = 0
        self.dropped = 0
        self.skipped = 0
        self.errors = 0

    def start(self) -> None:
        """Starts the thread (submit also starts it on first use)."""
        with self._cond:
            if self._stopping:
                raise RuntimeError("HandsWorker was stopped; make a new one")
            if not self._thread.is_alive():
                self._thread.start()

    def submit(self, frame: RGBDFrame) -> None:
        """Offers a frame; returns at once. Ignored (and counted dropped) after stop."""
        with self._cond:
            self.submitted += 1
            if self._stopping:
                self._count_drop()
                return
            if not self._thread.is_alive():
                self._thread.start()
            if self.rate is not None and not self.rate.take(frame.stamp_ns):
                self.skipped += 1
                return
            if self._pending is not None:
                self._count_drop()
            self._pending = frame
            self._cond.notify()

    def stop(self, timeout_s: float | None = None) -> None:
        """Ends the thread after the frame in progress; a frame still waiting counts as dropped."""
        with self._cond:
            self._stopping = True
            if self._pending is not None:
                self._pending = None
                self._count_drop()
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout_s)

    def __enter__(self) -> "HandsWorker":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _count_drop(self) -> None:
        self.dropped += 1
        if self._drop_counter is not None:
            self._drop_counter()

    def _next_frame(self) -> RGBDFrame | None:
        """The next frame to track (waits for it), or None once stopped."""
        with self._cond:
            while self._pending is None and not self._stopping:
                self._cond.wait()
            if self._stopping:
                return None
            frame, self._pending = self._pending, None
            return frame

    def _run(self) -> None:
        while (frame := self._next_frame()) is not None:
            try:
                color = frame.color_rgb      # a camera's compressed frame is decoded here, once
            except ValueError as exc:
                self.errors += 1
                self.processed += 1
                log.warning("hand tracking skipped a frame: %s", exc)
                continue
            try:
                observation = self._tracker.detect(color, frame.stamp_ns, frame.seq)
            except Exception:  # one bad frame must not end the stream
                self.errors += 1
                self.processed += 1
                log.exception("hand tracking failed on frame seq=%s stamp_ns=%s", frame.seq, frame.stamp_ns)
                continue
            self.processed += 1
            if self.rate is not None:
                self.rate.observed(observation)
            try:
                self._sink(observation)
            except Exception:
                log.exception("hands sink failed on frame seq=%s", frame.seq)
