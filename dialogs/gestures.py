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
    return min(max((x - lo) / (hi - lo), 0.0), 1.0)


def _bend_deg(points: np.ndarray) -> float:
    """Sum of the unsigned turning angles along a polyline, degrees."""
    return float(_bends_deg(points[None])[0])


def _bends_deg(chains: np.ndarray) -> np.ndarray:
    """:func:`_bend_deg` of each polyline of ``chains`` ``(K, N, D)`` at once, ``(K,)`` degrees."""
    seg = np.diff(chains, axis=1)
    norms = np.sqrt(np.einsum("kij,kij->ki", seg, seg))
    na, nb = norms[:, :-1], norms[:, 1:]
    ok = (na >= 1e-9) & (nb >= 1e-9)          # a degenerate segment carries no direction
    dots = np.einsum("kij,kij->ki", seg[:, :-1], seg[:, 1:])
    cos = np.clip(dots / np.where(ok, na * nb, 1.0), -1.0, 1.0)
    return np.where(ok, np.degrees(np.arccos(cos)), 0.0).sum(axis=1)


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


_LONG_CHAINS = np.array([(0, *chain) for chain in _CHAINS.values()])   # wrist, MCP, PIP, DIP, tip


def finger_extension(landmarks: npt.ArrayLike) -> dict[str, float]:
    """Extension 0 (curled) .. 1 (extended) of each finger, keys in ``FINGERS`` order."""
    pts = _as_landmarks(landmarks)
    rel = pts - pts[0]                                   # from the wrist
    dist = np.sqrt(np.einsum("ij,ij->i", rel, rel))      # wrist -> each landmark
    palm = float(np.mean(dist[[5, 9, 13, 17]]))
    if palm < 1e-6:
        raise ValueError("landmarks are degenerate: the palm has zero size")
    out: dict[str, float] = {}

    to_joints = pts[[6, 7, 10, 11, 9]] - pts[4]
    thumb = np.sqrt(np.einsum("ij,ij->i", to_joints, to_joints)) / palm
    out["thumb"] = 0.5 * (_ramp(float(thumb[:4].min()), _THUMB_TO_FINGERS_FOLDED, _THUMB_TO_FINGERS_EXTENDED)
                          + _ramp(float(thumb[4]), _THUMB_TO_MCP_FOLDED, _THUMB_TO_MCP_EXTENDED))

    bends = _bends_deg(pts[_LONG_CHAINS])
    for k, (name, (_mcp, pip, _dip, ftip)) in enumerate(_CHAINS.items()):
        reach = float(dist[ftip]) / max(float(dist[pip]), 1e-9)
        reach_cue = _ramp(reach, _REACH_CURLED, _REACH_EXTENDED)
        bend_cue = _ramp(float(bends[k]), _BEND_CURLED_DEG, _BEND_EXTENDED_DEG)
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
