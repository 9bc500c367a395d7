"""Large messages between processes and zenoh's shared memory: real sessions on loopback, the
publisher in a process of its own as the camera driver is. The same bytes arrive through shared
memory where both sides may use it and through the socket otherwise; a process that may not lock
the memory shared memory maps (a user's 8 MiB RLIMIT_MEMLOCK, no CAP_IPC_LOCK) turns it off for
itself (``[zenoh] shared_memory = "auto"``), because zenoh would lose most of its large messages."""
from __future__ import annotations

import hashlib
import os
import pathlib
import shutil
import subprocess
import sys
import textwrap
import uuid

import numpy as np
import pytest

from labelbot.service.config.loader import ConfigError, load_config, parse_config
from labelbot.wire.bus import SHM_MIN_LOCKABLE, Bus, free_port, shared_memory_usable, zenoh_config

WAIT_S = 30.0
FRAMES = 20
TESTS = pathlib.Path(__file__).parent


def make_cfg(**zenoh):
    return parse_config({"robot": {"name": f"t{uuid.uuid4().hex[:8]}"}, "zenoh": {"port": free_port(), **zenoh}})


def frame(k: int) -> bytes:
    """A color frame's worth of bytes (2.8 MB), its number in the first 4."""
    body = np.random.default_rng(k).integers(0, 256, 1280 * 720 * 3 - 4, dtype=np.uint8).tobytes()
    return k.to_bytes(4, "little") + body


def check(out: str, shm: bool) -> None:
    """Every frame the subscriber printed arrived unchanged; at most 10 % lost (the camera's frames
    may be dropped when the machine is too busy; what the bug below loses is 50-90 %)."""
    got = [line.split() for line in out.splitlines() if line.startswith("frame ")]
    assert len(got) >= 0.9 * FRAMES, out
    for _, k, digest, _ in got:
        assert hashlib.sha1(frame(int(k))).hexdigest() == digest
    via = [v == "True" for *_, v in got]
    if shm:         # zenoh makes its pool on the first large message ("lazy"): that one goes as bytes
        assert all(via[1:]), via
    else:
        assert not any(via), via


def process(role: str, cfg, zenoh_keys: dict, lock_kib: int | None = None) -> subprocess.Popen:
    """``role`` (publish / subscribe) in a process of its own; ``lock_kib``: with that RLIMIT_MEMLOCK
    and without CAP_IPC_LOCK (as a user's process is)."""
    script = textwrap.dedent(f"""
        import logging, sys, time
        logging.basicConfig(level=logging.INFO)
        sys.path.insert(0, {str(TESTS)!r})
        from test_bus_shm import frame, FRAMES
        from labelbot.service.config.loader import parse_config
        from labelbot.wire.bus import Bus
        cfg = parse_config({{"robot": {{"name": {cfg.robot.name!r}}},
                             "zenoh": {{"port": {cfg.zenoh.port}, **{zenoh_keys!r}}}}})
        if {role!r} == "publish":
            with Bus(cfg, listen=[], connect=[f"tcp/127.0.0.1:{cfg.zenoh.port}"]) as bus:
                assert bus.wait_matched("camera_color", 30.0), "no subscriber"
                for k in range(FRAMES):
                    bus.publish("camera_color", frame(k))
                    time.sleep(0.2)         # a camera's pace, slowed for a busy machine
                assert bus.wait_alive("done", 60.0)
        else:
            import hashlib
            got = []
            def on(r):
                got.append((int.from_bytes(r.payload[:4], "little"), hashlib.sha1(r.payload).hexdigest(), r.via_shm))
            with Bus(cfg) as bus:
                bus.subscribe("camera_color", on)
                bus.declare_alive("ready")
                deadline = time.monotonic() + 60.0
                while (not got or got[-1][0] < FRAMES - 1) and time.monotonic() < deadline:
                    time.sleep(0.05)
                time.sleep(0.5)
                for k, digest, via_shm in got:
                    print("frame", k, digest, via_shm)
                bus.declare_alive("done")
                time.sleep(1.0)
    """)
    cmd = [sys.executable, "-c", script]
    if lock_kib is not None:
        drop = "setpriv --inh-caps=-ipc_lock --bounding-set=-ipc_lock " if os.geteuid() == 0 else ""
        cmd = ["bash", "-c", f'ulimit -l {lock_kib} && exec {drop}"$@"', "lock", *cmd]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(sub_keys: dict, pub_keys: dict, lock_kib: int | None = None) -> tuple[str, str]:
    cfg = make_cfg()
    sub = process("subscribe", cfg, sub_keys, lock_kib)
    with Bus(cfg, listen=[], connect=[f"tcp/127.0.0.1:{cfg.zenoh.port}"]) as probe:
        assert probe.wait_alive("ready", WAIT_S), sub.stderr.read() if sub.poll() is not None else "no subscriber"
    pub = process("publish", cfg, pub_keys)
    out, err = sub.communicate(timeout=120)
    pub.communicate(timeout=120)
    assert sub.returncode == 0 and pub.returncode == 0, err[-2000:]
    return out, err


HERE_USABLE = shared_memory_usable()[0]


@pytest.mark.skipif(not HERE_USABLE, reason="this process may not lock the memory shared memory needs")
def test_frames_between_processes_come_through_shared_memory_unchanged():
    out, _ = run({}, {})
    check(out, shm=True)


def test_with_shared_memory_off_on_either_side_the_same_frames_come_through_the_socket():
    for sub_keys, pub_keys in (({"shared_memory": "off"}, {}), ({}, {"shared_memory": "off"})):
        out, _ = run(sub_keys, pub_keys)
        check(out, shm=False)


@pytest.mark.skipif(os.geteuid() == 0 and shutil.which("setpriv") is None,
                    reason="as root, dropping CAP_IPC_LOCK needs setpriv (util-linux)")
def test_a_process_that_may_not_lock_the_memory_turns_shared_memory_off_and_loses_nothing():
    out, err = run({}, {}, lock_kib=8192)        # the usual limit of a user's process
    check(out, shm=False)
    assert "zenoh shared memory off: this process may lock only 8 MiB" in err


def test_the_auto_rule():
    assert shared_memory_usable(cap_eff=1 << 14, memlock_soft=64 * 1024)[0]       # CAP_IPC_LOCK
    assert shared_memory_usable(cap_eff=0, memlock_soft=SHM_MIN_LOCKABLE)[0]
    import resource
    assert shared_memory_usable(cap_eff=0, memlock_soft=resource.RLIM_INFINITY)[0]
    usable, why = shared_memory_usable(cap_eff=0, memlock_soft=8 * 2**20)
    assert not usable and "may lock only 8 MiB" in why and "CAP_IPC_LOCK" in why
    for setting, on in (("on", "true"), ("off", "false")):
        conf = zenoh_config(make_cfg(shared_memory=setting))
        assert conf.get_json("transport/shared_memory/enabled") == on


def test_a_bad_setting_names_the_key(tmp_path):
    path = tmp_path / "labelbot.toml"
    path.write_text('[zenoh]\nshared_memory = true\n')
    with pytest.raises(ConfigError, match=r"\[zenoh\] shared_memory: must be a non-empty string"):
        load_config(path)
    path.write_text('[zenoh]\nshared_memory = "yes"\n')
    with pytest.raises(ConfigError, match=r"\[zenoh\] shared_memory: 'yes' is not one of auto, on, off"):
        load_config(path)
