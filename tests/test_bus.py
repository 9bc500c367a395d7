"""Real zenoh sessions on loopback: two sessions in this process, one listening, one connecting.

The hardware drivers are fakes at the driver interface; everything from the sink on is real.
"""
from __future__ import annotations

import json
import threading
import uuid

import numpy as np
import pytest

from labelbot.drivers.interfaces import Base, Camera, Driver, Slam, Speech
from labelbot.drivers.mobile_base import HaltDetector
from labelbot.drivers.zenoh_io import ZenohBase, ZenohCamera, ZenohHands, ZenohSlam, ZenohSpeech, publish_driver
from labelbot.service.config.loader import parse_config
from labelbot.wire import messages as m
from labelbot.wire.bus import Bus, QueryTimeout, free_port, zenoh_config
from labelbot.wire.types import (
    BaseGoal,
    BaseState,
    CameraIntrinsics,
    Hand,
    HandsObservation,
    RGBDFrame,
    SlamPose,
    Utterance,
)

WAIT_S = 10.0


class Collector:
    def __init__(self):
        self.items = []
        self.cond = threading.Condition()

    def __call__(self, item):
        with self.cond:
            self.items.append(item)
            self.cond.notify_all()

    def wait(self, n: int) -> list:
        with self.cond:
            self.cond.wait_for(lambda: len(self.items) >= n, timeout=WAIT_S)
            return list(self.items)


def settle(subscriber: Bus, publisher: Bus) -> None:
    """Declarations travel in order: once a token declared after the subscriptions is seen on the
    publisher side, the subscriptions are known there too."""
    name = f"sync{uuid.uuid4().hex[:6]}"
    subscriber.declare_alive(name)
    assert publisher.wait_alive(name, WAIT_S)


def make_cfg():
    return parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port()}})


@pytest.fixture
def pair():
    cfg = make_cfg()
    with Bus(cfg) as server, Bus(cfg, listen=[], connect=server.endpoints) as client:
        server.declare_alive("probe")
        assert client.wait_alive("probe", WAIT_S), "the two sessions did not connect"
        yield server, client


