"""The hand model's rate per dialog state: every frame where the dialog takes hand commands, a low
rate elsewhere; over the real MediaPipe model, the worker, and zenoh's dialog_state key."""
from __future__ import annotations

import pathlib
import threading
import time
import uuid

import cv2
import numpy as np
import pytest

from labelbot.dialogs.machine import STATE_NAMES, Dialog, DialogConfig
from labelbot.drivers.hands import HandsWorker, MediaPipeHandTracker
from labelbot.drivers.hands_rate import HandsRate
from labelbot.drivers.zenoh_io import publish_hands
from labelbot.service.runtime.config import ConfigError, HandsConfig, load_config, parse_config
from labelbot.service.runtime.drivers import hands_rate
from labelbot.wire import messages as m
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.types import CameraIntrinsics, Hand, HandsObservation, RGBDFrame

DATA = pathlib.Path(__file__).parent / "data" / "hand_gestures"
PERIOD_NS = 33_333_333          # a 30 fps camera
FULL = HandsConfig().full_rate_states


def stamps(n: int, start_ns: int = 10_000_000_000) -> list[int]:
    return [start_ns + i * PERIOD_NS for i in range(n)]


def test_full_rate_states_take_every_frame_and_the_rest_the_low_rate():
    rate = HandsRate(FULL, low_rate_hz=3.0)
    assert all(rate.take(s) for s in stamps(30))          # no state heard yet: every frame
    rate.set_phase("P0")
    assert all(rate.take(s) for s in stamps(30, 20_000_000_000))
    rate.set_phase("scan")
    taken = [s for s in stamps(90, 30_000_000_000) if rate.take(s)]   # 3 s of frames
    assert len(taken) == 9 and np.all(np.diff(taken) >= 1_000_000_000 // 3)
    rate.set_phase("ready")                                # back to commands: every frame at once
    assert all(rate.take(s) for s in stamps(5, 40_000_000_000))
    assert rate.taken == 30 + 30 + 9 + 5 and rate.skipped == 90 - 9


def test_a_stamp_going_back_is_taken_and_the_rate_restarts_from_it():
    rate = HandsRate(FULL, low_rate_hz=2.0)
    rate.set_phase("idle")
    assert rate.take(50_000_000_000) and not rate.take(50_100_000_000)
    assert rate.take(1_000_000_000)                        # a replay restarting
    assert not rate.take(1_100_000_000) and rate.take(1_500_000_000)


def hands_obs(stamp_ns: int, n_hands: int) -> HandsObservation:

    hand = Hand(handedness="right", score=0.9, landmarks_px=np.zeros((21, 2)), landmarks_z=np.zeros(21))
    return HandsObservation(stamp_ns=stamp_ns, hands=(hand,) * n_hands, image_width=64, image_height=48)


def test_a_hand_seen_in_a_wake_state_gives_every_frame_for_wake_s():
    rate = HandsRate(FULL, low_rate_hz=2.0, wake_states=("idle",), wake_s=1.0)
    rate.set_phase("idle")
    s = stamps(60)
    assert rate.take(s[0]) and not rate.take(s[1])
    rate.observed(hands_obs(s[0], 0))                       # nobody: stays slow
    assert not rate.take(s[2])
    rate.observed(hands_obs(s[0], 1))                       # a hand: every frame for 1 s after its frame
    assert all(rate.take(t) for t in s[3:30])
    assert not rate.full_rate(s[31]) and not rate.take(s[31])
    rate.set_phase("scan")                                  # not a wake state: a hand changes nothing
    rate.observed(hands_obs(s[40], 2))
    assert not rate.full_rate(s[41])


def test_bad_rates_are_refused():
    with pytest.raises(ValueError, match="low_rate_hz"):
        HandsRate(FULL, low_rate_hz=0.0)
    with pytest.raises(ValueError, match="wake_s"):
        HandsRate(FULL, low_rate_hz=1.0, wake_s=-1.0)


def test_the_default_full_rate_states_are_the_states_that_take_hand_commands():
    dialog = Dialog(DialogConfig.from_dict({}))
    commanding = {s for s in STATE_NAMES if dialog._commands_allowed(s)}
    wake = set(HandsConfig().wake_states)
    assert set(FULL) | wake == commanding       # idle's gesture: a hand seen at the low rate wakes it
    assert not set(FULL) & wake
    cfg = parse_config({})
    rate = hands_rate(cfg)
    assert rate is not None and rate.full_states | set(rate.wake_states) == commanding
    assert hands_rate(parse_config({"hands": {"gate": False}})) is None


@pytest.mark.parametrize("text, message", [
    ('[hands]\nfull_rate_states = ["P7"]', "[hands] full_rate_states: 'P7' is not a dialog state"),
    ('[hands]\nwake_states = ["sleep"]', "[hands] wake_states: 'sleep' is not a dialog state"),
    ('[hands]\nlow_rate_hz = 0', "[hands] low_rate_hz: must be > 0"),
    ('[hands]\nlow_rate_hz = 1.0', "[hands] low_rate_hz: 1 Hz is too low"),
    ('[hands]\nwake_s = -1', "[hands] wake_s: must be >= 0"),
])
def test_config_errors_name_the_key(tmp_path, text, message):
    path = tmp_path / "labelbot.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert message in str(err.value)


def test_a_low_rate_is_fine_when_inputs_go_stale_later(tmp_path):
    path = tmp_path / "labelbot.toml"
    path.write_text("[hands]\nlow_rate_hz = 1.0\n[slam]\nstale_after_s = 2.5\n")
    assert load_config(path).hands.low_rate_hz == 1.0
    path.write_text("[hands]\nlow_rate_hz = 0.5\ngate = false\n")
    assert load_config(path).hands.low_rate_hz == 0.5       # not used without the gate


def photo_frames(n: int, start_ns: int = 10_000_000_000) -> list[RGBDFrame]:
    rgb = cv2.cvtColor(cv2.imread(str(DATA / "fist_02.jpg")), cv2.COLOR_BGR2RGB)
    h, w = rgb.shape[:2]
    intr = CameraIntrinsics.from_pinhole(w, h, 600.0, 600.0, w / 2, h / 2)
    depth = np.zeros((h, w), np.uint16)
    return [RGBDFrame(stamp_ns=s, color_rgb=rgb, depth_mm=depth, intrinsics=intr, seq=i)
            for i, s in enumerate(stamps(n, start_ns))]


def test_the_worker_runs_the_real_model_only_on_the_frames_the_rate_wants():
    rate = HandsRate(FULL, low_rate_hz=3.0)
    rate.set_phase("scan")
    results: list[HandsObservation] = []
    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, results.append, rate=rate)
        frames = photo_frames(60)                   # 2 s at 30 fps
        for frame in frames:
            worker.submit(frame)
            time.sleep(0.002)
        worker.stop(30)
    assert worker.submitted == 60 and worker.skipped == rate.skipped == 54
    assert worker.processed + worker.dropped == rate.taken == 6
    assert all(o.hands for o in results)            # the model really ran on them
    assert [o.stamp_ns for o in results] == sorted(o.stamp_ns for o in results)


