"""The seam between the labeling service and whoever paces its inputs.

On the robot nobody does: the drivers deliver at their own rate and :class:`NoPacer` ignores every
call. A lockstep simulation (``labelbot demo``) advances its clock only when the service has caught
up, so it implements :class:`Pacer` and waits on what the service reports here instead of reading
the service's internals.

Threads: every method is called from the service's worker thread, right after the fact it reports;
an implementation must not block and must not call back into the service.
"""
from __future__ import annotations

from typing import Protocol

from labelbot.service.core.inbox import InboxKind


class Pacer(Protocol):
    """What the service tells a pacer (all calls from the worker thread)."""

    def handled(self, kind: InboxKind, stamp_ns: int) -> None:
        """An inbox message of ``kind`` stamped ``stamp_ns`` (0: no stamp) is fully handled: the
        dialog has run and its actions are done."""

    def hold(self, holding: bool) -> None:
        """True: a halt or the end of the scan waits for a view still being written; False: the
        event it held is released and handled."""

    def goal_sent(self, goal_id: int) -> None:
        """The base was sent to scan stop ``goal_id``."""

    def goal_reached(self, goal_id: int) -> None:
        """The base halted at stop ``goal_id``."""

    def goal_cancelled(self) -> None:
        """The goal in flight (if any) was cancelled."""


class NoPacer:
    """The production pacer: nothing waits on the service."""

    def handled(self, kind: InboxKind, stamp_ns: int) -> None:
        pass

    def hold(self, holding: bool) -> None:
        pass

    def goal_sent(self, goal_id: int) -> None:
        pass

    def goal_reached(self, goal_id: int) -> None:
        pass

    def goal_cancelled(self) -> None:
        pass
