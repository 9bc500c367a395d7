"""A corrected (optimized) SLAM trajectory: poses by stamp, read from TUM files or handed over.

``labelbot relabel --trajectory FILE`` reads TUM files (one pose a line: ``t x y z qx qy qz qw``,
``t`` in seconds, the quaternion Hamilton x y z w; ``#`` comments and blank lines skipped), the
format RTAB-Map and most SLAM tools export. :meth:`Trajectory.at` gives the pose at a stamp:
translation interpolated linearly and rotation by slerp between the two poses around it
(:func:`labelbot.wire.spatial.interpolate_pose`); None outside the trajectory's time span.
"""
from __future__ import annotations

import math
import os
import pathlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labelbot.wire.spatial import interpolate_pose, matrix_from_quat


class TrajectoryError(ValueError):
    """A trajectory file or message is unusable; the message names the line or pose."""


@dataclass(frozen=True)
class Trajectory:
    """Poses ``T_world_<frame>`` (N, 4, 4) at ``stamps_ns`` (N,), strictly increasing."""

    stamps_ns: np.ndarray
    poses: np.ndarray

    @staticmethod
    def from_poses(stamps_ns: Sequence[int], poses: Sequence[np.ndarray], what: str = "trajectory") -> Trajectory:
        """Sorted by stamp; a TrajectoryError for a non-finite pose or two poses with one stamp."""
        stamps = np.asarray([int(s) for s in stamps_ns], dtype=np.int64)
        T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4) if len(poses) else np.zeros((0, 4, 4))
        if len(stamps) != len(T):
            raise TrajectoryError(f"{what}: {len(stamps)} stamps for {len(T)} poses")
        if not np.all(np.isfinite(T)):
            raise TrajectoryError(f"{what}: a pose is not finite")
        order = np.argsort(stamps, kind="stable")
        stamps, T = stamps[order], T[order]
        dup = np.nonzero(np.diff(stamps) == 0)[0]
        if dup.size:
            raise TrajectoryError(f"{what}: two poses at t = {stamps[dup[0]] / 1e9:.9f} s")
        return Trajectory(stamps, T)

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    @property
    def span_ns(self) -> tuple[int, int] | None:
        return None if not len(self) else (int(self.stamps_ns[0]), int(self.stamps_ns[-1]))

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """The pose at ``stamp_ns`` (linear + slerp between its neighbours), None outside the span."""
        if not len(self):
            return None
        s = int(stamp_ns)
        if s < self.stamps_ns[0] or s > self.stamps_ns[-1]:
            return None
        i = int(np.searchsorted(self.stamps_ns, s, side="left"))
        if self.stamps_ns[i] == s:
            return self.poses[i].copy()
        t0, t1 = int(self.stamps_ns[i - 1]), int(self.stamps_ns[i])
        return interpolate_pose(self.poses[i - 1], self.poses[i], (s - t0) / (t1 - t0))


def parse_tum(text: str, where: str = "trajectory") -> Trajectory:
    """The poses of a TUM trajectory text; TrajectoryError naming ``where:line`` for a bad line."""
    stamps: list[int] = []
    poses: list[np.ndarray] = []
    seen: dict[int, int] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        body = line.split("#", 1)[0].strip()
        if not body:
            continue
        fields = body.replace(",", " ").split()
        if len(fields) != 8:
            raise TrajectoryError(f"{where}:{number}: expected 8 numbers 't x y z qx qy qz qw', "
                                  f"got {len(fields)}: {line.strip()[:60]!r}")
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise TrajectoryError(f"{where}:{number}: not a number in {line.strip()[:60]!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise TrajectoryError(f"{where}:{number}: not finite: {line.strip()[:60]!r}")
        try:
            R = matrix_from_quat(values[4:8])
        except ValueError as exc:
            raise TrajectoryError(f"{where}:{number}: bad quaternion ({exc})") from None
        stamp = int(round(values[0] * 1e9))
        if stamp in seen:
            raise TrajectoryError(f"{where}:{number}: the same time as line {seen[stamp]} ({values[0]!r} s)")
        seen[stamp] = number
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = values[1:4]
        stamps.append(stamp)
        poses.append(T)
    if not poses:
        raise TrajectoryError(f"{where}: no poses (TUM lines 't x y z qx qy qz qw')")
    return Trajectory.from_poses(stamps, poses, where)


def read_tum(path: str | os.PathLike) -> Trajectory:
    """A TUM trajectory file; TrajectoryError (naming the file and line) when it is unusable."""
    p = pathlib.Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{p}: cannot read it ({getattr(exc, 'strerror', None) or exc})") from None
    return parse_tum(text, str(p))


def format_tum(traj: Trajectory) -> str:
    """The trajectory as TUM lines (seconds with 9 decimals)."""
    from labelbot.wire.spatial import quat_from_matrix
    lines = []
    for s, T in zip(traj.stamps_ns, traj.poses):
        x, y, z, w = quat_from_matrix(T[:3, :3])
        lines.append(f"{int(s) // 1_000_000_000}.{int(s) % 1_000_000_000:09d} {T[0, 3]:.9f} {T[1, 3]:.9f} "
                     f"{T[2, 3]:.9f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}")
    return "\n".join(lines) + "\n"
