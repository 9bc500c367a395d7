"""A corrected (optimized) SLAM trajectory: poses by stamp, read from TUM files or handed over.

``labelbot relabel --trajectory FILE`` reads TUM files (one pose a line: ``t x y z qx qy qz qw``,
``t`` in seconds, the quaternion Hamilton x y z w; ``#`` comments and blank lines skipped), the
format RTAB-Map and most SLAM tools export. A file is read line by line into compact arrays (64
bytes a pose), at most ``MAX_POSES`` poses of at most ``MAX_LINE_CHARS`` characters; a time outside
0..2^63 ns, a position 100 km or more from the origin or a quaternion far from unit length is
refused naming the line. :meth:`Trajectory.at` gives the pose at a stamp:
translation interpolated linearly and rotation by slerp between the two poses around it
(:func:`labelbot.wire.spatial.interpolate_pose`); None outside the trajectory's time span.
"""
from __future__ import annotations

import array
import math
import os
import pathlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from labelbot.wire.spatial import interpolate_pose, matrix_from_quat, quat_from_matrix


class TrajectoryError(ValueError):
    """A trajectory file or message is unusable; the message names the line or pose."""


MAX_POSES = 5_000_000          # a trajectory of more poses is refused (RTAB-Map at 30 Hz for 46 h)
MAX_LINE_CHARS = 4096          # a TUM line longer than this is refused (it is not read whole)
MAX_STAMP_S = (2**63 - 1) / 1e9   # int64 nanoseconds, ROS time
MAX_COORD_M = 1e5             # a pose more than 100 km from the map's origin is no pose of this robot


