"""The service's inputs: its drivers (camera, hands, speech, SLAM, base), started into the worker's inbox
and stopped; an in-process hand tracker runs on its own worker thread, fed the camera's frames.

Threads: ``start``/``stop`` run on the thread that starts and stops the service; every driver then
calls its sink (the inbox) from its own thread.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from labelbot.drivers.hands import HandsWorker
from labelbot.drivers.hands_rate import HandsRate
from labelbot.drivers.interfaces import Base, Camera, Driver, HandTracker, Slam, Speech
from labelbot.service.core.freshness import FreshnessWatch
from labelbot.service.core.inbox import InboxKind
from labelbot.service.core.status import AliveFn, driver_status
from labelbot.wire.types import HandsObservation, RGBDFrame

log = logging.getLogger("labelbot.service")

Put = Callable[[InboxKind, Any], None]


class ServiceInputs:
    """Every driver the service reads, and the in-process hand tracker's worker."""

    def __init__(self, *, camera: Camera, speech: Speech, slam: Slam, base: Base | None,
                 hands: Driver[HandsObservation] | None, tracker: HandTracker | None,
                 hands_rate: HandsRate | None, alive: AliveFn | None) -> None:
        if hands is None and tracker is None:
            raise ValueError("the service needs a hands source or a hand tracker")
        self.camera, self.speech, self.slam, self.base = camera, speech, slam, base
        self.hands, self.tracker = hands, tracker
        self._hands_rate = hands_rate       # the in-process tracker's rate per dialog state
        self._alive = alive
        self.hands_worker: HandsWorker | None = None

    def start(self, put: Put) -> None:
        self.camera.start(lambda f: put("frame", f))
        if self.hands is not None:
            self.hands.start(lambda o: put("hands", o))
        else:
            assert self.tracker is not None      # checked at construction: a hands source or a tracker
            self.hands_worker = HandsWorker(self.tracker, lambda o: put("hands", o), rate=self._hands_rate)
            self.hands_worker.start()
        self.speech.start(lambda u: put("speech", u))
        self.slam.start(lambda p: put("slam", p))
        if self.base is not None:
            self.base.start(lambda s: put("base", s))

    def frame(self, frame: RGBDFrame) -> None:
        """A camera frame reached the worker: the in-process hand tracker gets it too."""
        if self.hands_worker is not None:
            self.hands_worker.submit(frame)

    def phase(self, state: str) -> None:
        """The dialog's state: the in-process tracker's rate follows it."""
        if self._hands_rate is not None:
            self._hands_rate.set_phase(state)

    def stop(self) -> None:
        for d in (self.camera, self.hands, self.speech, self.slam, self.base):
            if d is not None:
                try:
                    d.stop()
                except Exception:  # noqa: BLE001 - stopping must go on
                    log.exception("stopping %s failed", getattr(d, "kind", d))
        if self.hands_worker is not None and self.tracker is not None:
            self.hands_worker.stop()
            try:
                self.tracker.close()      # the model (and a split tracker's threads)
            except Exception:  # noqa: BLE001 - stopping must go on
                log.exception("closing the hand tracker failed")

    def status(self, freshness: FreshnessWatch) -> dict[str, str]:
        """kind -> "alive" | "missing" | "in-process" | "stale" for every input the service needs."""
        alive = self._alive() if self._alive else None
        drivers: dict[str, Driver | HandTracker | None] = {
            "camera": self.camera, "hands": self.hands or self.tracker, "speech": self.speech,
            "slam": self.slam, "base": self.base}
        return driver_status(drivers, alive, freshness)
