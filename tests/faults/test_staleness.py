"""Staleness on the receiver's clock: a frame stamped a year ahead, then the camera dies, and the
service still pauses after ``stale_after_s`` (before, the forged stamp kept the camera 'fresh' for a
year). Stamps far ahead of or behind the service's clock are dropped and counted in the status.
The real service with its worker thread; the clock is injected (as in the demo) so the test is exact."""
from __future__ import annotations

import time

import numpy as np
from fault_fakes import INTR, SinkBase, SinkCamera, SinkHands, SinkSlam, SinkSpeech

from labelbot.service.config.sections import SlamConfig
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings
from labelbot.wire.types import RGBDFrame, Utterance

NS = 1_000_000_000
YEAR_NS = 365 * 24 * 3600 * NS


def _frame(stamp_ns: int) -> RGBDFrame:
    return RGBDFrame(stamp_ns, np.zeros((48, 64, 3), np.uint8), np.zeros((48, 64), np.uint16), INTR)


def _until(predicate, timeout_s=5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def _service():
    now = [100 * NS]
    camera, speech = SinkCamera(), SinkSpeech()
    svc = LabelingService(ServiceSettings(slam=SlamConfig(stale_after_s=1.0)), camera=camera, speech=speech, slam=SinkSlam(),
                          base=SinkBase(), hands=SinkHands(), clock=lambda: now[0])
    svc.start()
    speech.sink(Utterance(stamp_ns=now[0], text="start", is_final=True))   # the dialog listens (pausable)
    assert _until(lambda: svc.dialog.state == "name")
    return svc, camera, now


def test_a_frame_stamped_a_year_ahead_cannot_keep_a_dead_camera_fresh():
    svc, camera, now = _service()
    try:
        for _ in range(5):
            now[0] += NS // 10
            camera.sink(_frame(now[0]))
        camera.sink(_frame(now[0] + YEAR_NS))          # forged, then the camera dies
        assert _until(lambda: svc.status()["dropped_stamps"] == {"camera": 1})
        now[0] += NS // 2
        time.sleep(0.1)
        assert svc.dialog.state == "name"              # 0.5 s without frames: still fresh
        now[0] += NS
        assert _until(lambda: svc.dialog.state == "paused"), svc.status()
        status = svc.status()
        assert status["stale_inputs"] == ["camera"] and status["drivers"]["camera"] == "stale"
        assert svc.frames.latest().stamp_ns < now[0]   # the forged frame never reached the buffer
        camera.sink(_frame(now[0]))                    # the camera is back: the dialog resumes
        assert _until(lambda: svc.dialog.state == "name")
    finally:
        svc.stop()


def test_stamps_far_behind_are_dropped_and_counted():
    svc, camera, now = _service()
    try:
        camera.sink(_frame(now[0] - 60 * NS))          # a replay without restamping
        camera.sink(_frame(now[0] - YEAR_NS))
        camera.sink(_frame(now[0]))
        assert _until(lambda: svc.status()["dropped_stamps"] == {"camera": 2})
        assert _until(lambda: svc.frames.latest() is not None)
        assert [f.stamp_ns for f in svc.frames.newest_first()] == [now[0]]
    finally:
        svc.stop()