@dataclass(frozen=True)
class Trajectory:
    """Poses ``T_world_<frame>`` at ``stamps_ns`` (N,), strictly increasing, held compactly as
    translations (N, 3) and unit quaternions (N, 4: x, y, z, w); :attr:`poses` gives the (N, 4, 4)
    matrices, :meth:`at` one pose."""

    stamps_ns: np.ndarray
    translations: np.ndarray
    quats: np.ndarray

    @staticmethod
    def from_poses(stamps_ns: Sequence[int], poses: Sequence[np.ndarray], what: str = "trajectory") -> Trajectory:
        """Sorted by stamp; a TrajectoryError for a non-finite pose or two poses with one stamp."""
        stamps = np.asarray([int(s) for s in stamps_ns], dtype=np.int64)
        T = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4) if len(poses) else np.zeros((0, 4, 4))
        if len(stamps) != len(T):
            raise TrajectoryError(f"{what}: {len(stamps)} stamps for {len(T)} poses")
        if not np.all(np.isfinite(T)):
            raise TrajectoryError(f"{what}: a pose is not finite")
        quats = np.array([quat_from_matrix(m[:3, :3]) for m in T]).reshape(-1, 4)
        return Trajectory.from_arrays(stamps, T[:, :3, 3].copy(), quats, what)

    @staticmethod
    def from_arrays(stamps_ns: np.ndarray, translations: np.ndarray, quats: np.ndarray, what: str = "trajectory",
                    lines: np.ndarray | None = None) -> Trajectory:
        """Sorted by stamp (``lines``: where each pose came from, for the message of a repeated stamp)."""
        order = np.argsort(stamps_ns, kind="stable")
        stamps = np.asarray(stamps_ns, np.int64)[order]
        dup = np.nonzero(np.diff(stamps) == 0)[0]
        if dup.size:
            k = int(dup[0])
            if lines is not None:
                a, b = sorted((int(lines[order[k]]), int(lines[order[k + 1]])))
                raise TrajectoryError(f"{what}:{b}: the same time as line {a} ({stamps[k] / 1e9:.9f} s)")
            raise TrajectoryError(f"{what}: two poses at t = {stamps[k] / 1e9:.9f} s")
        q = np.asarray(quats, np.float64)[order]
        q = q / np.linalg.norm(q, axis=1, keepdims=True) if len(q) else q.reshape(0, 4)
        return Trajectory(stamps, np.asarray(translations, np.float64)[order].reshape(-1, 3), q.reshape(-1, 4))

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def pose(self, i: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = matrix_from_quat(self.quats[i])
        T[:3, 3] = self.translations[i]
        return T

    @property
    def poses(self) -> np.ndarray:
        """Every pose as a (N, 4, 4) matrix (built on demand)."""
        return np.array([self.pose(i) for i in range(len(self))]).reshape(-1, 4, 4)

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
            return self.pose(i)
        t0, t1 = int(self.stamps_ns[i - 1]), int(self.stamps_ns[i])
        return interpolate_pose(self.pose(i - 1), self.pose(i), (s - t0) / (t1 - t0))


def _parse_line(line: str, number: int, where: str) -> tuple[int, list[float]] | None:
    """(stamp ns, [x, y, z, qx, qy, qz, qw]) of one TUM line, None for a blank or comment line."""
    body = line.split("#", 1)[0].strip()
    if not body:
        return None
    fields = body.replace(",", " ").split()
    shown = line.strip()[:60]
    if len(fields) != 8:
        raise TrajectoryError(f"{where}:{number}: expected 8 numbers 't x y z qx qy qz qw', got {len(fields)}: {shown!r}")
    try:
        values = [float(f) for f in fields]
    except ValueError:
        raise TrajectoryError(f"{where}:{number}: not a number in {shown!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise TrajectoryError(f"{where}:{number}: not finite: {shown!r}")
    if not 0.0 <= values[0] <= MAX_STAMP_S:
        raise TrajectoryError(f"{where}:{number}: the time {values[0]:g} s is not in 0..{MAX_STAMP_S:.4g} s")
    if max(abs(v) for v in values[1:4]) > MAX_COORD_M:
        raise TrajectoryError(f"{where}:{number}: a position {MAX_COORD_M:g} m or more from the origin: {shown!r}")
    norm = math.sqrt(sum(v * v for v in values[4:8]))
    if not 1e-3 <= norm <= 1e3:
        raise TrajectoryError(f"{where}:{number}: bad quaternion (norm {norm:.3g}; it should be 1)")
    return min(int(round(values[0] * 1e9)), 2**63 - 1), values[1:]


def _read_lines(lines: Iterable[str], where: str) -> Trajectory:
    stamps, values, numbers = array.array("q"), array.array("d"), array.array("q")
    for number, line in enumerate(lines, start=1):
        if len(line) > MAX_LINE_CHARS:
            raise TrajectoryError(f"{where}:{number}: the line is longer than {MAX_LINE_CHARS} characters")
        parsed = _parse_line(line, number, where)
        if parsed is None:
            continue
        if len(stamps) >= MAX_POSES:
            raise TrajectoryError(f"{where}: more than {MAX_POSES} poses; at most that many are read")
        stamps.append(parsed[0])
        values.extend(parsed[1])
        numbers.append(number)
    if not stamps:
        raise TrajectoryError(f"{where}: no poses (TUM lines 't x y z qx qy qz qw')")
    v = np.frombuffer(values, np.float64).reshape(-1, 7)
    return Trajectory.from_arrays(np.frombuffer(stamps, np.int64), v[:, :3], v[:, 3:], where,
                                  np.frombuffer(numbers, np.int64))


def parse_tum(text: str, where: str = "trajectory") -> Trajectory:
    """The poses of a TUM trajectory text; TrajectoryError naming ``where:line`` for a bad line."""
    return _read_lines(text.splitlines(), where)


def _bounded_lines(f: TextIO) -> Iterator[str]:
    """The file's lines, none read beyond MAX_LINE_CHARS + 1 characters (a longer one is cut there)."""
    while True:
        line = f.readline(MAX_LINE_CHARS + 1)
        if not line:
            return
        if len(line) > MAX_LINE_CHARS:
            yield line                  # refused by the reader, naming the line
            return
        yield line


def read_tum(path: str | os.PathLike) -> Trajectory:
    """A TUM trajectory file, read line by line (at most MAX_POSES poses, MAX_LINE_CHARS a line);
    TrajectoryError (naming the file and line) when it is unusable."""
    p = pathlib.Path(path)
    try:
        with open(p, encoding="utf-8") as f:
            return _read_lines(_bounded_lines(f), str(p))
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{p}: cannot read it ({getattr(exc, 'strerror', None) or exc})") from None


def format_tum(traj: Trajectory) -> str:
    """The trajectory as TUM lines (seconds with 9 decimals)."""
    lines = []
    for s, (tx, ty, tz), (x, y, z, w) in zip(traj.stamps_ns, traj.translations, traj.quats):
        lines.append(f"{int(s) // 1_000_000_000}.{int(s) % 1_000_000_000:09d} {tx:.9f} {ty:.9f} "
                     f"{tz:.9f} {x:.9f} {y:.9f} {z:.9f} {w:.9f}")
    return "\n".join(lines) + "\n"
