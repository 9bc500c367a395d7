"""Which camera frames the hand model runs on: every frame in the dialog states that take hand
commands, a low rate elsewhere (the robot's CPU is left to SLAM and navigation during the scan).

The dialog state comes from the service (its ``dialog_state`` message on the bus, or the service
itself when the tracker runs in its process); :meth:`HandsRate.set_phase` is called on every change.
The low rate keeps the hands input fresh (the service pauses the dialog when an input is silent for
its ``stale_after_s``), so it must give a frame well within that time. In ``wake_states`` a hand
seen at the low rate switches to every frame for ``wake_s`` (a person stepping up to the robot).

Time is the frames' own stamps (nanoseconds), so a replay or a simulated clock is gated the same
way. Thread-safe: ``set_phase`` comes from the bus's thread, ``take`` / ``observed`` from the camera's
and the tracker's threads.
"""
from __future__ import annotations

import threading
from collections.abc import Iterable

from labelbot.wire.types import HandsObservation

NS = 1_000_000_000


class HandsRate:
    """Decides per frame (by its stamp) whether the hand model runs on it.

    ``phase`` None (no dialog state known yet) counts as a full-rate state: a hands driver started
    before the service tracks every frame until it hears the state.
    """

    def __init__(self, full_states: Iterable[str], low_rate_hz: float, wake_states: Iterable[str] = (),
                 wake_s: float = 2.0) -> None:
        if not low_rate_hz > 0:
            raise ValueError(f"low_rate_hz must be > 0, got {low_rate_hz}")
        if wake_s < 0:
            raise ValueError(f"wake_s must be >= 0, got {wake_s}")
        self.full_states = frozenset(full_states)
        self.wake_states = frozenset(wake_states)
        self.low_period_ns = int(NS / low_rate_hz)
        self.wake_ns = int(wake_s * NS)
        self._lock = threading.Lock()
        self._phase: str | None = None
        self._last_taken_ns: int | None = None
        self._awake_until_ns = -1
        self.taken = 0
        self.skipped = 0

    @property
    def phase(self) -> str | None:
        with self._lock:
            return self._phase

    def set_phase(self, state: str | None) -> None:
        """The dialog's state changed (or was repeated)."""
        with self._lock:
            self._phase = state

    def full_rate(self, stamp_ns: int) -> bool:
        """Does every frame stamped ``stamp_ns`` go to the model now?"""
        with self._lock:
            return self._full_locked(stamp_ns)

    def _full_locked(self, stamp_ns: int) -> bool:
        return self._phase is None or self._phase in self.full_states or stamp_ns <= self._awake_until_ns

    def take(self, stamp_ns: int) -> bool:
        """Should the model run on the frame stamped ``stamp_ns``? Counts the answer."""
        with self._lock:
            last = self._last_taken_ns
            # a frame is due when a low-rate period has passed since the last one taken; a stamp that
            # went backwards (a replay restarting) is due at once
            due = (self._full_locked(stamp_ns) or last is None or stamp_ns < last
                   or stamp_ns - last >= self.low_period_ns)
            if due:
                self._last_taken_ns = stamp_ns
                self.taken += 1
            else:
                self.skipped += 1
            return due

    def observed(self, obs: HandsObservation) -> None:
        """The model's answer for a frame: a hand seen in a wake state keeps every frame for ``wake_s``."""
        with self._lock:
            if obs.hands and self._phase in self.wake_states and self.wake_ns > 0:
                self._awake_until_ns = max(self._awake_until_ns, obs.stamp_ns + self.wake_ns)
