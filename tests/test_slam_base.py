"""SlamTracker (nearest / SLERP / tolerance / staleness) and HaltDetector on synthetic streams."""
from __future__ import annotations

import math

import numpy as np
import pytest

from labelbot.drivers.mobile_base import HaltDetector
from labelbot.drivers.slam import SlamTracker
from labelbot.wire.spatial import matrix_from_quat
from labelbot.wire.types import OdometrySample, SlamPose

MS = 1_000_000


def yaw_pose(x_m: float, yaw_rad: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat([0, 0, math.sin(yaw_rad / 2), math.cos(yaw_rad / 2)])
    T[0, 3] = x_m
    return T


def stream(tracker: SlamTracker, n=20, period_ms=100, lost: set[int] = frozenset()):
    # the camera base moves 0.1 m and turns 0.05 rad per sample
    for i in range(n):
        tracker.push(SlamPose(i * period_ms * MS, yaw_pose(0.1 * i, 0.05 * i), tracking=i not in lost,
                              quality=0.9))


def test_exact_nearest_and_interpolated():
    t = SlamTracker()
    stream(t)
    p, why = t.pose_at(500 * MS, 0.05)
    assert why == "exact" and p.T_world_camerabase[0, 3] == pytest.approx(0.5)
    p, why = t.pose_at(525 * MS, 0.1)
    assert why == "interpolated"
    assert p.T_world_camerabase[0, 3] == pytest.approx(0.525)
    assert math.atan2(p.T_world_camerabase[1, 0], p.T_world_camerabase[0, 0]) == pytest.approx(0.2625)
    assert p.stamp_ns == 525 * MS
    # tolerance smaller than the gap to the far neighbour: the nearest one
    p, why = t.pose_at(520 * MS, 0.03)
    assert why == "nearest" and p.stamp_ns == 500 * MS


def test_slerp_takes_the_short_way_round():
    t = SlamTracker()
    t.push(SlamPose(0, yaw_pose(0, math.radians(170))))
    t.push(SlamPose(100 * MS, yaw_pose(0, math.radians(-170))))
    p, why = t.pose_at(50 * MS, 0.1)
    yaw = math.degrees(math.atan2(p.T_world_camerabase[1, 0], p.T_world_camerabase[0, 0]))
    assert why == "interpolated" and abs(abs(yaw) - 180) < 1e-6


def test_none_with_reasons():
    t = SlamTracker()
    assert t.pose_at(0, 0.1) == (None, "no SLAM pose received yet")
    stream(t, lost={5, 6})
    p, why = t.pose_at(5_000 * MS, 0.05)
    assert p is None and "no SLAM pose within 0.050 s" in why and "3.100 s away" in why
    p, why = t.pose_at(550 * MS, 0.06)
    assert p is None and "not tracking" in why
    p, why = t.pose_at(640 * MS, 0.05)  # lost at 600, tracking at 700 is too far
    assert p is None and "not tracking" in why


def test_quality_staleness_and_restart():
    t = SlamTracker(stale_after_s=0.5)
    assert t.is_stale(0) and t.quality == 0.0 and not t.tracking
    stream(t, n=3)
    assert t.quality == pytest.approx(0.9) and t.tracking
    assert not t.is_stale(600 * MS) and t.is_stale(701 * MS)
    t.push(SlamPose(10 * MS, yaw_pose(9, 0), tracking=False))  # replay restarted: old timeline dropped
    assert t.quality == 0.0 and t.pose_at(100 * MS, 0.05)[0] is None
    with pytest.raises(ValueError, match="not a finite 4x4"):
        t.push(SlamPose(20 * MS, np.full((4, 4), np.nan)))


def odo(t_ms: int, v: float, w: float = 0.0) -> OdometrySample:
    return OdometrySample(stamp_ns=t_ms * MS, linear_mps=v, angular_radps=w)


def test_halt_needs_the_settle_time():
    h = HaltDetector(speed_threshold_mps=0.01, angular_threshold_radps=0.02, settle_s=0.5)
    states = [h.update(odo(t, 0.3)) for t in range(0, 1000, 50)]
    assert not any(s.halted for s in states)
    slow = [h.update(odo(t, 0.004)) for t in range(1000, 1700, 50)]
    halted = [s for s in slow if s.halted]
    assert halted[0].stamp_ns == 1500 * MS  # 0.5 s after the first slow sample
    assert all(s.halted_since_ns == 1000 * MS for s in halted)
    assert not any(s.halted for s in slow if s.stamp_ns < 1500 * MS)
    # turning on the spot is motion
    assert not h.update(odo(1750, 0.0, 0.3)).halted
    assert not h.update(odo(2000, 0.0, 0.0)).halted
    s = h.update(odo(2500, 0.0, 0.0))
    assert s.halted and s.halted_since_ns == 2000 * MS


def test_halt_accepts_negative_speed_and_rejects_nan():
    h = HaltDetector(settle_s=0.0)
    assert not h.update(odo(0, -0.2)).halted
    assert h.update(odo(10, -0.005)).halted
    with pytest.raises(ValueError, match="non-finite velocity"):
        h.update(odo(20, float("nan")))
    with pytest.raises(ValueError, match="settle_s"):
        HaltDetector(settle_s=-1)
