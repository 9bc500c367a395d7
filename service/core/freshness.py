"""Input staleness: when did camera, hands and SLAM last arrive, and which have stopped.

Freshness is judged on the service's own clock: a message counts at its *arrival* time (the
service clock when it reached the inbox), never at the stamp it carries, so a forged or broken
stamp cannot keep a dead input looking alive. Stamps are still sanity-checked against the arrival
time: a message stamped more than ``max_ahead_s`` ahead of it or ``max_behind_s`` behind it is
dropped before anything uses it, and counted per input (``dropped`` in the status).

:class:`FreshnessWatch` turns "nothing arrived from the camera for ``stale_after_s``" (SLAM: no
pose, or SLAM lost) into one :class:`~labelbot.dialogs.events.InputStale` event, and the first
message after it into :class:`~labelbot.dialogs.events.InputFresh`.

Threads: only the service's worker thread calls ``accept``, ``seen`` and ``check``;
``stale_inputs`` and ``dropped`` may be read from any thread for the status.
"""
from __future__ import annotations

import logging

from labelbot.dialogs import events as ev
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.settings import NS

log = logging.getLogger("labelbot.service")

WATCHED = ("camera", "hands", "slam")
# a stamp before 2001-09-09 (1e9 s of Unix time) is no wall clock of a running robot: it counts from
# a simulator's start (ROS sim time) or from a machine's boot
SIM_TIME_BELOW_NS = 1_000_000_000 * NS


class FreshnessWatch:
    """The newest arrival time per input, the stale flags of the watched ones, and the messages
    dropped for a stamp far from the service's clock."""

    def __init__(self, stale_after_s: float, slam: SlamTracker, max_ahead_s: float = 2.0,
                 max_behind_s: float = 30.0) -> None:
        self._stale_ns = int(stale_after_s * NS)
        self._ahead_ns = int(max_ahead_s * NS)
        self._behind_ns = int(max_behind_s * NS)
        self._slam = slam
        self._stale: dict[str, bool] = {source: False for source in WATCHED}
        self._last_seen_ns: dict[str, int] = {}
        self._dropped: dict[str, int] = {}
        self._logged: set[tuple[str, str]] = set()
        self._off: dict[str, tuple[str, int, int]] = {}   # source -> (why, stamp, arrival) of its newest drop

    def accept(self, source: str, stamp_ns: int, arrived_ns: int) -> bool:
        """Is a message of ``source`` stamped ``stamp_ns`` that arrived at ``arrived_ns`` usable?
        A stamp too far ahead or behind is counted and the message must be dropped."""
        if stamp_ns - arrived_ns > self._ahead_ns:
            why = "ahead of"
        elif arrived_ns - stamp_ns > self._behind_ns:
            why = "behind"
        else:
            self._off.pop(source, None)          # usable again: the problem is over
            return True
        self._dropped[source] = self._dropped.get(source, 0) + 1
        self._off[source] = (why, stamp_ns, arrived_ns)
        if (source, why) not in self._logged:    # once per input and kind: a flood must not flood the log
            self._logged.add((source, why))
            log.warning("dropping %s messages (and counting them): %s", source, self.stamp_problems()[source])
        return False

    def stamp_problems(self) -> dict[str, str]:
        """input -> what is wrong with its stamps, in words, while its newest messages are dropped for
        a stamp far from the service's clock: how far, how many, and the likely cause."""
        out = {}
        for source, (why, stamp_ns, arrived_ns) in list(self._off.items()):
            off_s = abs(stamp_ns - arrived_ns) / NS
            count = self._dropped.get(source, 0)
            if why == "behind":
                limit = f"[sync] max_behind_s = {self._behind_ns / NS:g} s"
                cause = ("sim time? The stamps count from near zero, as ROS sim time (use_sim_time) does: run "
                         "the bridge on the robot's clock" if stamp_ns < SIM_TIME_BELOW_NS else
                         "a clock behind the service's (another machine without NTP/chrony?) or old messages "
                         "replayed without restamping")
            else:
                limit = f"[sync] max_ahead_s = {self._ahead_ns / NS:g} s"
                cause = "a clock ahead of the service's (another machine without NTP/chrony?) or forged stamps"
            out[source] = (f"stamped {off_s:.1f} s {why} the service's clock ({count} dropped; {limit}): {cause}")
        return out

    def seen(self, source: str, arrived_ns: int) -> None:
        """A usable message of ``source`` arrived at ``arrived_ns`` (the service clock)."""
        self._last_seen_ns[source] = max(arrived_ns, self._last_seen_ns.get(source, 0))

    def check(self, now_ns: int) -> list[ev.InputStale | ev.InputFresh]:
        """The events for every watched input whose state changed by ``now_ns``."""
        out: list[ev.InputStale | ev.InputFresh] = []
        for source in WATCHED:
            seen = self._last_seen_ns.get(source)
            if seen is None:
                continue  # not started yet: the dialog's own timeouts cover it
            stale = now_ns - seen > self._stale_ns
            if source == "slam":
                stale = stale or not self._slam.tracking
            if stale != self._stale[source]:
                self._stale[source] = stale
                event = ev.InputStale if stale else ev.InputFresh
                log.info("%s is %s", source, "stale" if stale else "fresh again")
                out.append(event(stamp_s=now_ns / NS, source=source))
        return out

    def is_stale(self, source: str) -> bool:
        return self._stale.get(source, False)

    def stale_inputs(self) -> list[str]:
        return sorted(k for k, v in self._stale.items() if v)

    def dropped(self) -> dict[str, int]:
        """input -> messages dropped for a stamp far from the service's clock."""
        return dict(self._dropped)
