"""A Kinect's MJPEG over zenoh: the camera driver's process sends each frame's JPEG as it came
(camera/color/image_raw/compressed), never decoding it; the service's camera, the hands driver, the
recorder, the screen and the Foxglove view take it and decode only what they use.

The Kinect is the real driver with only the pyk4a module faked (tests/test_camera_k4a.py); zenoh is
real, on loopback, and so are the MediaPipe model, the bag and the photos."""
from __future__ import annotations

import contextlib
import threading
import time
import uuid

import numpy as np
import pytest
from test_camera_k4a import jpeg_capture, make_fake_pyk4a

from labelbot.drivers.camera_k4a import AzureKinectCamera
from labelbot.drivers.zenoh_io import ZenohCamera, publish_driver, publish_hands
from labelbot.service.adapters.foxglove_live import LiveInputs
from labelbot.service.adapters.recorder import Recorder, topics
from labelbot.service.config.loader import parse_config
from labelbot.service.screen.bridge import FrameEncoder
from labelbot.wire import messages as m
from labelbot.wire.bus import Bus, free_port
from labelbot.wire.types import EncodedColorFrame, HandsObservation, RGBDFrame

WAIT_S = 20.0
USECS = [1_000_000 + k * 33_333 for k in range(6)]


class Collector:
    def __init__(self) -> None:
        self.items: list = []
        self.cond = threading.Condition()

    def __call__(self, item) -> None:
        with self.cond:
            self.items.append(item)
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float = WAIT_S) -> list:
        with self.cond:
            self.cond.wait_for(lambda: len(self.items) >= n, timeout=timeout_s)
            return list(self.items)


@contextlib.contextmanager
def _pair():
    cfg = parse_config({"robot": {"name": f"j{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})
    with Bus(cfg) as server, Bus(cfg, listen=[], connect=server.endpoints) as client:
        server.declare_alive("probe")
        assert client.wait_alive("probe", WAIT_S)
        yield cfg, server, client


def _kinect(captures) -> AzureKinectCamera:
    module, _ = make_fake_pyk4a(captures)
    return AzureKinectCamera(loader=lambda: module)


def test_the_cameras_jpeg_crosses_as_it_came_and_the_service_decodes_on_demand(tmp_path):
    captures = [jpeg_capture(u) for u in USECS]
    sent = {bytes(c.color) for c in captures}
    with _pair() as (cfg, server, client):
        raw, got = Collector(), Collector()
        client.subscribe("camera_color", raw)             # nobody should need it: nothing is decoded to send it
        cam = ZenohCamera(client, start_timeout_s=WAIT_S)
        recorder = Recorder(cfg, client, path=tmp_path / "bag").start()
        starter = threading.Thread(target=cam.start, args=(got,))
        starter.start()
        for role in ("camera_info", "camera_depth", "camera_color_jpeg"):    # the subscribers are known
            assert server.wait_matched(role, WAIT_S)
        with publish_driver(server, _kinect(captures)) as pub:
            starter.join(WAIT_S)
            frames = got.wait(1)
            deadline = time.monotonic() + WAIT_S
            while pub.published < len(captures) and time.monotonic() < deadline:
                time.sleep(0.05)
        time.sleep(0.5)
        cam.stop()
        stats = recorder.stop()
    assert pub.published == len(captures) and raw.items == []
    assert frames and all(isinstance(f, EncodedColorFrame) and not f.decoded for f in frames)
    assert all(f.encoded in sent for f in frames)          # the device's bytes, unchanged
    f = frames[-1]
    assert f.color_rgb.shape == (720, 1280, 3) and f.depth_mm.shape == (720, 1280) and f.decoded
    np.testing.assert_array_equal(f.color_rgb, m.jpeg_to_rgb(f.encoded))
    # the recorder wrote the color topic from the compressed key, the camera's bytes as they came
    from mcap.reader import make_reader
    assert stats["bad"] == 0
    with open(next((tmp_path / "bag").glob("*.mcap")), "rb") as fh:
        colors = [msg.data for _s, _c, msg in make_reader(fh).iter_messages(topics=[topics()["camera_color"][0]])]
    assert colors and all(m.jpeg_from_cdr(c)[2] in sent for c in colors)


def test_the_hands_driver_runs_the_real_model_on_the_cameras_jpeg():
    from labelbot.drivers.hands_split import hand_tracker
    captures = [jpeg_capture(u) for u in USECS]
    with _pair() as (_cfg, server, client):
        hands = Collector()
        client.subscribe("hands", hands, lambda r: m.hands_from_json(r.payload))
        tracker = hand_tracker(None, split=True)
        with publish_hands(server, tracker):
            assert client.wait_alive("hands", WAIT_S) and client.wait_matched("camera_color_jpeg", WAIT_S)
            with publish_driver(client, _kinect(captures)):
                got = hands.wait(1)
    assert got and isinstance(got[0], HandsObservation)
    assert any(o.hand("right") is not None for o in got)   # the pointing photo's right hand


def test_the_screen_sends_the_cameras_jpeg_as_it_came_when_it_is_small_enough():
    capture = jpeg_capture(USECS[0])
    data = bytes(capture.color)
    payload = m.jpeg_bytes_to_cdr(7, data)
    for width, passes in ((1280, True), (640, False)):
        out = Collector()
        enc = FrameEncoder(width, 70, 30.0, lambda: True, out)
        try:
            enc.push(payload, jpeg=True)
            frame = out.wait(1)[0]
        finally:
            enc.close()
        assert (frame.stamp_ns, frame.width, frame.height) == (7, 1280, 720)
        assert (frame.jpeg == data) is passes
        if not passes:
            assert m.jpeg_size(frame.jpeg) == (640, 360)


def test_the_foxglove_view_sends_the_cameras_jpeg_as_it_came():
    capture = jpeg_capture(USECS[0])
    data = bytes(capture.color)
    live = LiveInputs()
    live.add_color_jpeg(m.jpeg_from_cdr(m.jpeg_bytes_to_cdr(9, data)))
    color, _ = live.pick_color(0.0)
    assert color.stamp_ns == 9 and color.camera_jpeg() == data
    assert color.image().shape == (720, 1280, 3)
    raw = RGBDFrame(10, np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.uint16), _intr())
    live.add_frame(raw)
    assert live.pick_color(0.0)[0].camera_jpeg() is None      # a raw image is encoded at jpeg_quality


def _intr():
    from labelbot.wire.types import CameraIntrinsics
    return CameraIntrinsics.from_pinhole(4, 4, 3.0, 3.0, 1.5, 1.5)


def test_a_jpeg_whose_header_claims_a_huge_frame_is_refused_before_decoding():
    data = bytearray(bytes(jpeg_capture(USECS[0]).color))
    i = 2
    while not (data[i] == 0xFF and data[i + 1] in (0xC0, 0xC1, 0xC2)):
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    data[i + 5:i + 9] = (60000).to_bytes(2, "big") + (60000).to_bytes(2, "big")    # 60000 x 60000 pixels
    assert m.jpeg_size(bytes(data)) == (60000, 60000)
    with pytest.raises(m.MessageError, match="declares 60000x60000 pixels"):
        m.jpeg_to_rgb(bytes(data))
    frame = EncodedColorFrame(stamp_ns=1, encoded=bytes(data), decode=m.jpeg_to_rgb,
                              depth_mm=np.zeros((720, 1280), np.uint16), intrinsics=_intr())
    with pytest.raises(ValueError, match="^frame seq=0: .* did not decode: .*60000x60000"):
        frame.color_rgb
