"""In-process drivers that hand their sink to the test, so a test feeds the real service exactly
the messages it means (stamps included)."""
from __future__ import annotations

import scene_util as su

from labelbot.drivers.interfaces import Base, Camera, Driver, Slam, Speech

INTR = su.intrinsics(64, 48, 60.0)


class _Sink:
    def start(self, sink) -> None:
        self.sink = sink

    def stop(self) -> None:
        pass


class SinkCamera(_Sink, Camera):
    @property
    def intrinsics(self):
        return INTR


class SinkSpeech(_Sink, Speech):
    pass


class SinkSlam(_Sink, Slam):
    pass


class SinkBase(_Sink, Base):
    def send_goal(self, goal) -> None:
        pass

    def cancel(self) -> None:
        pass


class SinkHands(_Sink, Driver):
    kind = "hands"
