"""The hand model's rate per dialog state: a low rate where the dialog takes no hand command, a watch
rate where it takes one until a frame shows a command's start, then every frame; over the real
MediaPipe model, the worker, and zenoh's dialog_state key."""
from __future__ import annotations

import json
import pathlib
import threading
import time
import uuid

import cv2
import numpy as np
import pytest

from labelbot.dialogs.flow import HAND_COMMANDS, STATE_NAMES
from labelbot.dialogs.machine import Dialog, DialogConfig, shows_command
from labelbot.drivers.hands import HandsWorker, MediaPipeHandTracker
from labelbot.drivers.hands_rate import HandsRate
from labelbot.drivers.zenoh_io import publish_hands
from labelbot.service.adapters.driver_factory import hands_rate
from labelbot.service.config.loader import ConfigError, load_config, parse_config
from labelbot.service.config.sections import DatasetConfig, HandsConfig
from labelbot.wire import messages as m
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, Hand, HandsObservation, RGBDFrame

DATA = pathlib.Path(__file__).parent / "data" / "hand_gestures"
PERIOD_NS = 33_333_333          # a 30 fps camera
POINTING = ("P0", "P1", "P2", "P3", "Aux1", "Aux2")
S = 1_000_000_000


def stamps(n: int, start_ns: int = 10_000_000_000) -> list[int]:
    return [start_ns + i * PERIOD_NS for i in range(n)]


def test_full_rate_states_take_every_frame_and_the_rest_the_low_rate():
    rate = HandsRate(POINTING, low_rate_hz=3.0)
    assert all(rate.take(s) for s in stamps(30))          # no state heard yet: every frame
    rate.set_phase("P0")
    assert all(rate.take(s) for s in stamps(30, 20 * S))
    rate.set_phase("scan")
    taken = [s for s in stamps(90, 30 * S) if rate.take(s)]   # 3 s of frames
    assert len(taken) == 9 and np.all(np.diff(taken) >= 0.9 * S / 3)
    rate.set_phase("P1")                                   # back to a full-rate state: every frame at once
    assert all(rate.take(s) for s in stamps(5, 40 * S))
    assert rate.taken == 30 + 30 + 9 + 5 and rate.skipped == 90 - 9


@pytest.mark.parametrize("hz, every", [(15.0, 2), (10.0, 3), (7.5, 4), (3.0, 10)])
def test_rates_are_kept_on_a_schedule_over_a_30_fps_camera(hz, every):
    rate = HandsRate((), low_rate_hz=hz)
    rate.set_phase("scan")
    jitter = np.random.default_rng(3).integers(-2_000_000, 2_000_000, 300)     # +-2 ms of stamp jitter
    taken = [k for k, s in enumerate(stamps(300)) if rate.take(int(s + jitter[k]))]
    assert np.all(np.diff(taken) == every)                 # not every (every + 1)-th frame


def test_a_stamp_going_back_is_taken_and_the_rate_restarts_from_it():
    rate = HandsRate((), low_rate_hz=2.0)
    rate.set_phase("idle")
    assert rate.take(50 * S) and not rate.take(50_100_000_000)
    assert rate.take(1 * S)                                # a replay restarting
    assert not rate.take(1_100_000_000) and rate.take(1_500_000_000)


def hands_obs(stamp_ns: int, n_hands: int) -> HandsObservation:
    hand = Hand(handedness="right", score=0.9, landmarks_px=np.zeros((21, 2)), landmarks_z=np.zeros(21))
    return HandsObservation(stamp_ns=stamp_ns, hands=(hand,) * n_hands, image_width=64, image_height=48)


