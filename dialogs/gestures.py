"""Hand gesture classifier on 21 MediaPipe hand landmarks.

Landmarks are ``(21, 2)`` image pixels (u right, v down) or ``(21, 3)``; MediaPipe order:
0 wrist, 1-4 thumb (CMC, MCP, IP, tip), 5-8 index, 9-12 middle, 13-16 ring, 17-20 little
(MCP, PIP, DIP, tip).

Every feature is a ratio of distances or an unsigned joint angle, so the result does not
change with rotation in the image plane, scale, translation, or a left/right mirror.
Each finger gets an *extension* in 0..1 (0.5 = undecided):

- index..little: the smaller of a *reach* cue (wrist→tip distance over wrist→PIP distance; a
  curled finger folds its tip back inside its PIP joint) and a *straightness* cue (the sum
  of the bend angles along wrist→MCP→PIP→DIP→tip; a straight finger projects to a straight
  line from any view). Extended needs both; either one alone shows a curl (short, noisy
  segments of a curled finger can make its angles look straighter than they are).
- thumb: the mean of two distances in palm sizes: tip to the nearest PIP/DIP joint of the
  index and middle fingers, and tip to the middle-finger MCP. A folded thumb lies on the
  curled fingers or across the palm; an extended one sticks out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

GESTURES = ("pointing", "fist", "open_palm", "thumb_up", "other")
FINGERS = ("thumb", "index", "middle", "ring", "little")

# MediaPipe chains (MCP, PIP, DIP, tip) of the four long fingers.
_CHAINS = {"index": (5, 6, 7, 8), "middle": (9, 10, 11, 12), "ring": (13, 14, 15, 16),
           "little": (17, 18, 19, 20)}

# Required finger state per gesture: True = extended, False = curled, None = free.
PATTERNS: dict[str, dict[str, bool | None]] = {
    "pointing": {"thumb": None, "index": True, "middle": False, "ring": False, "little": False},
    "fist": {"thumb": False, "index": False, "middle": False, "ring": False, "little": False},
    "open_palm": {"thumb": True, "index": True, "middle": True, "ring": True, "little": True},
    "thumb_up": {"thumb": True, "index": False, "middle": False, "ring": False, "little": False},
}

# Cue ranges mapped linearly to extension 0..1 (0.5 in the middle). Chosen from real MediaPipe
# output: extended fingers reach ~1.3 with < 45 deg of bend, curled ones < 1.0 with > 150 deg.
_REACH_CURLED, _REACH_EXTENDED = 0.90, 1.30
_BEND_EXTENDED_DEG, _BEND_CURLED_DEG = 40.0, 130.0
# Thumb: folded tips lie within ~0.3 palm of those joints, extended ones > 0.7 away.
_THUMB_TO_FINGERS_FOLDED, _THUMB_TO_FINGERS_EXTENDED = 0.25, 0.65   # palm sizes
_THUMB_TO_MCP_FOLDED, _THUMB_TO_MCP_EXTENDED = 0.30, 0.80         # palm sizes


@dataclass(frozen=True)
class GestureResult:
    """One classified hand. ``score`` 0..1 is the decision margin (0 = on the fence);
    ``fingers`` maps each finger name to its extension 0..1."""

    name: str
    score: float
    fingers: dict[str, float]


def _ramp(x: float, lo: float, hi: float) -> float:
    """0 at ``lo``, 1 at ``hi``, clipped (works for lo > hi too)."""
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def _bend_deg(points: np.ndarray) -> float:
    """Sum of the unsigned turning angles along a polyline, degrees."""
    seg = np.diff(points, axis=0)
    norms = np.linalg.norm(seg, axis=1)
    total = 0.0
    for a, b, na, nb in zip(seg[:-1], seg[1:], norms[:-1], norms[1:]):
        if na < 1e-9 or nb < 1e-9:
            continue  # a degenerate segment carries no direction
        total += float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))
    return total


def _as_landmarks(landmarks: npt.ArrayLike) -> np.ndarray:
    pts = np.asarray(landmarks, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] != 21 or pts.shape[1] not in (2, 3):
        raise ValueError(f"landmarks must have shape (21, 2) or (21, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("landmarks contain NaN or infinite values")
    return pts


def palm_size(landmarks: npt.ArrayLike) -> float:
    """Mean wrist→MCP distance of the four long fingers, in the landmarks' unit."""
    pts = _as_landmarks(landmarks)
    return float(np.mean([np.linalg.norm(pts[i] - pts[0]) for i in (5, 9, 13, 17)]))


def finger_extension(landmarks: npt.ArrayLike) -> dict[str, float]:
    """Extension 0 (curled) .. 1 (extended) of each finger, keys in ``FINGERS`` order."""
    pts = _as_landmarks(landmarks)
    palm = palm_size(pts)
    if palm < 1e-6:
        raise ValueError("landmarks are degenerate: the palm has zero size")
    wrist = pts[0]
    out: dict[str, float] = {}

    tip = pts[4]
    to_fingers = min(float(np.linalg.norm(tip - pts[j])) for j in (6, 7, 10, 11)) / palm
    to_mcp = float(np.linalg.norm(tip - pts[9])) / palm
    out["thumb"] = 0.5 * (_ramp(to_fingers, _THUMB_TO_FINGERS_FOLDED, _THUMB_TO_FINGERS_EXTENDED)
                          + _ramp(to_mcp, _THUMB_TO_MCP_FOLDED, _THUMB_TO_MCP_EXTENDED))

    for name, (mcp, pip, dip, ftip) in _CHAINS.items():
        reach = float(np.linalg.norm(pts[ftip] - wrist)) / max(float(np.linalg.norm(pts[pip] - wrist)), 1e-9)
        reach_cue = _ramp(reach, _REACH_CURLED, _REACH_EXTENDED)
        bend = _bend_deg(pts[[0, mcp, pip, dip, ftip]])
        bend_cue = _ramp(bend, _BEND_CURLED_DEG, _BEND_EXTENDED_DEG)
        out[name] = min(reach_cue, bend_cue)
    return out


def _agreement(fingers: dict[str, float], pattern: dict[str, bool | None]) -> float:
    """Signed margin -1..1 of the weakest constrained finger (> 0: the pattern holds)."""
    margins = [(2.0 * fingers[f] - 1.0) * (1.0 if want else -1.0)
               for f, want in pattern.items() if want is not None]
    return float(min(margins))


def classify(landmarks: npt.ArrayLike) -> GestureResult:
    """Classify one hand into one of ``GESTURES``.

    The gesture whose finger pattern holds with the largest margin wins; its score is that
    margin. When no pattern holds the result is ``"other"`` and the score says how far the
    hand is from the nearest gesture.
    """
    fingers = finger_extension(landmarks)
    scored = {name: _agreement(fingers, pattern) for name, pattern in PATTERNS.items()}
    best = max(scored, key=scored.__getitem__)
    if scored[best] > 0.0:
        return GestureResult(best, scored[best], fingers)
    return GestureResult("other", -scored[best], fingers)
