"""Input staleness: when did camera, hands and SLAM last deliver, and which have stopped.

:class:`FreshnessWatch` turns "no camera frame for ``stale_after_s``" (SLAM: no pose, or SLAM lost)
into one :class:`~labelbot.dialogs.events.InputStale` event, and the first message after it into
:class:`~labelbot.dialogs.events.InputFresh`.

Threads: only the service's worker thread calls it (``seen`` per message, ``check`` per loop);
``stale_inputs`` may be read from any thread for the status.
"""
from __future__ import annotations

import logging

from labelbot.dialogs import events as ev
from labelbot.drivers.slam import SlamTracker
from labelbot.service.runtime.settings import NS

log = logging.getLogger("labelbot.service")

WATCHED = ("camera", "hands", "slam")


class FreshnessWatch:
    """The newest stamp seen per input and the stale flags of the watched ones."""

    def __init__(self, stale_after_s: float, slam: SlamTracker) -> None:
        self._stale_ns = int(stale_after_s * NS)
        self._slam = slam
        self._stale: dict[str, bool] = {source: False for source in WATCHED}
        self._last_seen_ns: dict[str, int] = {}

    def seen(self, source: str, stamp_ns: int) -> None:
        """A message of ``source`` stamped ``stamp_ns`` arrived."""
        self._last_seen_ns[source] = max(stamp_ns, self._last_seen_ns.get(source, 0))

    def check(self, now_ns: int) -> list[ev.InputStale | ev.InputFresh]:
        """The events for every watched input whose state changed by ``now_ns``."""
        out: list[ev.InputStale | ev.InputFresh] = []
        for source in WATCHED:
            seen = self._last_seen_ns.get(source)
            if seen is None:
                continue  # not started yet: the dialog's own timeouts cover it
            if source == "slam":
                stale = self._slam.is_stale(now_ns) or not self._slam.tracking
            else:
                stale = now_ns - seen > self._stale_ns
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