def test_a_watched_state_wakes_to_every_frame_while_its_command_shows():
    shown = {"yes": False}
    calls = []

    def wakes(state, obs):
        calls.append(state)
        return shown["yes"]
    rate = HandsRate((), low_rate_hz=3.0, watch_rates={"P0": 10.0, "idle": 3.0}, wake_s=1.0, wakes=wakes)
    rate.set_phase("P0")
    s = stamps(120)
    taken = [k for k in range(30) if rate.take(s[k])]
    assert taken == list(range(0, 30, 3))                  # watching at 10 Hz
    rate.observed(hands_obs(s[27], 2))                     # hands, but no command: stays at 10 Hz
    assert calls == ["P0"] and not rate.take(s[28]) and not rate.take(s[29])
    shown["yes"] = True
    assert rate.take(s[30])
    rate.observed(hands_obs(s[30], 2))                     # the command's start: every frame ...
    assert rate.awake(s[60]) and all(rate.take(t) for t in s[31:61])
    assert not rate.awake(s[61])                           # ... until wake_s after that frame
    assert [k for k in range(61, 70) if rate.take(s[k])] == [63, 66, 69]
    rate.set_phase("scan")                                 # not watched: nothing wakes it
    n = len(calls)
    rate.observed(hands_obs(s[70], 2))
    assert len(calls) == n and rate.period_ns(s[71]) == rate.low_period_ns


def test_an_awake_rate_below_the_camera_takes_every_second_frame():
    rate = HandsRate((), low_rate_hz=3.0, watch_rates={"P0": 10.0}, awake_rate_hz=15.0,
                     wakes=lambda state, obs: True)
    rate.set_phase("P0")
    s = stamps(60)
    assert rate.take(s[0])
    rate.observed(hands_obs(s[0], 2))
    assert [k for k in range(1, 20) if rate.take(s[k])] == list(range(2, 20, 2))


def test_bad_rates_are_refused():
    with pytest.raises(ValueError, match="low_rate_hz"):
        HandsRate((), low_rate_hz=0.0)
    with pytest.raises(ValueError, match="wake_s"):
        HandsRate((), low_rate_hz=1.0, wake_s=-1.0)
    with pytest.raises(ValueError, match="watch rate of 'P0'"):
        HandsRate((), low_rate_hz=1.0, watch_rates={"P0": 0.0})
    with pytest.raises(ValueError, match="awake_rate_hz"):
        HandsRate((), low_rate_hz=1.0, awake_rate_hz=-1.0)


def photo_hand(name: str) -> np.ndarray:
    """The landmarks the real MediaPipe model gave for a photo (tests/data/hand_gestures)."""
    record = json.loads((DATA / "landmarks.json").read_text())[name]
    return np.asarray(record["hands"][0]["landmarks_px"], float)


def test_a_command_shows_when_its_right_hand_gesture_comes_with_the_left_fist():
    fist, point, thumb, palm = (photo_hand(f) for f in ("fist_01.jpg", "point_index_01.jpg",
                                                        "thumb_up_01.jpg", "open_palm_01.jpg"))
    assert shows_command("idle", thumb, fist)             # idle's one command: the scan of known objects
    assert not shows_command("idle", point, fist)         # pointing is no command in idle
    assert not shows_command("idle", thumb, palm)         # not confirmed by the left fist
    assert not shows_command("idle", thumb, None)
    assert shows_command("P2", point, fist) and shows_command("P2", palm, fist)    # point, cancel
    assert not shows_command("P2", thumb, fist)
    assert shows_command("clash", fist, fist) and shows_command("clash", palm, fist)   # replace, keep
    assert not shows_command("scan", thumb, fist) and not shows_command(None, point, fist)


def test_the_default_rates_watch_exactly_the_states_that_take_hand_commands():
    dialog = Dialog(DialogConfig.from_dict({}))
    commanding = {s for s in STATE_NAMES if dialog.pointing.commands_allowed(s)}
    assert commanding == set(HAND_COMMANDS)
    h = HandsConfig()
    assert set(h.full_rate_states) | set(h.watch_rate_hz) == commanding
    cfg = parse_config({})
    rate = hands_rate(cfg)
    assert rate is not None and rate.full_states | rate.wake_states == commanding
    assert hands_rate(parse_config({"hands": {"gate": False}})) is None
    # a table given sets only its states
    rate = hands_rate(parse_config({"hands": {"watch_rate_hz": {"P0": 30.0}}}))
    assert rate is not None and rate.wake_states == commanding
    assert rate.watch_periods_ns["P0"] == PERIOD_NS and rate.watch_periods_ns["idle"] == S // 3


