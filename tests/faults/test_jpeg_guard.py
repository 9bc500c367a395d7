"""JPEG memory bombs (issue 27, item 1): the frame size must be the one libjpeg decodes, read from
the header without decoding; a frame declaring more than the limit is refused before the decoder
allocates it, on every path that decodes an image from outside.

Before: ``jpeg_size`` read the fill bytes ``FF FF C0 …`` as a marker and skipped ahead, so a decoy
16x16 frame header in a comment was what it reported while libjpeg decoded the real 6000x6000 one
(``labelbot driver hands`` 260 -> 829 MB after 12 such frames). The decoder's view comes from
OpenCV in a separate process limited to 2 MP (jpeg_cases.py), so a misread header costs an error
there, never gigabytes here."""
from __future__ import annotations

import json
import os
import pathlib
import random
import re
import subprocess
import sys

import jpeg_cases as jc
import numpy as np
import pytest

from labelbot.wire import messages as msg

HERE = pathlib.Path(__file__).parent
ROOT = HERE.parents[1]


def decoder_views(datas: list[bytes]) -> list:
    env = dict(os.environ, OPENCV_IO_MAX_IMAGE_PIXELS=str(jc.DECODER_LIMIT))
    r = subprocess.run([sys.executable, str(HERE / "jpeg_cases.py")], input=json.dumps([d.hex() for d in datas]),
                       capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout)


def guard_size(data: bytes) -> tuple[int, int] | None:
    try:
        size = msg.jpeg_size(data)
    except ValueError:
        return None
    return None if size == (0, 0) else tuple(size)


def _agrees(ours: tuple[int, int] | None, decoder) -> bool:
    """The guard may refuse more than the decoder; it must never report a size the decoder does not use."""
    if decoder is None:
        return True                       # libjpeg does not decode it: nothing is allocated
    if decoder == "big":                  # the decoder's header declares > 2 MP: the guard must know
        return ours is None or ours[0] * ours[1] > jc.DECODER_LIMIT
    return ours == tuple(decoder)


def test_the_guard_reads_each_hostile_header_as_libjpeg_does():
    cases = jc.named_cases()
    views = decoder_views(list(cases.values()))
    wrong = {name: (guard_size(data), view) for (name, data), view in zip(cases.items(), views)
             if not _agrees(guard_size(data), view)}
    assert not wrong, wrong
    # the shapes a camera sends are read, not just refused
    for name in ("baseline", "progressive (SOF2)", "fill bytes + a decoy frame header in a comment",
                 "arithmetic (SOF9)", "progressive arithmetic (SOF10)"):
        assert guard_size(cases[name]) == (64, 48), name


def test_random_hostile_headers_agree_with_the_decoder():
    rng = random.Random(27)
    datas = [jc.mutated(rng) for _ in range(600)]
    views = decoder_views(datas)
    wrong = [(d[:80].hex(), guard_size(d), v) for d, v in zip(datas, views) if not _agrees(guard_size(d), v)]
    decoded = sum(isinstance(v, list) for v in views)
    print(f"{len(datas)} mutated headers: {decoded} decoded, {len(wrong)} read differently")
    assert decoded > 100 and not wrong, wrong[:5]


@pytest.mark.parametrize("name", ["a 6000x6000 bomb behind fill bytes and a decoy", "a 30000x30000 bomb",
                                  "the issue's bomb: a fill byte, a decoy 48 kB on in a comment"])
def test_a_bomb_is_refused_before_it_is_decoded(name):
    data = jc.named_cases()[name]
    assert len(data) < 60_000
    with pytest.raises(ValueError, match="declares|not"):
        msg.jpeg_to_rgb(data)
    payload = msg.jpeg_bytes_to_cdr(1, data)
    with pytest.raises(ValueError):
        msg.compressed_from_cdr(payload)         # the preview / recorder / replay path


def test_a_png_bomb_on_the_bus_is_refused():
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    png = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(b"\0" * 64)) + chunk(b"IEND", b""))
    from labelbot.wire.messages import COMPRESSED_IMAGE, _header, _serialize, _t
    payload = _serialize(_t(COMPRESSED_IMAGE)(header=_header(1, "cam"), format="rgb8; png compressed bgr8",
                                              data=np.frombuffer(png, np.uint8).copy()), COMPRESSED_IMAGE)
    with pytest.raises(ValueError, match="declares"):
        msg.compressed_from_cdr(payload)


def test_every_image_from_outside_is_decoded_through_the_guard():
    """cv2.imdecode / cv2.imread appear only in the guard (labelbot.wire.images)."""
    offenders = []
    for folder in ("wire", "drivers", "service", "dialogs"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.relative_to(ROOT).as_posix() == "wire/images.py":
                continue
            for number, line in enumerate(path.read_text().splitlines(), 1):
                if re.search(r"\bcv2\.(imdecode|imread|imreadmulti)\b", line):
                    offenders.append(f"{path.relative_to(ROOT)}:{number}")
    assert not offenders, offenders


def _peak_rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmHWM:"))


def test_bombs_over_zenoh_never_reach_the_hands_driver_s_tracker():
    """The issue's probe: 12 bombs on camera/color/image_raw/compressed to the hands driver, then a
    real frame. The tracker sees only the real one and the process's peak memory stays flat."""
    import threading
    import time
    import uuid

    from labelbot.drivers.interfaces import HandTracker
    from labelbot.drivers.zenoh_io import publish_hands
    from labelbot.service.config.loader import parse_config
    from labelbot.wire.bus import Bus, free_port
    from labelbot.wire.types import HandsObservation

    class Shapes(HandTracker):
        def __init__(self) -> None:
            self.shapes: list[tuple[int, ...]] = []
            self.seen = threading.Event()

        def detect(self, color_rgb, stamp_ns: int, frame_seq: int = 0) -> HandsObservation:
            self.shapes.append(tuple(color_rgb.shape))
            self.seen.set()
            return HandsObservation(stamp_ns=stamp_ns, hands=[])

    cases = jc.named_cases()
    bomb = cases["the issue's bomb: a fill byte, a decoy 48 kB on in a comment"]
    cfg = parse_config({"robot": {"name": f"j{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})
    tracker = Shapes()
    with Bus(cfg) as server, Bus(cfg, listen=[], connect=server.endpoints) as client:
        with publish_hands(server, tracker):
            assert client.wait_alive("hands", 10.0) and client.wait_matched("camera_color_jpeg", 10.0)
            for k in range(12):        # the same bytes but no JPEG: zenoh's own buffers grow here, once
                client.publish("camera_color_jpeg", msg.jpeg_bytes_to_cdr(k + 1, bomb[:3] + bytes(len(bomb) - 3)))
                time.sleep(0.05)
            time.sleep(0.3)
            peak0 = _peak_rss_mb()
            for k in range(12):
                client.publish("camera_color_jpeg", msg.jpeg_bytes_to_cdr(k + 20, bomb))
                time.sleep(0.05)
            client.publish("camera_color_jpeg", msg.jpeg_bytes_to_cdr(99, cases["baseline"]))
            assert tracker.seen.wait(10.0)
            time.sleep(0.3)
            peak1 = _peak_rss_mb()
    print(f"peak RSS {peak0:.0f} -> {peak1:.0f} MB; tracker saw {tracker.shapes}")
    assert tracker.shapes == [(48, 64, 3)]
    assert peak1 - peak0 < 40, (peak0, peak1)      # one decoded bomb alone is 108 MB
