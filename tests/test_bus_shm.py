"""Large payloads through zenoh's shared memory: real sessions on loopback, a publisher in its own
process as the camera driver is; the same bytes arrive, through shared memory when both sides
allow it and as plain bytes otherwise (pool full, shared memory off), never lost."""
from __future__ import annotations

import logging
import subprocess
import sys
import textwrap
import threading
import uuid

import numpy as np

from labelbot.service.runtime.config import parse_config
from labelbot.wire.bus import SHM_MIN_BYTES, Bus, free_port

WAIT_S = 20.0


def make_cfg(**zenoh):
    return parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port(), **zenoh}})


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


def payloads() -> list[bytes]:
    rng = np.random.default_rng(11)
    big = rng.integers(0, 256, 1280 * 720 * 3, dtype=np.uint8).tobytes()      # a color frame
    return [big, big[::-1], b"small" * 10, big[: SHM_MIN_BYTES]]


def publish_from_another_process(cfg, zenoh_keys: dict) -> subprocess.CompletedProcess:
    """A process of its own publishes :func:`payloads` on ``camera_color``, after the subscriber is seen."""
    script = textwrap.dedent(f"""
        import sys
        import time
        sys.path.insert(0, {str(__import__("pathlib").Path(__file__).parent)!r})
        from test_bus_shm import payloads
        from labelbot.service.runtime.config import parse_config
        from labelbot.wire.bus import Bus
        cfg = parse_config({{"robot": {{"name": {cfg.robot.name!r}}}, "zenoh": {{"port": {cfg.zenoh.port}, **{zenoh_keys!r}}}}})
        with Bus(cfg, listen=[], connect=[f"tcp/127.0.0.1:{cfg.zenoh.port}"]) as bus:
            assert bus.wait_matched("camera_color", 20.0), "no subscriber"
            for p in payloads():
                bus.publish("camera_color", p)
                time.sleep(0.1)          # a camera's pace: a burst through the socket would meet zenoh's drop policy
            print("shm", bus.shm_published)
            assert bus.wait_alive("done", 20.0)
    """)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)


def run(sub_keys: dict, pub_keys: dict) -> tuple[list, subprocess.CompletedProcess]:
    cfg = make_cfg(**sub_keys)
    got = Collector()
    with Bus(cfg) as server:
        server.subscribe("camera_color", got)
        result: dict = {}
        t = threading.Thread(target=lambda: result.update(p=publish_from_another_process(cfg, pub_keys)))
        t.start()
        items = got.wait(len(payloads()))
        server.declare_alive("done")
        t.join(120)
    return items, result["p"]


def test_large_payloads_from_another_process_come_through_shared_memory_unchanged():
    items, proc = run({}, {})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert [r.payload for r in items] == payloads()
    assert [r.via_shm for r in items] == [True, True, False, True]     # small ones through the socket
    assert "shm 3" in proc.stdout


def test_with_shared_memory_off_on_either_side_the_same_bytes_come_through_the_socket():
    for sub_keys, pub_keys in (({"shared_memory": False}, {}), ({}, {"shared_memory": False})):
        items, proc = run(sub_keys, pub_keys)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert [r.payload for r in items] == payloads()
        assert not any(r.via_shm for r in items)


def test_a_pool_too_small_sends_bytes_and_says_so_once(caplog):
    cfg = make_cfg(shm_pool_mb=1)
    got = Collector()
    big = payloads()[0]                                 # 2.7 MB: never fits a 1 MB pool
    with Bus(cfg) as server, Bus(cfg, listen=[], connect=server.endpoints) as client:
        server.subscribe("camera_color", got)
        assert client.wait_matched("camera_color", WAIT_S)
        with caplog.at_level(logging.WARNING, logger="labelbot.wire.bus"):
            for _ in range(3):
                client.publish("camera_color", big)
        items = got.wait(3)
    assert [r.payload for r in items] == [big] * 3 and client.shm_published == 0
    assert sum("does not fit" in r.getMessage() for r in caplog.records) == 1


def test_a_full_pool_falls_back_to_bytes_with_one_warning(caplog):
    cfg = make_cfg(shm_pool_mb=4)
    got = Collector()
    hold = threading.Event()
    big = payloads()[0]

    def slow(rec):                                      # a subscriber that keeps the first frame a while
        got(rec)
        if len(got.items) == 1:
            hold.wait(5.0)
    with Bus(cfg) as server, Bus(cfg, listen=[], connect=server.endpoints) as client:
        server.subscribe("camera_color", slow)
        assert client.wait_matched("camera_color", WAIT_S)
        with caplog.at_level(logging.WARNING, logger="labelbot.wire.bus"):
            for _ in range(4):
                client.publish("camera_color", big)
        hold.set()
        items = got.wait(4)
    assert [r.payload for r in items] == [big] * 4
    assert 1 <= client.shm_published < 4
    assert sum("pool is full" in r.getMessage() for r in caplog.records) == 1