def test_wake_on_hand_wakes_on_any_hand_and_command_only_on_a_command():
    fist, point = photo_hand("fist_01.jpg"), photo_hand("point_index_01.jpg")
    hands = (Hand(handedness="right", score=0.9, landmarks_px=point, landmarks_z=np.zeros(21)),
             Hand(handedness="left", score=0.9, landmarks_px=fist, landmarks_z=np.zeros(21)))
    obs = HandsObservation(stamp_ns=S, hands=hands, image_width=800, image_height=600)
    by_command = hands_rate(parse_config({}))
    by_hand = hands_rate(parse_config({"hands": {"wake_on": "hand"}}))
    assert by_command is not None and by_hand is not None
    for rate in (by_command, by_hand):
        rate.set_phase("idle")
        rate.observed(obs)
    assert by_hand.awake(S) and not by_command.awake(S)   # pointing + fist is no command in idle
    by_command.set_phase("P0")
    by_command.observed(obs)
    assert by_command.awake(S)


@pytest.mark.parametrize("text, message", [
    ('[hands]\nfull_rate_states = ["P7"]', "[hands] full_rate_states: 'P7' is not a dialog state"),
    ('[hands.watch_rate_hz]\nsleep = 3.0', "[hands] watch_rate_hz: 'sleep' is not a dialog state"),
    ('[hands.watch_rate_hz]\nP0 = 0', "[hands] watch_rate_hz: P0 must be a rate > 0 and <= 120 Hz"),
    ('[hands.watch_rate_hz]\nP0 = "fast"', "[hands] watch_rate_hz: P0 must be a rate > 0 and <= 120 Hz"),
    ('[hands.watch_rate_hz]\nidle = 1.0', "[hands] watch_rate_hz.idle: 1 Hz is too low"),
    ('[hands]\nwake_on = "always"', "[hands] wake_on: 'always' is not one of command, hand"),
    ('[hands]\nlow_rate_hz = 0', "[hands] low_rate_hz: must be > 0"),
    ('[hands]\nlow_rate_hz = 1.0', "[hands] low_rate_hz: 1 Hz is too low"),
    ('[hands]\nwake_s = -1', "[hands] wake_s: must be 0..60, got -1"),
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
    rate = HandsRate(POINTING, low_rate_hz=3.0)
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


def test_frames_the_rate_skips_are_never_decoded():
    """An MJPEG camera's frames (EncodedColorFrame): the worker decodes only the ones the model sees."""
    from labelbot.wire.messages import jpeg_to_rgb
    rate = HandsRate(POINTING, low_rate_hz=3.0)
    rate.set_phase("scan")
    results: list[HandsObservation] = []
    ok, jpeg = cv2.imencode(".jpg", cv2.imread(str(DATA / "fist_02.jpg")), [cv2.IMWRITE_JPEG_QUALITY, 90])
    assert ok
    frames = [EncodedColorFrame(stamp_ns=f.stamp_ns, encoded=jpeg.tobytes(), decode=jpeg_to_rgb,
                                depth_mm=np.zeros(f.color_rgb.shape[:2], np.uint16), intrinsics=f.intrinsics,
                                seq=f.seq) for f in photo_frames(60)]
    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, results.append, rate=rate)
        for frame in frames:
            worker.submit(frame)
            time.sleep(0.002)
        worker.stop(30)
    assert worker.skipped == 54 and worker.processed + worker.dropped == 6
    decoded = [f.seq for f in frames if f.decoded]
    assert len(decoded) == worker.processed and all(o.hands for o in results)   # the model saw the decoded ones


def test_the_hands_driver_follows_the_dialog_state_on_the_bus():
    cfg = parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})
    rate = HandsRate(POINTING, low_rate_hz=3.0)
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
    from labelbot.service.core.labeling_service import LabelingService, ServiceSettings

    class Quiet(_Quiet, Speech, Slam):
        pass

    class NoBase(_Quiet, Base):
        def send_goal(self, goal) -> None:
            pass

        def cancel(self) -> None:
            pass

    camera = ReplayCamera(DATA.parent / "rgbd_slambook2", rate_hz=30.0, loop=True, restamp=True)
    rate = HandsRate(POINTING, low_rate_hz=3.0)
    tracker = MediaPipeHandTracker(mode="video")
    service = LabelingService(ServiceSettings(dataset=DatasetConfig(root=str(tmp_path / "data"))), camera=camera, speech=Quiet(),
                              slam=Quiet(), base=NoBase(), tracker=tracker, hands_rate=rate)
    service.start()
    try:
        deadline = time.monotonic() + 60.0
        while rate.taken + rate.skipped < 30 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert rate.phase == "idle"                      # set by the service when it published idle
    finally:
        service.stop()
    worker = service.inputs.hands_worker
    assert worker is not None and worker.submitted >= 30
    # frames 33 ms apart, the model on one per 333 ms in idle: most were never queued
    assert worker.skipped == rate.skipped >= worker.submitted // 2
    assert worker.processed + worker.dropped == rate.taken


