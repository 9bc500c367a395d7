"""Record and replay: the demo records its session as a rosbag2 (MCAP), `labelbot replay` runs the
real service on the bag in its own process and writes a new dataset whose labels are the recorded
session's; the recorder's bounding, its queue and the config checks on their own."""
from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import subprocess
import sys
import time

import numpy as np
import pytest

from labelbot.service.adapters.recorder import Recorder, _Gate, cdr_stamp_ns, recorded_config, topics
from labelbot.service.config.loader import ConfigError, parse_config
from labelbot.service.dataset.session import load_session
from labelbot.wire import messages as msg
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.types import OdometrySample

BIN = pathlib.Path(sys.executable).with_name("labelbot")
HALF = {"camera": {"resolution_scale": 0.5}}
DEPTH_TOPIC = "/camera/depth/image_raw/compressedDepth"        # ROS's compressedDepth: PNG (the default)


def _frame_stamps(bag: pathlib.Path) -> tuple[list[int], list[tuple[int, str]]]:
    """The depth stamps and the (bag time, dialog state) changes, read with the mcap package (an
    independent reader: what Foxglove and ros2 bag's MCAP plugin read)."""
    from mcap.reader import make_reader

    depth, states = [], []
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        for _schema, channel, message in reader.iter_messages(topics=[DEPTH_TOPIC, "/dialog/state"]):
            if channel.topic == "/dialog/state":
                from labelbot.wire.ros_msgs import string_from_cdr
                state = json.loads(string_from_cdr(message.data))["state"]
                if not states or states[-1][1] != state:
                    states.append((message.log_time, state))
            else:
                stamp = cdr_stamp_ns(message.data)
                assert stamp is not None
                depth.append(stamp)
    return depth, states


@pytest.mark.slow
def test_a_recorded_demo_session_replays_to_the_same_labels(tmp_path):
    from labelbot.service.demo.run import run_demo

    bag = tmp_path / "demo" / "recording"
    result = run_demo("tiny", plan="list", seed=0, out_dir=tmp_path / "demo", overrides=HALF,
                      progress=None, teach="corners", max_sim_s=150, config={"record": {"enabled": True, "path": str(bag)}})
    rec = result.recording
    assert rec is not None and rec["written"] > 1000 and rec["dropped"] == 0 and rec["bad"] == 0
    assert rec["thinned"] > 0                       # idle and the drives between stops: the low rate
    assert {p.name for p in bag.iterdir()} == {"metadata.yaml", "recording.mcap"}
    assert set(topics().values()) <= {(t, m) for t, m in _topics_of(bag)}

    # full rate while pointing: no frame left out between the first P0 and validate
    depth, states = _frame_stamps(bag)
    t_p0 = next(t for t, s in states if s == "P0")
    t_valid = next(t for t, s in states if s == "validate")
    pointing = [s for s in depth if t_p0 + 100_000_000 <= s <= t_valid]
    gaps = np.diff(pointing)
    assert len(pointing) > 100 and gaps.max() <= 1.5 * np.median(gaps)   # not one frame left out
    # elsewhere low_rate_hz = 2: no gap longer than 0.5 s, or the camera's own (2 fps while driving,
    # which at the scene's 15 fps is every 8th frame: 0.533 s)
    assert np.diff(depth).max() <= 1_000_000_000 // 2 + 1_000_000_000 // 15 + 1_000_000

    out = tmp_path / "replay"
    run = subprocess.run([str(BIN), "replay", str(bag), "--out", str(out), "--compare", str(result.session_dir)],
                         capture_output=True, text=True, timeout=800)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "labels match" in run.stdout
    replayed = [p for p in out.iterdir() if (p / "dataset.json").is_file()]
    assert len(replayed) == 1
    # the labels of the scan (a relabel from the sim's corrected trajectory and the final refit come after it)
    from labelbot.service.dataset.revisions import original_session
    a, b = original_session(load_session(result.session_dir)), original_session(load_session(replayed[0]))
    assert [v.stamp_ns for v in a.views] == [v.stamp_ns for v in b.views] and len(a.views) == result.views
    for va, vb in zip(a.views, b.views):
        la, lb = va.labels(), vb.labels()
        for oa, ob in zip(la["objects"], lb["objects"]):
            assert oa["id"] == ob["id"]
            # docs/record.md: within 0.2 mm where frames left out of the bag mattered, else equal
            np.testing.assert_allclose(oa["corners_world_m"], ob["corners_world_m"], atol=1e-3, rtol=0)
            np.testing.assert_allclose(oa["box_2d_px"], ob["box_2d_px"], atol=1.0, rtol=0)
        assert np.array_equal(np.asarray(la["T_world_camera"]), np.asarray(lb["T_world_camera"]))


def _topics_of(bag: pathlib.Path) -> list[tuple[str, str]]:
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        return [(c.topic, c.msgtype) for c in reader.connections]


def _odom(stamp_ns: int, speed: float) -> bytes:
    return msg.odometry_to_cdr(OdometrySample(stamp_ns, speed, 0.0))[0]


