"""What reaches the service's worker: typed inbox items, the inbox itself, and the frame buffer.

Threads: drivers (each on its own thread), remote control and the writer thread call
:meth:`Inbox.put`; only the worker thread calls :meth:`Inbox.get`. :class:`FrameBuffer` is filled
by the worker and read by the worker (it is locked, so other readers are safe too).
"""
from __future__ import annotations

import logging
import queue
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, TypeAlias

from labelbot.dialogs import events as ev
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.types import BaseState, EncodedColorFrame, HandsObservation, RGBDFrame, SlamPose, Utterance

log = logging.getLogger("labelbot.service")

InboxKind: TypeAlias = Literal["frame", "hands", "speech", "slam", "base", "remote", "written", "proposed", "map"]


@dataclass(frozen=True)
class WriteResult:
    """The writer thread's report on one view: ``view_id`` once written, else None and ``reason``."""

    stop_index: int
    view_id: str | None
    frame_stamp_ns: int
    reason: str | None = None


InboxMessage: TypeAlias = (RGBDFrame | HandsObservation | Utterance | SlamPose | BaseState | ev.Event | WriteResult
                           | OccupancyGrid | Any)


@dataclass(frozen=True)
class InboxItem:
    """One message for the worker: its ``kind`` says what ``message`` is."""

    kind: InboxKind
    message: InboxMessage
    arrived_ns: int = 0       # the service's clock when it reached the inbox (freshness uses it)

    @property
    def stamp_ns(self) -> int:
        """The data stamp of a driver message; 0 for remote events and write results."""
        if self.kind in ("remote", "written", "proposed", "map"):
            return 0
        return int(getattr(self.message, "stamp_ns", 0) or 0)


class Inbox:
    """A bounded queue of :class:`InboxItem`; a full inbox drops (and counts) the message. Each
    item is stamped with ``clock()`` (the service's clock) when it arrives."""

    def __init__(self, maxsize: int = 2000, clock: Callable[[], int] = lambda: 0) -> None:
        self._queue: queue.Queue[InboxItem] = queue.Queue(maxsize=maxsize)
        self._clock = clock
        self.overflowed = 0

    def put(self, kind: InboxKind, message: InboxMessage) -> None:
        try:
            self._queue.put_nowait(InboxItem(kind, message, self._clock()))
        except queue.Full:
            self.overflowed += 1
            if self.overflowed == 1 or self.overflowed % 1000 == 0:
                log.warning("inbox full; dropping a %s message (%d dropped so far)", kind, self.overflowed)

    def get(self, timeout_s: float) -> InboxItem | None:
        """The next item, or None after ``timeout_s`` without one."""
        try:
            return self._queue.get(timeout=timeout_s)
        except queue.Empty:
            return None


class FrameBuffer:
    """The most recent RGB-D frames by stamp (thread-safe), to pair hands and poses with depth.

    At most ``size`` frames, ``max_bytes`` of them (the newest is always kept), and none more than
    ``max_age_s`` older than the newest: a 1280x720 frame is 4.6 MB, and nothing asks for one older
    than SLAM's latency plus a halt's settle window (hands pair within ``[sync] max_skew_s``, a halt's
    capture takes frames after the halt began). The byte bound keeps a camera of large frames (or a
    replayed bag of them) from holding gigabytes: 2 s of 1080p at 30 fps would be 620 MB.
    """

    def __init__(self, size: int = 90, max_age_s: float = 2.0, max_bytes: int = 256 * 1024 * 1024) -> None:
        self._frames: OrderedDict[int, RGBDFrame] = OrderedDict()
        self._size = size
        self._max_age_ns = int(max_age_s * 1e9)
        self._max_bytes = max_bytes
        self._bytes = 0
        self._newest_ns: int | None = None
        self._lock = threading.Lock()

    @staticmethod
    def _nbytes(frame: RGBDFrame) -> int:
        depth = int(frame.depth_mm.nbytes)
        if isinstance(frame, EncodedColorFrame):     # counted as decoded: its first reader decodes it
            return depth + len(frame.encoded) + frame.intrinsics.width * frame.intrinsics.height * 3
        return depth + int(frame.color_rgb.nbytes)

    def push(self, frame: RGBDFrame) -> None:
        with self._lock:
            old = self._frames.pop(frame.stamp_ns, None)
            if old is not None:
                self._bytes -= self._nbytes(old)
            self._frames[frame.stamp_ns] = frame
            self._bytes += self._nbytes(frame)
            self._newest_ns = frame.stamp_ns if self._newest_ns is None else max(self._newest_ns, frame.stamp_ns)
            while len(self._frames) > 1 and (
                    len(self._frames) > self._size or self._bytes > self._max_bytes
                    or next(iter(self._frames)) < self._newest_ns - self._max_age_ns):
                _, gone = self._frames.popitem(last=False)
                self._bytes -= self._nbytes(gone)

    def latest(self) -> RGBDFrame | None:
        with self._lock:
            return next(reversed(self._frames.values()), None)

    def nearest(self, stamp_ns: int, max_skew_ns: int) -> RGBDFrame | None:
        with self._lock:
            best = min(self._frames.values(), key=lambda f: abs(f.stamp_ns - stamp_ns), default=None)
        if best is None or abs(best.stamp_ns - stamp_ns) > max_skew_ns:
            return None
        return best

    def newest_first(self) -> list[RGBDFrame]:
        with self._lock:
            return list(reversed(self._frames.values()))

    def first_after(self, stamp_ns: int) -> list[RGBDFrame]:
        with self._lock:
            return [f for s, f in self._frames.items() if s >= stamp_ns]
