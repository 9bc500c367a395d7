"""A flood and a hypothesis fuzz of every input key over real zenoh: malformed payloads (random
bytes, truncated and bit-flipped valid messages, JSON of the wrong shape) on each role's key the
service subscribes to, and on its control queryable. The service drops them, keeps serving control,
still follows a valid message afterwards, and its RSS stays bounded. RSS and the control answer time
are measured before and after (the figures are printed; only the growth is asserted)."""
from __future__ import annotations

import json
import threading
import time
import uuid

import cv2
import jpeg_cases as jc
import numpy as np
from fault_fakes import INTR
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labelbot.drivers.zenoh_io import ZenohBase, ZenohCamera, ZenohHands, ZenohSlam, ZenohSpeech
from labelbot.service.adapters.node import ServiceNode, settings_from_config
from labelbot.service.adapters.remote import ControlClient
from labelbot.service.config.loader import parse_config
from labelbot.wire import messages as msg
from labelbot.wire.bus import Bus, QueryTimeout, free_port
from labelbot.wire.types import OdometrySample, SlamPose, Utterance

NS = 1_000_000_000
YEAR_NS = 365 * 24 * 3600 * NS


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) / 1024 for line in f if line.startswith("VmRSS:"))


def _valid() -> dict[str, bytes]:
    now = time.time_ns()
    img = np.full((INTR.height, INTR.width, 3), 90, np.uint8)
    return {
        "camera_color": msg.color_to_cdr(now, img),
        "camera_color_jpeg": msg.jpeg_bytes_to_cdr(now, cv2.imencode(".jpg", img)[1].tobytes()),
        "camera_depth": msg.depth_to_cdr(now, np.full((INTR.height, INTR.width), 1000, np.uint16)),
        "camera_info": msg.camera_info_to_cdr(now, INTR),
        "hands": json.dumps({"schema": msg.schema_id("hands"), "stamp_ns": now, "hands": []}).encode(),
        "speech": msg.utterance_to_json(Utterance(stamp_ns=now, text="hello")),
        "slam_pose": msg.slam_pose_to_cdr(SlamPose(stamp_ns=now, T_world_camerabase=np.eye(4))),
        "base_odom": msg.odometry_to_cdr(OdometrySample(stamp_ns=now, linear_mps=0.0, angular_radps=0.0))[0],
    }


ROLES = tuple(_valid())
HOSTILE_JPEGS = [d for d in jc.named_cases().values() if len(d) >= 4]   # fill bytes, decoys, SOF kinds, bombs
json_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
                           lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids,
                                                                                     max_size=4), max_leaves=12)


@st.composite
def payloads(draw):
    role = draw(st.sampled_from(ROLES + ("control",)))
    base = _valid().get(role, json.dumps({"op": "status"}).encode())
    kind = draw(st.sampled_from(("random", "truncated", "flipped", "json", "jpeg_header")))
    if kind == "jpeg_header":      # a hostile JPEG header as a camera's own JPEG (issue 27: memory bombs)
        role = "camera_color_jpeg"
        data = msg.jpeg_bytes_to_cdr(time.time_ns(), draw(st.sampled_from(HOSTILE_JPEGS)))
    elif kind == "random":
        data = draw(st.binary(max_size=2048))
    elif kind == "truncated":
        data = base[:draw(st.integers(0, max(len(base) - 1, 0)))]
    elif kind == "flipped":
        raw = bytearray(base)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(raw) - 1))
            raw[i] = draw(st.integers(0, 255))
        data = bytes(raw)
    else:
        data = json.dumps(draw(json_values), allow_nan=True).encode()
    return role, data


def _setup(tmp_path):
    cfg = parse_config({"robot": {"name": f"f{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()},
                        "dataset": {"root": str(tmp_path / "data")}})
    service_bus = Bus(cfg).open()
    client = Bus(cfg, listen=[], connect=service_bus.endpoints, connect_timeout_s=5.0).open()
    drivers = {"camera": ZenohCamera(service_bus, start_timeout_s=20.0), "hands": ZenohHands(service_bus),
               "speech": ZenohSpeech(service_bus), "slam": ZenohSlam(service_bus), "base": ZenohBase(service_bus)}
    node = ServiceNode(cfg, service_bus, drivers, settings_from_config(cfg))
    starter = threading.Thread(target=node.start)
    starter.start()
    while starter.is_alive():          # the camera subscriber waits for a camera_info
        client.publish("camera_info", _valid()["camera_info"])
        starter.join(0.1)
    return node, service_bus, client


def _answer_s(control: ControlClient) -> float:
    t0 = time.monotonic()
    assert control.request("status", timeout_s=5.0)["state"]
    return time.monotonic() - t0


def test_fuzz_and_flood_every_input_key(tmp_path):
    node, service_bus, client = _setup(tmp_path)
    control = ControlClient(client)
    try:
        for _ in range(3):
            _answer_s(control)
        rss0, answer0 = rss_mb(), _answer_s(control)

        @settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck), database=None)
        @given(payloads())
        def fuzz(case):
            role, data = case
            if role == "control":
                try:
                    client.query("control", data, 5.0)
                except QueryTimeout:
                    raise AssertionError("control did not answer a malformed request") from None
            else:
                client.publish(role, data)
        fuzz()

        valid = _valid()
        for k in range(3000):          # a flood: garbage, and messages stamped a year ahead
            client.publish("camera_color", b"\x00\x01" * (k % 50))
            if k % 3 == 0:
                client.publish("speech", msg.utterance_to_json(Utterance(stamp_ns=time.time_ns() + YEAR_NS,
                                                                         text="start")))
            if k % 100 == 0:
                client.publish("slam_pose", valid["slam_pose"][: k % len(valid["slam_pose"])])
        time.sleep(1.0)
        assert node.service.dialog.state == "idle"      # nothing of it reached the dialog
        assert _until(lambda: node.service.status()["dropped_stamps"].get("speech", 0) > 0)
        # still alive and following: a valid utterance starts the dialog (which pauses at once when
        # an input the fuzz fed with a message that happened to be valid has gone quiet since)
        client.publish("speech", msg.utterance_to_json(Utterance(stamp_ns=time.time_ns(), text="start")))
        assert _until(lambda: node.service.dialog.state in ("name", "paused")), node.service.status()
        rss1, answer1 = rss_mb(), _answer_s(control)
        print(f"RSS {rss0:.0f} -> {rss1:.0f} MB; control answer {answer0 * 1000:.1f} -> {answer1 * 1000:.1f} ms")
        assert rss1 - rss0 < 150, (rss0, rss1)
        assert node.service._worker is not None and node.service._worker.is_alive()
    finally:
        node.stop()
        client.close()
        service_bus.close()


def _until(predicate, timeout_s=20.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False
