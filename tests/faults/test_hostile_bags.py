"""`labelbot replay` on hostile and damaged recordings (issue 27, item 7, the replay half).

Before: a bag without the config or the odometry-attachment topic, or with a hands message that is
not CDR, gave a SerdeError traceback (rosbags reads every topic when asked for none); one frame that
did not decode aborted the whole replay; a message the service's driver drops stalled it for
``--stall-s``; 86 kB of bag held 1.45 GB at once (chunks overlapping in time are all decompressed
together) and a 1080p bag 992 MB (90 frames in the service's frame buffer). Now each message is
decoded before it is published and skipped (counted, named) when it does not decode, the recorded
config's absence means the defaults and its damage one line (exit 2), the bag's chunk index is
checked before anything is decompressed, and the frame buffer is bounded in bytes."""
from __future__ import annotations

import pathlib
import struct
import subprocess
import sys
import zlib

import bag_util as bu
import numpy as np
import pytest
import scene_util as su

from labelbot.wire import messages as msg
from labelbot.wire.ros_msgs import string_to_cdr

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
T0 = 1_765_000_000 * bu.NS


def _replay(bag: pathlib.Path, out: pathlib.Path, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(["/usr/bin/time", "-f", "peak %M", str(LABELBOT), "replay", str(bag), "--out", str(out),
                           "--stall-s", "20"], capture_output=True, text=True, timeout=timeout)


def _peak_mb(r: subprocess.CompletedProcess) -> float:
    return int(next(line for line in r.stderr.splitlines() if line.startswith("peak ")).split()[1]) / 1024


def _errors(r: subprocess.CompletedProcess) -> list[str]:
    return [line for line in r.stderr.splitlines() if not line.startswith(("peak ", "Command exited"))
            and " WARNING " not in line]


def _png_bomb() -> bytes:
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))
    from labelbot.wire.messages import COMPRESSED_IMAGE, _header, _serialize, _t
    return _serialize(_t(COMPRESSED_IMAGE)(header=_header(T0, "cam"), format="rgb8; png compressed bgr8",
                                           data=np.frombuffer(png, np.uint8).copy()), COMPRESSED_IMAGE)


HOSTILE = {
    "no config and no attachment topic": (dict(config=False, attachments=False), lambda m: m),
    "a hands message that is not CDR": ({}, lambda m: m + [("hands", T0 + 7, b'{"schema": "labelbot/hands/v1"}')]),
    "a speech message of the wrong shape": ({}, lambda m: m + [("speech", T0 + 8, string_to_cdr('{"x": 1}'))]),
    "a SLAM pose that is garbage": ({}, lambda m: m + [("slam_pose", T0 + 9, b"\x00\x01\x00\x00garbage")]),
    "a frame whose color does not decode": ({}, lambda m: [x if not (x[0] == "camera_color" and x[1] == T0 + 2 * bu.NS // 10 + 2)
                                                             else (x[0], x[1], msg.jpeg_bytes_to_cdr(T0, b"\xff\xd8" + b"\0" * 50))
                                                             for x in m]),
    "a PNG bomb as a frame's color": ({}, lambda m: [x if not (x[0] == "camera_color" and x[1] == T0 + 5 * bu.NS // 10 + 2)
                                                       else (x[0], x[1], _png_bomb()) for x in m]),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_a_hostile_bag_replays_what_decodes_and_names_what_it_skipped(tmp_path, case):
    options, change = HOSTILE[case]
    bag = bu.write_bag(tmp_path / "bag", change(bu.session_messages(T0, 20)), **options)
    r = _replay(bag, tmp_path / "out")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "replayed" in r.stdout and "the dialog ended in state touch" in r.stdout, r.stdout   # the label was heard
    skipped = [line for line in _errors(r) if "skipped messages that do not decode" in line]
    if case == "no config and no attachment topic":
        assert not skipped
    else:
        assert len(skipped) == 1, r.stderr[-2000:]


def test_an_unreadable_recorded_config_is_one_line(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from labelbot.service.adapters.recorder import CONFIG_TOPIC, topics
    from labelbot.wire.ros_msgs import STRING
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    store = msg.typestore()
    conns = {role: writer.add_connection(topic, t, typestore=store) for role, (topic, t) in topics().items()}
    conns["config"] = writer.add_connection(CONFIG_TOPIC, STRING, typestore=store)
    writer.write(conns["config"], T0, b"\x00\x01\x00\x00\xff\xff\xff\x7fno")
    for role, t, payload in bu.session_messages(T0 + 1, 3):
        writer.write(conns[role], t, payload)
    writer.close()
    r = _replay(tmp_path / "bag", tmp_path / "out")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    [line] = _errors(r)
    assert "the recorded config is unreadable" in line and "--config" in line


def _frames_1080p(overlap: bool) -> list[tuple[str, int, bytes]]:
    intr = su.intrinsics(1920, 1080, 1300.0)
    out = []
    for k in range(90):
        t = T0 + (0 if overlap else k * bu.NS // 30)
        out += [("camera_info", t, msg.camera_info_to_cdr(t, intr)),
                ("camera_depth", t + (0 if overlap else 1), msg.depth_to_cdr(t, np.zeros((1080, 1920), np.uint16))),
                ("camera_color", t + (0 if overlap else 2),
                 msg.compressed_to_cdr(t, np.zeros((1080, 1920, 3), np.uint8), "png"))]
    return out


def test_chunks_overlapping_in_time_are_refused_before_they_are_decompressed(tmp_path):
    bag = bu.write_bag(tmp_path / "bag", _frames_1080p(overlap=True))
    size_kb = sum(p.stat().st_size for p in bag.rglob("*")) / 1024
    r = _replay(bag, tmp_path / "out")
    print(f"a {size_kb:.0f} kB bag of overlapping chunks: exit {r.returncode}, peak {_peak_mb(r):.0f} MB (was 1.45 GB)")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    [line] = _errors(r)
    assert "overlap in time" in line and "MB would be decompressed at once" in line
    assert _peak_mb(r) < 200


def test_a_bag_of_large_frames_replays_in_bounded_memory(tmp_path):
    small = _replay(bu.write_bag(tmp_path / "small", bu.session_messages(T0, 20)), tmp_path / "out1")
    large = _replay(bu.write_bag(tmp_path / "large", _frames_1080p(overlap=False)), tmp_path / "out2")
    assert small.returncode == 0 and large.returncode == 0, large.stderr[-2000:]
    growth = _peak_mb(large) - _peak_mb(small)
    print(f"90 frames of 1080p: peak {_peak_mb(large):.0f} MB, {growth:.0f} MB over a small bag's (was +711)")
    assert growth < 500, growth