def test_the_gate_keeps_every_frame_while_pointing_and_at_halts_and_thins_the_rest():
    gate = _Gate(parse_config({}))
    ms = 1_000_000

    def kept(t0_ms: int, n: int) -> int:
        return sum(gate.keep((t0_ms + 33 * k) * ms) for k in range(n))
    gate.state = "idle"
    decided = [gate.keep(33 * k * ms) for k in range(61)]      # 2 s at 30 fps
    # 2 Hz: kept when the next frame would be more than 0.5 s after the last kept one
    assert [k for k, d in enumerate(decided) if d] == [0, 15, 30, 45, 60]
    # a recent stamp is decided once, for all three of its parts (info, depth, color)
    assert [gate.keep(33 * k * ms) for k in range(41, 61)] == decided[41:]
    gate.state = "P0"
    assert kept(3000, 30) == 30
    gate.state = "scan"
    gate.odometry(_odom(4000 * ms, 0.3))        # driving: the low rate
    assert kept(4000, 30) <= 3
    gate.odometry(_odom(5000 * ms, 0.0))        # standing still at a stop: every frame
    assert kept(5000, 30) == 30


def test_the_recorder_counts_what_does_not_fit_its_queue(tmp_path, caplog):
    port = free_port()
    cfg = parse_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]}, "record": {"queue_mb": 1}})
    depth = np.full((720, 1280), 1000, np.uint16)      # 1.8 MB: more than the whole queue
    with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                      connect_timeout_s=2.0, block=True) as robot_bus:   # zenoh must not drop them
        recorder = Recorder(cfg, service_bus, path=tmp_path / "bag").start()
        assert robot_bus.wait_matched("camera_depth", 5.0) and robot_bus.wait_matched("hands", 5.0)
        with caplog.at_level(logging.WARNING, logger="labelbot.record"):
            for k in range(3):
                robot_bus.publish("camera_depth", msg.depth_to_cdr((k + 1) * 1_000_000_000, depth))
            deadline = time.monotonic() + 10
            while recorder.dropped < 3 and time.monotonic() < deadline:
                time.sleep(0.02)
        stats = recorder.stop()
    assert stats["dropped"] == 3 and stats["written"] == 1      # the config message only
    assert sum("recorder queue full" in r.getMessage() for r in caplog.records) == 1   # one line, not one per drop
    assert stats["bytes"] > 0


@pytest.mark.parametrize("record, words", [
    ({"low_rate_hz": 0.2}, "[record] low_rate_hz"),
    ({"full_rate_states": ["walking"]}, "[record] full_rate_states: 'walking'"),
    ({"color_format": "gif"}, "[record] color_format"),
    ({"jpeg_quality": 101}, "[record] jpeg_quality"),
    ({"queue_mb": 0}, "[record] queue_mb"),
])
def test_record_config_errors_name_the_key(record, words):
    with pytest.raises(ConfigError) as err:
        parse_config({"record": record})
    assert words in str(err.value)


def test_the_recorded_config_parses_back_to_the_same_config():
    cfg = parse_config({"robot": {"name": "r7"}, "dialog": {"hold_s": 0.8}, "slam": {"stale_after_s": 2.0},
                        "geometry": {"method": "paper"}, "keys": {"slam_pose": "rtabmap/localization_pose"}})
    back = parse_config(json.loads(json.dumps(recorded_config(cfg))))
    assert dataclasses.replace(back, source=None) == dataclasses.replace(cfg, source=None)
    stops = parse_config(recorded_config(cfg, stops=[[1.0, 0.5, 90.0]]))
    assert (stops.scan.plan, stops.scan.stops) == ("list", [[1.0, 0.5, 90.0]])


def test_replay_refuses_a_non_empty_out_folder_and_a_folder_that_is_no_bag(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "something").write_text("x")
    (tmp_path / "nobag").mkdir()
    for args in (["--out", str(tmp_path / "out")], ["--out", str(tmp_path / "new")]):
        run = subprocess.run([str(BIN), "replay", str(tmp_path / "nobag"), *args], capture_output=True, text=True,
                             timeout=120)
        assert run.returncode == 2, run.stderr
        assert len(run.stderr.strip().splitlines()) == 1 and "Traceback" not in run.stderr
        assert run.stderr.startswith("labelbot replay: ")