def test_the_hands_driver_follows_the_dialog_state_on_the_bus():
    cfg = parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})
    rate = HandsRate(FULL, low_rate_hz=3.0)
    published: list[bytes] = []
    got = threading.Event()
    with Bus(cfg) as service, Bus(cfg, listen=[], connect=service.endpoints) as driver:
        service.subscribe("hands", lambda r: (published.append(r.payload), got.set()))
        with MediaPipeHandTracker(mode="video") as tracker, publish_hands(driver, tracker, rate):
            assert service.wait_alive("hands", 10.0)

            def state(name: str) -> None:
                service.publish("dialog_state", m.encode_json("dialog_state", {
                    "stamp_ns": time.time_ns(), "state": name, "object": None, "points": 0}), m.JSON)
                deadline = time.monotonic() + 10.0
                while rate.phase != name and time.monotonic() < deadline:
                    time.sleep(0.01)
                assert rate.phase == name

            def send(frames: list[RGBDFrame]) -> None:
                for f in frames:
                    service.publish("camera_color", m.rgbd_to_cdr(f)[0])
                    time.sleep(PERIOD_NS / 1e9)

            state("scan")
            send(photo_frames(45, 10_000_000_000))           # 1.5 s of camera at 30 fps
            assert got.wait(10.0)
            time.sleep(0.5)
            assert rate.taken <= 6 and rate.skipped >= 39    # 45 frames, 3 Hz
            skipped = rate.skipped
            state("P0")
            send(photo_frames(15, 20_000_000_000))
            time.sleep(0.5)
            assert rate.skipped == skipped                   # pointing: every frame goes to the model


class _Quiet:
    """Speech, SLAM and base that say nothing (none is needed to sit in idle)."""

    def start(self, sink) -> None:
        pass

    def stop(self) -> None:
        pass


def test_the_service_gates_its_own_tracker_by_its_dialog_state(tmp_path):
    from labelbot.drivers.camera_replay import ReplayCamera
    from labelbot.drivers.interfaces import Base, Slam, Speech
    from labelbot.service.runtime.service import LabelingService, ServiceSettings

    class Quiet(_Quiet, Speech, Slam):
        pass

    class NoBase(_Quiet, Base):
        def send_goal(self, goal) -> None:
            pass

        def cancel(self) -> None:
            pass

    camera = ReplayCamera(DATA.parent / "rgbd_slambook2", rate_hz=30.0, loop=True, restamp=True)
    rate = HandsRate(FULL, low_rate_hz=3.0)
    tracker = MediaPipeHandTracker(mode="video")
    service = LabelingService(ServiceSettings(dataset_root=str(tmp_path / "data")), camera=camera, speech=Quiet(),
                              slam=Quiet(), base=NoBase(), tracker=tracker, hands_rate=rate)
    service.start()
    try:
        deadline = time.monotonic() + 60.0
        while rate.taken + rate.skipped < 30 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert rate.phase == "idle"                      # set by the service when it published idle
    finally:
        service.stop()
    worker = service._hands_worker
    assert worker is not None and worker.submitted >= 30
    # frames 33 ms apart, the model on one per 333 ms in idle: most were never queued
    assert worker.skipped == rate.skipped >= worker.submitted // 2
    assert worker.processed + worker.dropped == rate.taken
