"""The labeling service's parts: the action dispatch table, the drivers' remote flag, the pacer seam."""
from __future__ import annotations

import dataclasses

import pytest

from labelbot.dialogs import events as ev
from labelbot.drivers import zenoh_io
from labelbot.drivers.interfaces import Base, Camera, Driver, HandTracker, Slam, Speech
from labelbot.service.core import labeling_service as service_mod
from labelbot.service.core.inbox import InboxItem, WriteResult
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings, UnhandledAction
from labelbot.service.core.pacer import NoPacer, Pacer


class _Idle:
    def start(self, sink) -> None:
        pass

    def stop(self) -> None:
        pass


class FakeCamera(_Idle, Camera):
    @property
    def intrinsics(self):
        raise AssertionError("not needed here")


class FakeSpeech(_Idle, Speech):
    pass


class FakeSlam(_Idle, Slam):
    pass


class FakeBase(_Idle, Base):
    def send_goal(self, goal) -> None:
        pass

    def cancel(self) -> None:
        pass


class FakeHands(_Idle, Driver):
    kind = "hands"


def _service(**kw) -> LabelingService:
    return LabelingService(ServiceSettings(), camera=FakeCamera(), speech=FakeSpeech(), slam=FakeSlam(),
                           base=FakeBase(), hands=FakeHands(), **kw)


def test_every_dialog_action_has_a_handler():
    svc = _service()
    assert set(service_mod.ACTION_TYPES) == set(ev.Action.__args__)
    assert set(svc._actions) == set(ev.Action.__args__)


def test_a_missing_handler_fails_at_construction(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class NewAction:
        pass

    monkeypatch.setattr(service_mod, "ACTION_TYPES", (*service_mod.ACTION_TYPES, NewAction))
    with pytest.raises(UnhandledAction, match="NewAction"):
        _service()


def test_an_unknown_action_at_run_time_raises():
    with pytest.raises(UnhandledAction):
        _service()._do(object())  # type: ignore[arg-type]


def test_drivers_say_whether_they_are_remote():
    for cls in (zenoh_io.ZenohCamera, zenoh_io.ZenohHands, zenoh_io.ZenohSpeech, zenoh_io.ZenohSlam,
                zenoh_io.ZenohBase):
        assert cls.remote is True, cls
    assert FakeCamera.remote is False and HandTracker.remote is False


def test_driver_status_uses_the_remote_flag():
    FakeRemoteSlam = type("RemoteSlam", (FakeSlam,), {"remote": True})
    svc = LabelingService(ServiceSettings(), camera=FakeCamera(), speech=FakeSpeech(), slam=FakeRemoteSlam(),
                          hands=FakeHands(), alive_drivers=lambda: set())
    assert svc.driver_status() == {"camera": "in-process", "hands": "in-process", "speech": "in-process",
                                   "slam": "missing"}


def test_inbox_items_carry_the_stamp_of_driver_messages_only():
    assert InboxItem("written", WriteResult(1, "v", 123)).stamp_ns == 0
    assert InboxItem("remote", ev.RemoteScan(stamp_s=1.0)).stamp_ns == 0


def test_the_production_pacer_is_a_pacer():
    pacer: Pacer = NoPacer()
    pacer.handled("frame", 1)
    pacer.hold(True)
    pacer.goal_sent(1)
    pacer.goal_reached(1)
    pacer.goal_cancelled()