def test_a_live_run_records_its_in_process_drivers_and_replays_to_the_same_state(tmp_path, data_dir):
    """`labelbot run --record` without hardware: the camera, the hand tracker and the typed speech run
    in the service's process (nothing of theirs crosses the bus), and still end up in the bag."""
    import os
    import signal

    import service_util as su_run

    robot = f"rec{os.getpid()}"
    bag = tmp_path / "bag"
    cfg = su_run.replay_config(tmp_path, data_dir, robot, free_port(), extra=f'[record]\npath = "{bag.as_posix()}"\n')
    proc, env = su_run.start(cfg, tmp_path, "--record")
    try:
        assert proc.stdin is not None and proc.stdout is not None
        lines: list[str] = []
        for line in proc.stdout:                      # the service is up when it says where it listens
            lines.append(line)
            if "listening on" in line:
                break
        time.sleep(2.0)                               # idle: frames at the low rate
        proc.stdin.write("start box space lab end\n")
        proc.stdin.flush()
        for line in proc.stdout:
            lines.append(line)
            if "[touch]" in line:
                break
        time.sleep(3.0)                               # asked for the touch: every frame
        proc.send_signal(signal.SIGTERM)
        rest, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, "".join(lines) + rest
    finally:
        if proc.poll() is None:
            proc.kill()
    counts = {t: 0 for t, _m in _topics_of(bag)}
    from rosbags.rosbag2 import Reader
    with Reader(bag) as reader:
        for conn, _t, _d in reader.messages():
            counts[conn.topic] += 1
    assert counts["/speech/text"] == 1
    assert counts["/camera/color/image_raw/compressed"] == counts[DEPTH_TOPIC] \
        == counts["/camera/color/camera_info"] >= 10
    assert counts["/hands"] >= 1        # the in-process tracker's (it skips frames while busy)
    depth, states = _frame_stamps(bag)
    assert [s for _t, s in states][:2] == ["idle", "touch"]
    t_p0 = next(t for t, s in states if s == "touch")
    idle = [s for s in depth if s < t_p0 - 200_000_000]
    assert len(idle) >= 2 and np.diff(idle).min() >= 300_000_000         # the low rate while idle
    pointing = [s for s in depth if s > t_p0 + 200_000_000]
    # every frame of the (nominally 10 Hz) camera: closer than the low rate allows
    assert len(pointing) >= 5 and np.median(np.diff(pointing)) < 400_000_000

    run = subprocess.run([str(BIN), "replay", str(bag / "bag.mcap"), "--out", str(tmp_path / "replay")],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    # where the live dialog ended (touch, or paused if this loaded machine starved an input for a second)
    assert f"the dialog ended in state {states[-1][1]}" in run.stdout, run.stdout + run.stderr
    # --realtime: each message at its recorded time (never sooner)
    run = subprocess.run([str(BIN), "replay", str(bag), "--out", str(tmp_path / "realtime"), "--realtime"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    import re
    recorded_s, wall_s = map(float, re.search(r"\(([\d.]+) s recorded\) in ([\d.]+) s", run.stdout).groups())
    assert wall_s >= recorded_s - 0.2


def test_run_refuses_a_bag_folder_that_exists_in_one_line(tmp_path, data_dir):
    import service_util as su_run

    (tmp_path / "bag").mkdir()
    cfg = su_run.replay_config(tmp_path, data_dir, f"ex{free_port()}", free_port(),
                               extra=f'[record]\npath = "{(tmp_path / "bag").as_posix()}"\n')
    run = subprocess.run([str(BIN), "run", "--config", str(cfg), "--record", "--log-level", "warning"],
                         capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert run.returncode == 2, run.stderr
    assert "[record] path: cannot write a bag in" in run.stderr and "Traceback" not in run.stderr


def test_an_in_process_cameras_jpeg_is_recorded_as_it_came_and_never_decoded(tmp_path):
    """A Kinect's MJPEG frame (EncodedColorFrame) in the bag: the camera's bytes, not decoded and
    encoded again; read back with the mcap package and decoded as any CompressedImage."""
    import cv2
    from mcap.reader import make_reader

    from labelbot.wire.messages import jpeg_to_rgb
    from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame

    photo = cv2.imread(str(pathlib.Path(__file__).parent / "data" / "hand_gestures" / "fist_02.jpg"))
    ok, jpeg = cv2.imencode(".jpg", photo, [cv2.IMWRITE_JPEG_QUALITY, 85])
    assert ok
    h, w = photo.shape[:2]
    frame = EncodedColorFrame(stamp_ns=5_000_000_000, encoded=jpeg.tobytes(), decode=jpeg_to_rgb,
                              depth_mm=np.full((h, w), 1200, np.uint16),
                              intrinsics=CameraIntrinsics.from_pinhole(w, h, 600.0, 600.0, w / 2, h / 2))
    cfg = parse_config({"zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]}})
    with Bus(cfg) as bus:
        recorder = Recorder(cfg, bus, path=tmp_path / "bag").start()
        recorder.offer("camera", frame)
        stats = recorder.stop()
    assert stats["bad"] == 0 and not frame.decoded
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as f:
        colors = [m.data for _s, _c, m in make_reader(f).iter_messages(topics=[topics()["camera_color"][0]])]
    assert len(colors) == 1
    stamp, frame_id, rgb = msg.compressed_from_cdr(colors[0])
    assert stamp == frame.stamp_ns and frame_id == frame.frame_id
    np.testing.assert_array_equal(rgb, jpeg_to_rgb(jpeg.tobytes()))        # the very bytes: same pixels
    with pytest.raises(msg.MessageError, match="not a JPEG"):
        msg.jpeg_bytes_to_cdr(1, b"\x89PNG....")