def test_zenoh_config_is_loopback_peer_without_multicast():
    cfg = make_cfg()
    conf = zenoh_config(cfg)
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("listen/endpoints")) == [f"tcp/127.0.0.1:{cfg.zenoh.port}"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False


class FakeCamera(Camera):
    """Stands in for the Kinect: a fixed list of frames."""

    def __init__(self, frames):
        self.frames = frames
        self._intr = frames[0].intrinsics

    @property
    def intrinsics(self):
        return self._intr

    def start(self, sink):
        self._t = threading.Thread(target=lambda: [sink(f) for f in self.frames])
        self._t.start()

    def stop(self):
        self._t.join()


class ListDriver(Driver):
    def __init__(self, items):
        self.items = items

    def start(self, sink):
        for i in self.items:
            sink(i)

    def stop(self):
        pass


class FakeSpeech(ListDriver, Speech):
    pass


class FakeSlam(ListDriver, Slam):
    pass


class FakeHands(ListDriver):
    kind = "hands"


class FakeBase(ListDriver, Base):
    """Stands in for the robot base: records goals and cancels."""

    def __init__(self, items):
        super().__init__(items)
        self.goals = Collector()
        self.cancels = Collector()

    def send_goal(self, goal):
        self.goals(goal)

    def cancel(self):
        self.cancels(True)


def frames(n=3, w=32, h=24):
    rng = np.random.default_rng(1)
    intr = CameraIntrinsics.from_pinhole(w, h, 300.0, 300.0, 15.5, 11.5)
    return [RGBDFrame(1_000_000_000 * (i + 1), rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
                      rng.integers(0, 9000, (h, w), dtype=np.uint16), intr) for i in range(n)]


def test_camera_frames_reassembled(pair):
    server, client = pair
    cam = ZenohCamera(client, start_timeout_s=WAIT_S)
    got = Collector()
    sent = frames()
    ready = threading.Event()

    def start_camera():
        ready.set()
        cam.start(got)

    t = threading.Thread(target=start_camera)
    t.start()
    ready.wait()
    # first infos alone until start() returns, then the frames
    while t.is_alive():
        server.publish("camera_info", m.camera_info_to_cdr(1, sent[0].intrinsics))
        t.join(0.05)
    with publish_driver(server, FakeCamera(sent)) as pub:
        assert client.wait_alive("camera", WAIT_S)
        items = got.wait(1)
    cam.stop()
    assert pub.published == 3
    assert items, "no frame reassembled"
    by_stamp = {f.stamp_ns: f for f in sent}
    for f in items:  # latest-only may skip frames, but what arrives is exact
        src = by_stamp[f.stamp_ns]
        assert np.array_equal(f.color_rgb, src.color_rgb) and np.array_equal(f.depth_mm, src.depth_mm)
        assert np.allclose(f.intrinsics.K, src.intrinsics.K)
    assert cam.intrinsics.width == 32


def test_speech_hands_slam_round_trip_and_garbage_dropped(pair):
    server, client = pair
    speech, hands, slam = Collector(), Collector(), Collector()
    zs, zh, zl = ZenohSpeech(client), ZenohHands(client), ZenohSlam(client)
    zs.start(speech)
    zh.start(hands)
    zl.start(slam)
    settle(client, server)
    # garbage first: logged and dropped, the subscriber keeps working
    server.publish("slam_pose", b"\x00\x01\x00\x00junk")
    server.publish("hands", b"{not json", m.JSON)
    server.publish("speech", b"\xff\xfe", m.JSON)
    u = Utterance(10, "start toolbox space park end", source="pocketsphinx", confidence=0.7)
    T = np.eye(4)
    T[:3, 3] = [1.0, -2.0, 0.5]
    obs = HandsObservation(20, (Hand("right", 0.9, np.full((21, 2), 3.0), np.zeros(21)),), 640, 480, 4)
    pubs = [publish_driver(server, FakeSpeech([u])), publish_driver(server, FakeSlam([SlamPose(30, T)])),
            publish_driver(server, FakeHands([obs]))]
    assert speech.wait(1)[0] == u
    assert np.allclose(slam.wait(1)[0].T_world_camerabase, T)
    h = hands.wait(1)[0]
    assert h.frame_seq == 4 and h.hands[0].handedness == "right"
    assert all(client.wait_alive(kind, WAIT_S) for kind in ("speech", "slam", "hands"))
    assert {"speech", "slam", "hands"} <= client.alive()
    for p in pubs:
        p.stop()
    for z in (zs, zh, zl):
        z.stop()
    assert len(speech.items) == len(slam.items) == len(hands.items) == 1


def test_base_odometry_halt_and_goals(pair):
    server, client = pair
    states = [BaseState(i * 100_000_000, 0.2 if i < 3 else 0.0, 0.0, False, goal_id=5) for i in range(10)]
    fake = FakeBase([])
    pub = publish_driver(server, fake)
    zb = ZenohBase(client, HaltDetector(settle_s=0.3))
    got = Collector()
    zb.start(got)
    settle(client, server)
    assert client.wait_alive("base", WAIT_S)
    fake_states = FakeBase(states)
    pub2 = publish_driver(server, fake_states, alive_kind="base2")
    seen = got.wait(10)
    assert [s.halted for s in seen] == [False] * 6 + [True] * 4
    assert seen[-1].halted_since_ns == 300_000_000 and seen[-1].goal_id == 5
    zb.send_goal(BaseGoal(goal_id=9, x_m=1.0, y_m=2.0, yaw_rad=0.5))
    goal = fake.goals.wait(1)[0]
    assert goal.goal_id == 9 and goal.x_m == pytest.approx(1.0) and goal.yaw_rad == pytest.approx(0.5)
    zb.cancel()
    assert fake.cancels.wait(1) == [True]
    for p in (pub, pub2):
        p.stop()
    zb.stop()


def test_every_json_role_and_preview(pair):
    server, client = pair
    got = {role: Collector() for role in ("dialog_state", "prompt", "countdown", "status", "preview")}
    for role, c in got.items():
        client.subscribe(role, c)
    settle(client, server)
    server.publish("dialog_state", m.encode_json("dialog_state", {"stamp_ns": 1, "state": "idle", "object": None,
                                                                   "points": 0}), m.JSON)
    server.publish("prompt", m.encode_json("prompt", {"stamp_ns": 1, "text": "Point at P0"}), m.JSON)
    server.publish("countdown", m.encode_json("countdown", {"stamp_ns": 1, "what": "hold", "remaining_s": 0.5,
                                                             "total_s": 1.0}), m.JSON)
    server.publish("status", m.encode_json("status", {"state": "idle", "object": None, "points": 0,
                                                       "views_saved": 0, "drivers": {}, "last_error": None}), m.JSON)
    server.publish("preview", m.preview_to_cdr(1, np.zeros((8, 8, 3), np.uint8)))
    for role in ("dialog_state", "prompt", "countdown", "status"):
        rec = got[role].wait(1)[0]
        assert rec.encoding == "application/json" and rec.key == client.keys.key(role)
        assert m.decode_json(rec.payload, role)["schema"] == f"labelbot/{role}/v1"
    assert m.preview_from_cdr(got["preview"].wait(1)[0].payload)[1].shape == (8, 8, 3)


def test_queryable_and_timeout(pair):
    server, client = pair
    server.queryable("control", lambda req: b"echo:" + req)
    server.declare_alive("answering")  # declared after the queryable, so it arrives after it
    assert client.wait_alive("answering", WAIT_S)
    assert client.query("control", b"ping", 5.0) == b"echo:ping"
    with pytest.raises(QueryTimeout, match="no reply on"):
        client.query("status", b"", 0.3)


def test_liveliness_disappears_when_a_session_closes():
    cfg = make_cfg()
    with Bus(cfg) as watcher:
        other = Bus(cfg, listen=[], connect=watcher.endpoints).open()
        other.declare_alive("camera")
        assert watcher.wait_alive("camera", WAIT_S) and "camera" in watcher.alive()
        other.close()
        assert watcher.wait_alive("camera", WAIT_S, present=False)
        assert "camera" not in watcher.alive()
        # a late joiner sees tokens declared before it (history)
        watcher.declare_alive("service")
        with Bus(cfg, listen=[], connect=watcher.endpoints) as late:
            assert late.wait_alive("service", WAIT_S)
