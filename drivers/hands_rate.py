"""Which camera frames the hand model runs on: every frame only while a person shows a hand command,
a lower rate while the dialog waits for one, a low rate where it takes none (the robot's CPU is left
to SLAM and navigation).

Per dialog state (the service's ``dialog_state`` message on the bus, or the service itself when the
tracker runs in its process; :meth:`HandsRate.set_phase` is called on every change):

* ``full_states``: every frame, whatever the hands show;
* ``watch_rates`` (state -> Hz): the states that take a hand command, at their own rate until a
  frame shows the start of one (``wakes``: for the dialog, the right hand's gesture with the left
  fist); then at ``awake_rate_hz`` (0 = every frame) until ``wake_s`` after the last frame that
  showed it. The dialog's hold is counted from the first frame that shows the command, so a watch
  rate of r Hz starts a hold at most 1/r s after the person's hands do;
* any other state (scan, save, done, ...): ``low_rate_hz``.

Every rate must keep the hands input fresh (the service pauses the dialog when an input is silent
for its ``stale_after_s``). Rates are kept on a schedule (the n-th frame taken is the first due
after n periods, with a little slack for stamp jitter), so a 15 Hz rate over a
30 fps camera takes every second frame, not every third.

Time is the frames' own stamps (nanoseconds), so a replay or a simulated clock is gated the same
way. Thread-safe: ``set_phase`` comes from the bus's thread, ``take`` / ``observed`` from the camera's
and the tracker's threads; ``wakes`` is called on the tracker's thread.
"""
from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping

from labelbot.wire.types import HandsObservation

NS = 1_000_000_000
SLACK = 0.1           # of a period, at most SLACK_MAX_NS: a frame this early still counts as due (stamp jitter)
SLACK_MAX_NS = 10_000_000

Wakes = Callable[[str | None, HandsObservation], bool]


def any_hand(state: str | None, obs: HandsObservation) -> bool:
    """The simplest wake: any hand in view."""
    return bool(obs.hands)


def _period_ns(rate_hz: float, key: str) -> int:
    if not rate_hz > 0:
        raise ValueError(f"{key} must be > 0, got {rate_hz}")
    return int(NS / rate_hz)


class HandsRate:
    """Decides per frame (by its stamp) whether the hand model runs on it.

    ``phase`` None (no dialog state known yet) counts as a full-rate state: a hands driver started
    before the service tracks every frame until it hears the state.
    """

    def __init__(self, full_states: Iterable[str], low_rate_hz: float,
                 watch_rates: Mapping[str, float] | None = None, wake_s: float = 1.0, *,
                 awake_rate_hz: float = 0.0, wakes: Wakes = any_hand) -> None:
        self.low_period_ns = _period_ns(low_rate_hz, "low_rate_hz")
        if wake_s < 0:
            raise ValueError(f"wake_s must be >= 0, got {wake_s}")
        if awake_rate_hz < 0:
            raise ValueError(f"awake_rate_hz must be >= 0 (0 = every frame), got {awake_rate_hz}")
        self.full_states = frozenset(full_states)
        self.watch_periods_ns = {state: _period_ns(hz, f"the watch rate of {state!r}")
                                 for state, hz in (watch_rates or {}).items()}
        self.wake_states = frozenset(self.watch_periods_ns)
        self.awake_period_ns = _period_ns(awake_rate_hz, "awake_rate_hz") if awake_rate_hz else 0
        self.wake_ns = int(wake_s * NS)
        self.wakes = wakes
        self._lock = threading.Lock()
        self._phase: str | None = None
        self._last_due_ns: int | None = None      # the schedule's time of the last frame taken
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

    def awake(self, stamp_ns: int) -> bool:
        """Is the model awake (a command shown lately, in a state that takes one) at ``stamp_ns``?"""
        with self._lock:
            return self._awake_locked(stamp_ns)

    def _awake_locked(self, stamp_ns: int) -> bool:
        return self._phase in self.wake_states and stamp_ns <= self._awake_until_ns

    def period_ns(self, stamp_ns: int) -> int:
        """The time between frames the model wants at ``stamp_ns`` (0 = every frame)."""
        with self._lock:
            return self._period_locked(stamp_ns)

    def _period_locked(self, stamp_ns: int) -> int:
        phase = self._phase
        if phase is None or phase in self.full_states:
            return 0
        if self._awake_locked(stamp_ns):
            return self.awake_period_ns
        return self.watch_periods_ns.get(phase, self.low_period_ns)

    def take(self, stamp_ns: int) -> bool:
        """Should the model run on the frame stamped ``stamp_ns``? Counts the answer."""
        with self._lock:
            period = self._period_locked(stamp_ns)
            last_due, last = self._last_due_ns, self._last_taken_ns
            # a stamp that went backwards (a replay restarting) is due at once
            if period == 0 or last_due is None or last is None or stamp_ns < last:
                self._last_due_ns = stamp_ns        # (re)start the schedule at this frame
            elif stamp_ns < last_due + period - min(int(SLACK * period), SLACK_MAX_NS):
                self.skipped += 1
                return False
            elif stamp_ns - (last_due + period) >= period:
                self._last_due_ns = stamp_ns        # restart the schedule after a gap
            else:
                self._last_due_ns = last_due + period
            self._last_taken_ns = stamp_ns
            self.taken += 1
            return True

    def observed(self, obs: HandsObservation) -> None:
        """The model's answer for a frame: in a state that takes a hand command, a frame whose hands
        ``wakes`` keeps the model awake until ``wake_s`` after it."""
        with self._lock:
            phase = self._phase
            if phase not in self.wake_states or self.wake_ns <= 0 or obs.stamp_ns <= self._awake_until_ns - self.wake_ns:
                return
        if self.wakes(phase, obs):                  # outside the lock: it classifies the hands
            with self._lock:
                self._awake_until_ns = max(self._awake_until_ns, obs.stamp_ns + self.wake_ns)
