"""Robust averaging of the 20 repeated samples of a feature point."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.service.geometry.sampler import DEFAULT_SAMPLES, robust_point

TRUE_M = np.array([0.12, -0.05, 1.30])


def noisy_samples(rng, n=DEFAULT_SAMPLES, sigma_m=0.002) -> np.ndarray:
    return TRUE_M + rng.normal(scale=sigma_m, size=(n, 3))


def test_outliers_are_dropped_and_inliers_averaged():
    rng = np.random.default_rng(1)
    s = noisy_samples(rng)
    s[[2, 7, 11]] = [[0.12, -0.05, 2.9], [0.5, 0.3, 1.3], [0.12, -0.05, 0.0]]   # depth spikes / misdetections
    r = robust_point(s)
    assert r.accepted and r.reason is None
    assert r.n_samples == 20 and r.n_inliers == 17
    clean = np.delete(s, [2, 7, 11], axis=0)
    np.testing.assert_allclose(r.point_m, clean.mean(axis=0), atol=1e-12)
    assert np.linalg.norm(r.point_m - TRUE_M) < 0.002
    expected_spread = np.sqrt(np.mean(np.sum((clean - clean.mean(axis=0)) ** 2, axis=1)))
    assert r.spread_m == pytest.approx(expected_spread)
    # A plain mean would be dragged far away by the outliers.
    assert np.linalg.norm(s.mean(axis=0) - TRUE_M) > 0.02


def test_nan_rows_are_dropped_and_counted():
    rng = np.random.default_rng(2)
    s = noisy_samples(rng)
    s[[0, 5]] = np.nan
    s[9, 2] = np.inf
    r = robust_point(s)
    assert r.accepted and r.n_nan == 3 and r.n_samples == 20 and r.n_inliers == 17
    assert np.all(np.isfinite(r.point_m))


def test_identical_samples_are_all_inliers():
    r = robust_point(np.tile(TRUE_M, (12, 1)))
    assert r.accepted and r.n_inliers == 12 and r.spread_m < 1e-12
    np.testing.assert_allclose(r.point_m, TRUE_M)


def test_too_few_inliers_is_refused_with_reason():
    rng = np.random.default_rng(3)
    s = noisy_samples(rng, n=20)
    s[:12] = np.nan
    r = robust_point(s)
    assert not r.accepted and r.n_inliers == 8 and "only 8 inliers" in r.reason


def test_too_spread_is_refused_with_reason():
    rng = np.random.default_rng(4)
    r = robust_point(noisy_samples(rng, sigma_m=0.02))
    assert not r.accepted and "spread" in r.reason and r.spread_m > 0.01


def test_all_nan_and_bad_shape():
    r = robust_point(np.full((20, 3), np.nan))
    assert not r.accepted and r.point_m is None and r.n_nan == 20 and "no finite" in r.reason
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        robust_point(np.zeros((5, 2)))
