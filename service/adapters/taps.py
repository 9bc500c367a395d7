"""Taps on the service's in-process drivers: what they deliver also goes to an observer.

Drivers that run inside the service process (the Kinect or replay camera, the MediaPipe tracker,
typed or offline speech) hand their messages straight to the service; they never cross the bus.
The live Foxglove server and the session recorder still need to see them, so the node wraps those
drivers here. A tap is called on the driver's own thread before the service gets the message; it
must not block (both observers only queue), and a tap that raises is logged and never stops the
driver. Drivers fed over the bus are left alone: observers listen to the bus for those.

Lifecycle: :func:`tap_drivers` before the service starts the drivers; the wrappers start, stop and
close the wrapped driver and pass every other attribute through.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from labelbot.drivers.interfaces import Camera, HandTracker, Sink, Speech
from labelbot.wire.types import CameraIntrinsics, HandsObservation, RGBDFrame, Utterance

log = logging.getLogger("labelbot.service")

Tap = Callable[[Any], None]


def _call(tap: Tap, name: str, message: Any) -> None:
    try:
        tap(message)
    except Exception:  # noqa: BLE001 - an observer must never stop a driver
        log.exception("the %s tap failed", name)


class _TappedSource:
    """A driver with ``start(sink)`` / ``stop()`` whose messages also go to ``tap``."""

    def __init__(self, inner: Any, tap: Tap, name: str) -> None:
        self.inner, self._tap, self._name = inner, tap, name
        self.kind, self.remote = getattr(inner, "kind", name), bool(getattr(inner, "remote", False))

    def start(self, sink: Sink[Any]) -> None:
        def both(message: Any) -> None:
            _call(self._tap, self._name, message)
            sink(message)
        self.inner.start(both)

    def stop(self) -> None:
        self.inner.stop()

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


class TappedCamera(_TappedSource, Camera):
    """An in-process camera whose frames (:class:`RGBDFrame`) also go to the tap."""

    def __init__(self, inner: Camera, tap: Callable[[RGBDFrame], None]) -> None:
        super().__init__(inner, tap, "camera")

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.inner.intrinsics


class TappedSpeech(_TappedSource, Speech):
    """In-process speech whose utterances (:class:`Utterance`) also go to the tap."""

    def __init__(self, inner: Speech, tap: Callable[[Utterance], None]) -> None:
        super().__init__(inner, tap, "speech")


class TappedTracker(HandTracker):
    """An in-process hand tracker whose observations also go to the tap."""

    def __init__(self, inner: HandTracker, tap: Callable[[HandsObservation], None]) -> None:
        self.inner, self._tap = inner, tap

    def detect(self, color_rgb: Any, stamp_ns: int, frame_seq: int = 0) -> HandsObservation:
        obs = self.inner.detect(color_rgb, stamp_ns, frame_seq)
        _call(self._tap, "hands", obs)
        return obs

    def close(self) -> None:
        self.inner.close()

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)


def tap_drivers(drivers: dict[str, Any], camera: Callable[[RGBDFrame], None] | None = None,
                speech: Callable[[Utterance], None] | None = None,
                hands: Callable[[HandsObservation], None] | None = None) -> dict[str, Any]:
    """``drivers`` (as :func:`~labelbot.service.adapters.driver_factory.build_drivers` makes them) with the
    in-process camera, speech and hand tracker tapped by the callables given; taps stack."""
    out = dict(drivers)
    cam, spk, tracker = drivers.get("camera"), drivers.get("speech"), drivers.get("tracker")
    if camera is not None and isinstance(cam, Camera) and not cam.remote:
        out["camera"] = TappedCamera(cam, camera)
    if speech is not None and isinstance(spk, Speech) and not spk.remote:
        out["speech"] = TappedSpeech(spk, speech)
    if hands is not None and isinstance(tracker, HandTracker):
        out["tracker"] = TappedTracker(tracker, hands)
    return out
