"""Value types that cross driver boundaries. Units are in the names; frames follow docs/conventions.md.

All stamps are integer nanoseconds on the producer's clock (``time.time_ns()`` for
live sources, the recording's clock for replay, the simulation clock in the simulator).
"""
from __future__ import annotations

import threading
import unicodedata
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

Handedness = Literal["left", "right"]

# The six feature points the person shows, in the order they are asked for (docs/dialog.md):
# corners P0-P3, then Aux1 and Aux2 on the P1-P2 edge. The one home of these names.
POINT_NAMES: tuple[str, ...] = ("P0", "P1", "P2", "P3", "Aux1", "Aux2")

# The label rules, the one home of them: a name, owner or place is at most MAX_FIELD_CHARS characters
# of printable text, wherever it enters (the spoken label, `objects rename`, the object map, a session).
MAX_FIELD_CHARS = 64
# control characters (ESC, NUL, newline, tab, DEL, C1), surrogates, line and paragraph separators
_UNPRINTABLE_CATEGORIES = frozenset({"Cc", "Cs", "Zl", "Zp"})
# bidi embeddings, overrides and isolates (text that displays in another order than it reads)
_BIDI_CONTROLS = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069")


def label_text_problem(text: object, what: str = "name") -> str | None:
    """Why ``text`` cannot be a label's name, owner or place (``what`` names it), None when it can:
    not a string, longer than MAX_FIELD_CHARS, or holding a character that is not printable. The
    reason never quotes the text (it may hold terminal escapes)."""
    if not isinstance(text, str):
        return f"the {what} must be text, got {type(text).__name__}"
    if len(text) > MAX_FIELD_CHARS:
        return f"the {what} is {len(text)} characters long; at most {MAX_FIELD_CHARS}"
    for k, c in enumerate(text):
        if c in _BIDI_CONTROLS or unicodedata.category(c) in _UNPRINTABLE_CATEGORIES:
            return f"the {what} holds a character that is not printable (U+{ord(c):04X} at {k + 1})"
    return None


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole + Brown–Conrady distortion of the color camera.

    ``K`` is 3×3. ``distortion`` has OpenCV's rational-model order
    ``k1 k2 p1 p2 k3 k4 k5 k6`` (what the Azure Kinect reports); zeros mean none.
    """

    width: int
    height: int
    K: np.ndarray
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(8))

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        d = np.zeros(8)
        given = np.asarray(self.distortion, dtype=np.float64).ravel()
        if given.size > 8:
            raise ValueError(f"distortion has {given.size} coefficients, at most 8 (k1 k2 p1 p2 k3 k4 k5 k6)")
        d[: given.size] = given
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError("K must be finite with positive focal lengths")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "distortion", d)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @classmethod
    def from_pinhole(cls, width: int, height: int, fx: float, fy: float, cx: float, cy: float,
                     distortion: npt.ArrayLike | None = None) -> "CameraIntrinsics":
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        return cls(width, height, K, np.zeros(8) if distortion is None else np.asarray(distortion))

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "K": self.K.tolist(),
                "distortion": self.distortion.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraIntrinsics":
        """Reads our own form (``K``, ``distortion``) or the plain ``fx fy cx cy`` form."""
        if "K" in d:
            return cls(int(d["width"]), int(d["height"]), np.asarray(d["K"], float),
                       np.asarray(d.get("distortion") or np.zeros(8), float))
        return cls.from_pinhole(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                                float(d["cx"]), float(d["cy"]), d.get("distortion"))


def distort_normalized(xy: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """The meaning of :attr:`CameraIntrinsics.distortion`: ideal normalised coordinates ``(N, 2)``
    (x/z, y/z) -> distorted ones, OpenCV's rational model ``k1 k2 p1 p2 k3 k4 k5 k6``."""
    k1, k2, p1, p2, k3, k4, k5, k6 = np.asarray(distortion, dtype=np.float64)
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=1)


@dataclass(frozen=True)
class RGBDFrame:
    """One color image with depth registered to it (same size, same intrinsics)."""

    stamp_ns: int
    color_rgb: np.ndarray          # (H, W, 3) uint8, RGB order
    depth_mm: np.ndarray           # (H, W) uint16 millimetres, 0 = no reading
    intrinsics: CameraIntrinsics
    frame_id: str = "camera_color_optical"
    seq: int = 0


