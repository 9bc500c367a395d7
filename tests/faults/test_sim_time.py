"""SLAM stamped in ROS sim time says what is wrong (issue 27, item 9).

Before: a SLAM bridge stamping in sim time (12.5 s after the simulator started) had every pose
dropped (147 in the probe) with one warning, then "is RTAB-Map running and the bridge connected?"
every 10 s. Now the service says how far behind its clock the stamps are, that this looks like sim
time, and which setting bounds it, in the log, in what it waits for and in ``ctl status``
(``stamp_problems``); a clock that is merely off (another machine without NTP) is told apart; the
problem clears once stamps are usable again."""
from __future__ import annotations

import logging
import time

import numpy as np
from fault_fakes import SinkBase, SinkCamera, SinkHands, SinkSlam, SinkSpeech

from labelbot.service.adapters.remote import format_status
from labelbot.service.adapters.waiting import waiting_for
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings
from labelbot.wire.types import SlamPose

NS = 1_000_000_000
NOW_NS = 1_765_000_000 * NS          # the service's clock: the robot's wall clock (2025-12)


def _until(predicate, timeout_s=5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def _service(now):
    slam = SinkSlam()
    svc = LabelingService(ServiceSettings(), camera=SinkCamera(), speech=SinkSpeech(), slam=slam, base=SinkBase(),
                          hands=SinkHands(), clock=lambda: now[0])
    svc.start()
    return svc, slam


def test_poses_in_sim_time_are_named_as_such(caplog):
    now = [NOW_NS]
    svc, slam = _service(now)
    caplog.set_level(logging.WARNING, "labelbot")
    try:
        for k in range(147):
            now[0] += NS // 10
            slam.sink(SlamPose(stamp_ns=int(12.5 * NS) + k * NS // 10, T_world_camerabase=np.eye(4)))
        assert _until(lambda: svc.status()["dropped_stamps"].get("slam") == 147)
        status = svc.status()
        text = status["stamp_problems"]["slam"]
        assert "behind the service's clock" in text and "sim time" in text and "[sync] max_behind_s" in text
        assert "147" in text and "1764999" in text              # how far behind, how many dropped
        said = "; ".join(waiting_for(status))
        assert "sim time" in said and "RTAB-Map running" not in said
        assert "sim time" in format_status(status)             # what `ctl status` prints
        warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING" and "slam" in r.getMessage()]
        assert warnings and "sim time" in warnings[0]
        # the bridge is fixed: stamps on the robot's clock again, the problem goes away
        slam.sink(SlamPose(stamp_ns=now[0], T_world_camerabase=np.eye(4)))
        assert _until(lambda: "slam" not in svc.status().get("stamp_problems", {}))
    finally:
        svc.stop()


def test_a_clock_that_is_merely_off_is_told_apart_from_sim_time():
    now = [NOW_NS]
    svc, slam = _service(now)
    try:
        slam.sink(SlamPose(stamp_ns=NOW_NS - 45 * NS, T_world_camerabase=np.eye(4)))     # 45 s behind
        assert _until(lambda: "slam" in svc.status().get("stamp_problems", {}))
        text = svc.status()["stamp_problems"]["slam"]
        assert "45.0 s behind" in text and "sim time" not in text and "clock" in text
        slam.sink(SlamPose(stamp_ns=NOW_NS + 3600 * NS, T_world_camerabase=np.eye(4)))   # an hour ahead
        assert _until(lambda: "ahead" in svc.status()["stamp_problems"]["slam"])
        assert "[sync] max_ahead_s" in svc.status()["stamp_problems"]["slam"]
    finally:
        svc.stop()