def test_the_real_model_wakes_when_the_person_shows_a_command_and_not_before():
    """name takes one hand command (cancel: right open palm with the left fist): two open palms are
    watched at 3 Hz; the moment the left hand closes, the model wakes to the awake rate (here every
    frame)."""
    def frames(photo: str, start_ns: int, n: int) -> list[RGBDFrame]:
        rgb = cv2.cvtColor(cv2.imread(str(DATA / photo)), cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        intr = CameraIntrinsics.from_pinhole(w, h, 600.0, 600.0, w / 2, h / 2)
        return [RGBDFrame(stamp_ns=s, color_rgb=rgb, depth_mm=np.zeros((h, w), np.uint16), intrinsics=intr, seq=i)
                for i, s in enumerate(stamps(n, start_ns))]
    rate = hands_rate(parse_config({"hands": {"awake_rate_hz": 0.0}}))
    assert rate is not None
    rate.set_phase("name")
    taken: list[int] = []
    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, lambda obs: None, rate=rate)
        open_palms = frames("two_hands_open_palms.jpg", 10 * S, 45)
        cancel = frames("two_hands_palm_and_fist.jpg", 10 * S + 45 * PERIOD_NS, 45)
        for frame in open_palms + cancel:
            before = rate.taken
            worker.submit(frame)
            if rate.taken > before:
                taken.append(frame.stamp_ns)
            time.sleep(PERIOD_NS / 1e9)
        worker.stop(30)
    switch = cancel[0].stamp_ns
    assert 4 <= sum(t < switch for t in taken) <= 6          # 1.5 s watched at 3 Hz
    after = [t for t in taken if t >= switch]
    assert after[0] - switch <= S // 3 + PERIOD_NS           # the next watched frame sees the new hands
    assert len(after) >= 25                                  # woken (not: 5 at 3 Hz), every frame after it
    assert np.all(np.diff(after[-20:]) <= PERIOD_NS + 1)    # (the wake comes with the model's answer)


def test_a_frame_that_does_not_decode_is_one_line_and_the_worker_goes_on(caplog):
    from labelbot.wire.messages import jpeg_to_rgb
    ok, jpeg = cv2.imencode(".jpg", cv2.imread(str(DATA / "fist_02.jpg")), [cv2.IMWRITE_JPEG_QUALITY, 90])
    good = photo_frames(2)
    torn = EncodedColorFrame(stamp_ns=good[0].stamp_ns, encoded=jpeg.tobytes()[:100], decode=jpeg_to_rgb,
                             depth_mm=np.zeros(good[0].color_rgb.shape[:2], np.uint16), intrinsics=good[0].intrinsics)
    results: list[HandsObservation] = []
    with MediaPipeHandTracker(mode="video") as tracker:
        worker = HandsWorker(tracker, results.append)
        worker.submit(torn)
        time.sleep(0.5)
        worker.submit(good[1])
        deadline = time.monotonic() + 30
        while worker.processed < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        worker.stop(30)
    assert worker.errors == 1 and [o.stamp_ns for o in results] == [good[1].stamp_ns]
    lines = [r for r in caplog.records if "skipped a frame" in r.getMessage()]
    assert len(lines) == 1 and lines[0].exc_info is None and "frame seq=0: its 100 bytes" in lines[0].getMessage()
