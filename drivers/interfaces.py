"""One interface per driver kind. Real, replayed, simulated and fake drivers all honour these.

Lifecycle (the same for every kind):

* construct with a validated config (nothing is opened in ``__init__``);
* ``start(sink)`` opens the device or connection and begins calling ``sink(message)``
  from the driver's own thread; it raises :class:`DriverError` with a reason if it cannot;
* ``stop()`` ends delivery, joins threads and releases the device; it is idempotent;
* drivers are context managers: ``with driver: ...`` stops on exit.

Sinks must be quick (they usually post to a queue); a slow sink delays the driver only.
"""
from __future__ import annotations

import abc
from collections.abc import Callable
from typing import Generic, Self, TypeVar

import numpy as np

from labelbot.wire.types import BaseGoal, BaseState, CameraIntrinsics, HandsObservation, RGBDFrame, SlamPose, Utterance

M = TypeVar("M")
Sink = Callable[[M], None]


class DriverError(RuntimeError):
    """A driver could not start or lost its device; the message says why and what to check."""


class Driver(abc.ABC, Generic[M]):
    kind: str = "driver"
    # True: the data comes from another process over the bus (then the bus's liveliness token says
    # whether the driver is alive); False: the driver runs in this process
    remote: bool = False

    @abc.abstractmethod
    def start(self, sink: Sink[M]) -> None: ...

    @abc.abstractmethod
    def stop(self) -> None: ...

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


class Camera(Driver[RGBDFrame]):
    """Delivers color frames with depth registered to color."""

    kind = "camera"

    @property
    @abc.abstractmethod
    def intrinsics(self) -> CameraIntrinsics:
        """Color-camera intrinsics; valid after ``start``."""


class HandTracker(abc.ABC):
    """Turns a color image into hands. Not a source: the hands driver feeds it frames."""

    kind = "hands"
    remote: bool = False           # a tracker always runs in this process

    @abc.abstractmethod
    def detect(self, color_rgb: np.ndarray, stamp_ns: int, frame_seq: int = 0) -> HandsObservation: ...

    def close(self) -> None:  # noqa: B027 - optional: trackers without resources need not close
        pass

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Speech(Driver[Utterance]):
    """Delivers recognised utterances (partial and final)."""

    kind = "speech"


class Slam(Driver[SlamPose]):
    """Delivers the camera-base pose in the world frame."""

    kind = "slam"


class Base(Driver[BaseState]):
    """Delivers base motion state and accepts goals."""

    kind = "base"

    @abc.abstractmethod
    def send_goal(self, goal: BaseGoal) -> None: ...

    @abc.abstractmethod
    def cancel(self) -> None: ...
