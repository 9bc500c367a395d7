"""An object's colours, up to shading: does a pixel have one of them?

A face in shadow and the same face lit differ in brightness, not in chromaticity ``(r, g) / (r + g
+ b)``. :class:`ColourModel` keeps up to three clusters of an object's pixels in (chromaticity, log
brightness) and says a pixel is the object's colour when it lies within ``chroma_tol`` of a
cluster's chromaticity and within a factor ``bright_factor`` of its brightness. Very dark pixels
(r + g + b < ``min_bright``) have no reliable chromaticity: they match only a dark cluster.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class ColourModel:
    centres: np.ndarray            # (k, 3): r, g chromaticity and log brightness
    chroma_tol: float = 0.03
    bright_factor: float = 3.0
    min_bright: float = 30.0

    @classmethod
    def fit(cls, rgb: np.ndarray, k: int = 3, max_samples: int = 2000) -> "ColourModel | None":
        """The model of pixels ``rgb`` (N, 3) uint8; None for fewer than 20 pixels."""
        pix = np.asarray(rgb).reshape(-1, 3)
        if len(pix) < 20:
            return None
        if len(pix) > max_samples:
            pix = pix[np.linspace(0, len(pix) - 1, max_samples).astype(int)]
        chroma, bright = chromaticity(pix)
        feats = np.column_stack([chroma, np.log(np.maximum(bright, 1.0))]).astype(np.float32)
        k = max(1, min(k, len(feats) // 10))
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 10, 1e-3)
        _, _, centres = cv2.kmeans(feats, k, None, crit, 2, cv2.KMEANS_PP_CENTERS)
        return cls(np.asarray(centres, np.float64))

    def matches(self, rgb: np.ndarray) -> np.ndarray:
        """Bool per pixel of ``rgb`` (..., 3): one of the object's colours."""
        chroma, bright = chromaticity(rgb)
        log_b = np.log(np.maximum(bright, 1.0))
        dark = bright < self.min_bright
        out = np.zeros(bright.shape, bool)
        lim = math.log(self.bright_factor)
        for c in self.centres:
            near_b = np.abs(log_b - c[2]) <= lim
            if c[2] < math.log(self.min_bright):
                out |= dark & near_b
                continue
            d2 = ((chroma - c[:2]) ** 2).sum(axis=-1)
            out |= ~dark & (d2 <= self.chroma_tol ** 2) & near_b
        return out

    def distance(self, other: "ColourModel") -> float:
        """How far apart two models' main colours are (chromaticity, plus brightness ratio / 10)."""
        a, b = self.centres[0], other.centres[0]
        return float(np.hypot(np.linalg.norm(a[:2] - b[:2]), abs(a[2] - b[2]) / 10.0))


def chromaticity(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(r, g) / (r + g + b)`` (..., 2) and the brightness ``r + g + b`` (...) of RGB pixels."""
    c = np.asarray(rgb).astype(np.float32)
    total = c.sum(axis=-1)
    return c[..., :2] / np.maximum(total, 1.0)[..., None], total
