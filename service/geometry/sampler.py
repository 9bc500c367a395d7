"""Robust averaging of repeated 3D samples of one feature point (the paper's "20 records" step).

Samples are camera-frame points in metres. Outliers are found by their distance to the per-axis
median, with a MAD-based threshold; the inliers are averaged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_SAMPLES = 20
# The MAD threshold never drops below this, so near-identical samples are not split apart.
_MIN_THRESHOLD_M = 0.002
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class SampledPoint:
    """Result of ``robust_point``. ``spread_m`` = RMS distance of the inliers to their mean."""

    point_m: np.ndarray | None
    n_samples: int
    n_inliers: int
    spread_m: float
    accepted: bool
    reason: str | None = None
    n_nan: int = 0


def robust_point(samples: np.ndarray, min_inliers: int = 10, max_spread_m: float = 0.01,
                 k: float = 3.0) -> SampledPoint:
    """Mean of the inlier samples ``(N, 3)`` (metres) after dropping NaN rows and outliers.

    A sample is an inlier when its distance to the per-axis median is at most
    ``median(d) + k · 1.4826 · MAD(d)`` (at least 2 mm). Refused (``accepted=False``, with a
    reason, ``point_m`` still the inlier mean when there is one) when fewer than ``min_inliers``
    inliers remain or their spread exceeds ``max_spread_m``.
    """
    s = np.asarray(samples, dtype=np.float64)
    if s.ndim == 1 and s.shape[0] == 3:
        s = s.reshape(1, 3)
    if s.ndim != 2 or s.shape[1] != 3:
        raise ValueError(f"samples must have shape (N, 3), got {s.shape}")
    n_samples = s.shape[0]
    finite = np.all(np.isfinite(s), axis=1)
    n_nan = int(n_samples - finite.sum())
    s = s[finite]
    if s.shape[0] == 0:
        return SampledPoint(None, n_samples, 0, float("nan"), False,
                            f"no finite samples ({n_nan} of {n_samples} had NaN/inf)", n_nan)
    median = np.median(s, axis=0)
    dist = np.linalg.norm(s - median, axis=1)
    med_d = np.median(dist)
    mad = np.median(np.abs(dist - med_d))
    threshold = max(med_d + k * _MAD_TO_SIGMA * mad, _MIN_THRESHOLD_M)
    inliers = s[dist <= threshold]
    point = inliers.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((inliers - point) ** 2, axis=1))))
    n_in = int(inliers.shape[0])
    reason = None
    if n_in < min_inliers:
        reason = (f"only {n_in} inliers of {n_samples} samples ({n_nan} NaN), need {min_inliers}")
    elif spread > max_spread_m:
        reason = f"inliers spread {spread * 1000:.1f} mm, more than {max_spread_m * 1000:.1f} mm"
    return SampledPoint(point, n_samples, n_in, spread, reason is None, reason, n_nan)
