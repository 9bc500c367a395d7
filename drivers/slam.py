"""SLAM pose stream -> latest pose and pose at a stamp (nearest or SLERP-interpolated).

Poses are ``T_world_camerabase`` (4×4, metres) as in docs/conventions.md. Quaternions here are
``(x, y, z, w)`` (ROS order), unit length.
"""
from __future__ import annotations

import bisect
import threading
from collections import deque

import numpy as np

from labelbot.wire.spatial import interpolate_pose
from labelbot.wire.types import SlamPose


class SlamTracker:
    """Keeps the recent SLAM poses (thread-safe; ``push`` is a driver sink).

    ``stale_after_s``: the stream counts as stale when the newest pose is older than this.
    ``history_s``: how far back poses are kept for ``pose_at``.
    """

    def __init__(self, stale_after_s: float = 1.0, history_s: float = 30.0, max_poses: int = 4096) -> None:
        if not stale_after_s > 0 or not history_s > 0:
            raise ValueError("SlamTracker stale_after_s and history_s must be > 0")
        self.stale_after_ns = int(stale_after_s * 1e9)
        self.history_ns = int(history_s * 1e9)
        self._poses: deque[SlamPose] = deque(maxlen=max_poses)
        self._stamps: deque[int] = deque(maxlen=max_poses)
        self._latest: SlamPose | None = None
        self._lock = threading.Lock()

    def push(self, pose: SlamPose) -> None:
        T = np.asarray(pose.T_world_camerabase, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise ValueError(f"SLAM pose at {pose.stamp_ns} ns is not a finite 4x4 matrix")
        with self._lock:
            self._latest = pose
            if self._stamps and pose.stamp_ns <= self._stamps[-1]:
                if pose.stamp_ns == self._stamps[-1]:
                    self._poses[-1] = pose
                    return
                # time went back (replay restarted): forget the old timeline
                self._poses.clear()
                self._stamps.clear()
            self._poses.append(pose)
            self._stamps.append(pose.stamp_ns)
            while self._stamps and pose.stamp_ns - self._stamps[0] > self.history_ns:
                self._poses.popleft()
                self._stamps.popleft()

    __call__ = push

    @property
    def latest(self) -> SlamPose | None:
        with self._lock:
            return self._latest

    @property
    def quality(self) -> float:
        """Tracking quality of the newest pose, 0..1 (0 when lost or nothing received)."""
        p = self.latest
        return 0.0 if p is None or not p.tracking else float(p.quality)

    @property
    def tracking(self) -> bool:
        p = self.latest
        return bool(p is not None and p.tracking)

    def is_stale(self, now_ns: int) -> bool:
        p = self.latest
        return p is None or now_ns - p.stamp_ns > self.stale_after_ns

    def pose_at(self, stamp_ns: int, max_skew_s: float) -> tuple[SlamPose | None, str]:
        """The pose at ``stamp_ns`` and why (or why not).

        Between two tracking poses that are both within ``max_skew_s`` of the stamp, the pose is
        interpolated (translation linear, rotation SLERP). Otherwise the nearest tracking pose within
        ``max_skew_s`` is returned. ``(None, reason)`` when no pose qualifies.
        """
        max_skew_ns = int(max_skew_s * 1e9)
        with self._lock:
            stamps = list(self._stamps)
            poses = list(self._poses)
        if not poses:
            return None, "no SLAM pose received yet"
        i = bisect.bisect_left(stamps, stamp_ns)
        if i < len(stamps) and stamps[i] == stamp_ns:
            p = poses[i]
            return (p, "exact") if p.tracking else (None, "SLAM was not tracking at that stamp")
        before = poses[i - 1] if i > 0 else None
        after = poses[i] if i < len(poses) else None
        near = [p for p in (before, after) if p is not None and abs(p.stamp_ns - stamp_ns) <= max_skew_ns]
        if not near:
            gaps = [abs(p.stamp_ns - stamp_ns) / 1e9 for p in (before, after) if p is not None]
            return None, (f"no SLAM pose within {max_skew_s:.3f} s of the stamp "
                          f"(nearest is {min(gaps):.3f} s away)")
        tracking = [p for p in near if p.tracking]
        if not tracking:
            return None, "SLAM was not tracking around that stamp"
        if len(tracking) == 2 and before is not None and after is not None:
            t = (stamp_ns - before.stamp_ns) / (after.stamp_ns - before.stamp_ns)
            T = interpolate_pose(before.T_world_camerabase, after.T_world_camerabase, t)
            return SlamPose(stamp_ns=stamp_ns, T_world_camerabase=T, tracking=True,
                            quality=min(before.quality, after.quality), frame_id=before.frame_id), "interpolated"
        return tracking[0], "nearest"
