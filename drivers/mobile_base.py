"""Mobile-base motion: odometry samples and the halt rule that turns them into :class:`BaseState`.

A *halt* is the base moving slower than both thresholds (linear m/s and angular rad/s) for at least
``settle_s``; ``halted_since_ns`` is the stamp of the first slow sample of that stretch (the halt start),
so the service can ask SLAM for poses taken after the base really stopped.
"""
from __future__ import annotations

import math
import threading

from labelbot.wire.types import BaseState, OdometrySample


class HaltDetector:
    """Moving/halted from a stream of odometry samples or base states (stamps must not go back)."""

    def __init__(self, speed_threshold_mps: float = 0.01, angular_threshold_radps: float = 0.02,
                 settle_s: float = 0.5) -> None:
        for name, value in (("speed_threshold_mps", speed_threshold_mps),
                            ("angular_threshold_radps", angular_threshold_radps), ("settle_s", settle_s)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"HaltDetector {name} must be a finite number >= 0, got {value!r}")
        self.speed_threshold_mps = float(speed_threshold_mps)
        self.angular_threshold_radps = float(angular_threshold_radps)
        self.settle_ns = int(round(settle_s * 1e9))
        self._slow_since_ns: int | None = None
        self._last_stamp_ns: int | None = None
        self._lock = threading.Lock()

    def reset(self) -> None:
        with self._lock:
            self._slow_since_ns = None
            self._last_stamp_ns = None

    def update(self, sample: OdometrySample | BaseState) -> BaseState:
        """Feeds one sample; returns the base state at its stamp with ``halted`` by the settle rule."""
        lin, ang = float(sample.linear_mps), float(sample.angular_radps)
        if not (math.isfinite(lin) and math.isfinite(ang)):
            raise ValueError(f"odometry at {sample.stamp_ns} ns has a non-finite velocity ({lin}, {ang})")
        with self._lock:
            if self._last_stamp_ns is not None and sample.stamp_ns < self._last_stamp_ns:
                # time went back (replay restarted, clock reset): start over
                self._slow_since_ns = None
            self._last_stamp_ns = sample.stamp_ns
            slow = abs(lin) < self.speed_threshold_mps and abs(ang) < self.angular_threshold_radps
            if not slow:
                self._slow_since_ns = None
            elif self._slow_since_ns is None:
                self._slow_since_ns = sample.stamp_ns
            since = self._slow_since_ns         # None exactly when the base is not slow
            halted = since is not None and sample.stamp_ns - since >= self.settle_ns
            return BaseState(stamp_ns=sample.stamp_ns, linear_mps=lin, angular_radps=ang, halted=halted,
                             halted_since_ns=since if halted else None,
                             goal_id=getattr(sample, "goal_id", None))