class EncodedColorFrame(RGBDFrame):
    """An :class:`RGBDFrame` whose color arrived compressed (a camera's MJPEG) and is decoded on first use.

    ``color_rgb`` decodes ``encoded`` with ``decode`` (bytes -> (H, W, 3) uint8 RGB) once, in the thread
    that first reads it, and keeps the result; a frame nobody looks at (the hand model watches a few a
    second, a view is saved at a halt) is never decoded. Reading it raises ValueError, one line naming
    the frame, when the bytes do not decode to an image of the depth's size (any size for a color-only
    frame, whose depth is empty). Construct it with keywords.
    """

    encoded: bytes
    encoding: str                   # what ``encoded`` is: "jpeg"
    _decode: Callable[[bytes], np.ndarray]
    _color: np.ndarray | None
    _lock: threading.Lock

    def __init__(self, *, stamp_ns: int, encoded: bytes, decode: Callable[[bytes], np.ndarray],
                 depth_mm: np.ndarray, intrinsics: CameraIntrinsics, frame_id: str = "camera_color_optical",
                 seq: int = 0, encoding: str = "jpeg") -> None:
        for name, value in (("stamp_ns", stamp_ns), ("depth_mm", depth_mm), ("intrinsics", intrinsics),
                            ("frame_id", frame_id), ("seq", seq), ("encoded", encoded), ("encoding", encoding),
                            ("_decode", decode), ("_color", None), ("_lock", threading.Lock())):
            object.__setattr__(self, name, value)   # a frozen dataclass's fields, set once here

    @property
    def color_rgb(self) -> np.ndarray:
        with self._lock:
            color = self._color
            if color is None:
                try:
                    color = self._decode(self.encoded)
                except Exception as e:  # noqa: BLE001 - a decoder's own error becomes the one line below
                    raise ValueError(f"frame seq={self.seq}: its {len(self.encoded)} bytes of color did not "
                                     f"decode: {e}") from None
                if (color is None or color.dtype != np.uint8 or color.ndim != 3
                        or (self.depth_mm.size and color.shape[:2] != self.depth_mm.shape[:2])):
                    got = "nothing" if color is None else f"{color.shape} {color.dtype}"
                    raise ValueError(f"frame seq={self.seq}: its {len(self.encoded)} bytes of color decoded to "
                                     f"{got}, not the depth's {self.depth_mm.shape[:2]} uint8")
                object.__setattr__(self, "_color", color)
            return color

    @property
    def decoded(self) -> bool:
        """Whether some consumer has read ``color_rgb`` yet."""
        return self._color is not None


@dataclass(frozen=True)
class Hand:
    """One detected hand. ``handedness`` is the person's real hand, not the mirrored label."""

    handedness: Handedness
    score: float                   # handedness confidence, 0..1
    landmarks_px: np.ndarray       # (21, 2) float pixels (u right, v down), MediaPipe order
    landmarks_z: np.ndarray        # (21,) relative depth MediaPipe reports (wrist = 0, scale ~ x)
    world_m: np.ndarray | None = None  # (21, 3) metric hand-centred landmarks when available


@dataclass(frozen=True)
class HandsObservation:
    """All hands seen in one color frame; ``stamp_ns`` is that frame's capture stamp."""

    stamp_ns: int
    hands: tuple[Hand, ...]
    image_width: int
    image_height: int
    frame_seq: int = 0

    def hand(self, side: Handedness) -> Hand | None:
        """The most confident hand of that side, if any."""
        found = [h for h in self.hands if h.handedness == side]
        return max(found, key=lambda h: h.score) if found else None


@dataclass(frozen=True)
class Utterance:
    """Recognised speech. Partial results have ``is_final=False``."""

    stamp_ns: int
    text: str
    is_final: bool = True
    source: str = "typed"          # "azure", "pocketsphinx", "typed", "sim"
    confidence: float | None = None


@dataclass(frozen=True)
class SlamPose:
    """The SLAM camera-base pose in the map (world) frame.

    ``T_world_camerabase`` is 4×4. ``tracking`` is False while SLAM is lost;
    ``quality`` is 0..1 where the SLAM system reports one (1 when unknown but tracking).
    """

    stamp_ns: int
    T_world_camerabase: np.ndarray
    tracking: bool = True
    quality: float = 1.0
    frame_id: str = "map"


@dataclass(frozen=True)
class BaseState:
    """Mobile base motion from odometry; ``halted`` follows the settle rule of the base driver.

    ``goal_status`` is the base's verdict on goal ``goal_id`` once it has one, as Nav2's action status
    reports it: "succeeded", "canceled" or "aborted" (a goal inside an obstacle, no path to it), with the
    base's ``goal_reason`` where it gives one; None while the goal runs or when the base says nothing.
    """

    stamp_ns: int
    linear_mps: float
    angular_radps: float
    halted: bool
    halted_since_ns: int | None = None
    goal_id: int | None = None
    goal_status: str | None = None
    goal_reason: str | None = None


@dataclass(frozen=True)
class BaseGoal:
    """A planar goal for the base in the world frame, optionally with speed limits for the way there
    (None: the base's own; continuous capture drives slowly, service/core/capture.py)."""

    goal_id: int
    x_m: float
    y_m: float
    yaw_rad: float
    max_speed_mps: float | None = None
    max_yaw_rate_radps: float | None = None


@dataclass(frozen=True)
class OdometrySample:
    """One odometry reading (nav_msgs/Odometry): planar pose in the odom frame and body velocities.

    ``linear_mps`` is the signed body speed (forward positive), ``angular_radps`` the yaw rate
    (counter-clockwise positive, REP-103).
    """

    stamp_ns: int
    linear_mps: float
    angular_radps: float
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    goal_id: int | None = None
