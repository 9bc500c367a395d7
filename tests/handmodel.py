"""A small kinematic hand template that renders synthetic MediaPipe-order landmarks.

Used by tests and simulations to make hand streams for a gesture without a camera.
Hand frame (palm units, 1 = wrist to middle MCP): x towards the thumb side of a right hand,
y from the wrist along the middle finger, z out of the palm (towards the viewer when the palm
faces the camera). Finger flexion turns the phalanges about the x axis towards +z.
The hand is tilted out of plane, projected orthographically onto the image, turned in the
image plane, optionally mirrored, scaled to pixels and moved; output is ``(21, 2)`` pixels.
"""
from __future__ import annotations

import numpy as np
import numpy.typing as npt

# MCP position (x, y) and phalanx lengths (proximal, middle, distal) of the long fingers.
_FINGERS = {
    "index": ((0.32, 0.95), (0.45, 0.27, 0.20)),
    "middle": ((0.08, 1.00), (0.50, 0.30, 0.22)),
    "ring": ((-0.14, 0.94), (0.46, 0.28, 0.20)),
    "little": ((-0.33, 0.82), (0.36, 0.21, 0.18)),
}
# Flexion per joint (MCP, PIP, DIP), degrees.
_EXTENDED_DEG = (5.0, 5.0, 3.0)
_CURLED_DEG = (85.0, 100.0, 55.0)

# Thumb CMC, MCP, IP, tip in the hand frame.
_THUMB_EXTENDED = np.array([[0.25, 0.18, 0.0], [0.55, 0.38, 0.05], [0.78, 0.55, 0.08],
                            [0.98, 0.70, 0.10]])
_THUMB_FOLDED = np.array([[0.22, 0.20, 0.0], [0.42, 0.42, 0.15], [0.32, 0.62, 0.30],
                          [0.12, 0.70, 0.35]])

# Which fingers are extended in each gesture's template.
TEMPLATES: dict[str, dict[str, bool]] = {
    "pointing": {"thumb": False, "index": True, "middle": False, "ring": False, "little": False},
    "fist": {"thumb": False, "index": False, "middle": False, "ring": False, "little": False},
    "open_palm": {"thumb": True, "index": True, "middle": True, "ring": True, "little": True},
    "thumb_up": {"thumb": True, "index": False, "middle": False, "ring": False, "little": False},
    # Not one of the gestures: a "victory" sign.
    "victory": {"thumb": False, "index": True, "middle": True, "ring": False, "little": False},
}


def _rot_x(a_rad: float) -> np.ndarray:
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a_rad: float) -> np.ndarray:
    c, s = np.cos(a_rad), np.sin(a_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hand_pose_3d(extended: dict[str, bool], spread_deg: float = 8.0) -> np.ndarray:
    """The 21 landmarks of the template in the hand frame, ``(21, 3)`` palm units."""
    pts = np.zeros((21, 3))
    pts[1:5] = _THUMB_EXTENDED if extended["thumb"] else _THUMB_FOLDED
    for k, (name, ((x, y), lengths)) in enumerate(_FINGERS.items()):
        base = 5 + 4 * k
        pts[base] = (x, y, 0.0)
        # Extended fingers fan out (index towards the thumb side) by spread_deg per finger.
        fan = np.radians(spread_deg * (1.5 - k) if extended[name] else 0.0)
        direction = np.array([np.sin(fan), np.cos(fan), 0.0])
        flex = _EXTENDED_DEG if extended[name] else _CURLED_DEG
        angle = 0.0
        pos = pts[base].copy()
        for j, length in enumerate(lengths):
            angle += np.radians(flex[j])
            # Flexion about the x axis tips the segment from +y towards +z.
            seg = direction * np.cos(angle) * length + np.array([0.0, 0.0, np.sin(angle) * length])
            pos = pos + seg
            pts[base + 1 + j] = pos
    return pts


def synthetic_hand(gesture: str, *, roll_deg: float = 0.0, scale_px: float = 100.0,
                   center_px: npt.ArrayLike = (320.0, 240.0), mirror: bool = False, tilt_x_deg: float = 0.0,
                   tilt_y_deg: float = 0.0, noise_px: float = 0.0,
                   rng: np.random.Generator | None = None) -> np.ndarray:
    """``(21, 2)`` pixel landmarks of a template hand making ``gesture``.

    ``roll_deg`` turns the hand in the image plane, ``tilt_*_deg`` turn it out of plane before
    projection, ``scale_px`` is the palm size in pixels, ``mirror`` makes a left hand,
    ``noise_px`` adds Gaussian noise (needs ``rng`` or uses a fixed seed).
    """
    if gesture not in TEMPLATES:
        raise ValueError(f"unknown gesture template {gesture!r}; known: {sorted(TEMPLATES)}")
    if scale_px <= 0:
        raise ValueError(f"scale_px must be positive, got {scale_px}")
    pts = hand_pose_3d(TEMPLATES[gesture])
    pts = pts @ (_rot_y(np.radians(tilt_y_deg)) @ _rot_x(np.radians(tilt_x_deg))).T
    uv = pts[:, :2] * np.array([1.0, -1.0])  # hand y up -> image v down
    if mirror:
        uv[:, 0] = -uv[:, 0]
    c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
    uv = uv @ np.array([[c, -s], [s, c]]).T
    uv = uv * scale_px + np.asarray(center_px, dtype=np.float64)
    if noise_px > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
    return uv
