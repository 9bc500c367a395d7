"""``labelbot replay BAG``: the real service, offline, on a recorded session (docs/record.md).

Two zenoh sessions on loopback, as in ``labelbot demo``: the *bag* session publishes the recorded
messages on the roles' keys with their wire types (a JPEG color as it is, on camera_color_jpeg, as a
Kinect's driver sends it; a PNG color decompressed back to sensor_msgs/Image rgb8; the odometry with
its recorded attachment), the *service* session runs the same
:class:`~labelbot.service.adapters.node.ServiceNode` as ``labelbot run`` with zenoh drivers.

Time: the service's clock is the bag's clock, :class:`BagClock`, set to each message's bag time
(when the recorder received it) just before it is published, as ROS does with ``/clock``. So the
freshness check (``[sync]``, freshness.py) judges every message at its recorded arrival time, as it
did live, and needs no change; a live service keeps its own clock.

Between messages the clock crosses a gap one dialog tick (0.1 s) at a time, and at the end it goes
on to the bag's last time, so timeouts and stale inputs fire when they fired live.

Flow control: after each message the replay waits until the service has handled it (the
:class:`~labelbot.service.core.pacer.Pacer` seam counts handled inbox items; a camera frame
counts once its color, depth and camera_info are published), and before each message until a
view's write no longer holds a halt; so no message the service needs is skipped and a replay is as
fast as the service takes it. ``realtime`` also waits for each message's bag time on the wall clock.
"""
from __future__ import annotations

import dataclasses
import logging
import pathlib
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from labelbot.service.adapters.driver_factory import build_drivers
from labelbot.service.adapters.node import ServiceNode
from labelbot.service.adapters.recorder import CONFIG_TOPIC, ODOM_ATTACHMENT_TOPIC, REPLAYED_ROLES, cdr_stamp_ns, topic_of
from labelbot.service.adapters.recorder import recorded_config as raw
from labelbot.service.config.loader import ConfigError, load_config, parse_config
from labelbot.service.config.sections import Config
from labelbot.service.core.inbox import InboxKind
from labelbot.service.core.pacer import NoPacer
from labelbot.service.dataset.progress import bar
from labelbot.service.dataset.revisions import original_session
from labelbot.service.dataset.session import load_session
from labelbot.service.replay.bag_input import (
    BadMessage,
    BagError,
    check_memory,
    messages_of,
    odometry_attachments,
    prepare,
    recorded_config,
)
from labelbot.wire.bus import Bus, ZenohConfig, free_port

log = logging.getLogger("labelbot.replay")

_KIND_OF: dict[str, InboxKind] = {"hands": "hands", "speech": "speech", "slam_pose": "slam", "base_odom": "base"}


class ReplayError(RuntimeError):
    """The bag cannot be replayed or the service stalled on it; the message says why."""


@dataclass
class ReplayResult:
    sessions: list[pathlib.Path]
    views: int
    messages: int
    bag_s: float
    wall_s: float
    last_error: str | None
    state: str                # the dialog's state at the end
    skipped: dict[str, int] = dataclasses.field(default_factory=dict)   # role -> messages that did not decode


def bag_folder(path: str | pathlib.Path) -> pathlib.Path:
    """The rosbag2 folder of ``path`` (the folder, or its ``.mcap`` file)."""
    p = pathlib.Path(path).expanduser()
    if p.is_file() and p.suffix == ".mcap":
        p = p.parent
    if not (p / "metadata.yaml").is_file():
        raise ReplayError(f"{path}: not a rosbag2 folder (no metadata.yaml); record one with `labelbot run --record`")
    return p


def _reader(folder: pathlib.Path) -> Any:
    from rosbags.rosbag2 import Reader  # lazy: start-up cost (rosbags, only where it is used)
    try:
        for mcap in sorted(folder.glob("*.mcap")):      # before anything is decompressed
            check_memory(mcap)
    except BagError as exc:
        raise ReplayError(f"{folder}: {exc}") from None
    try:
        reader = Reader(folder)
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises ReaderError, KeyError, yaml errors, ...
        raise ReplayError(f"{folder}: cannot read the bag: {exc}") from None
    return reader


def bag_config(bag: str | pathlib.Path) -> dict | None:
    """The config the recorder stored in the bag (``/labelbot/record/config``), or None."""
    reader = _reader(bag_folder(bag))
    try:
        return recorded_config(reader, CONFIG_TOPIC, str(bag))
    except BagError as exc:
        raise ReplayError(str(exc)) from None
    finally:
        reader.close()


def replay_config(bag: str | pathlib.Path, config_file: str | None, out: str | pathlib.Path) -> Config:
    """The service's config for a replay: ``config_file`` if given, else the bag's recorded config
    (else the defaults), with every input on zenoh, one loopback port of this machine only, the
    dataset in ``out`` and no recording, ROS 2 or Foxglove."""
    if config_file:
        raw: dict = _raw_of(load_config(config_file))
    else:
        raw = bag_config(bag) or {}
    raw = {k: v for k, v in raw.items() if k not in ("zenoh", "record", "ros2", "foxglove", "screen")}
    try:
        cfg = parse_config(raw, config_file or f"the config recorded in {bag}")
    except ConfigError as exc:
        raise ConfigError(f"{config_file or bag}: {exc}") from None
    # every input on zenoh (the replay publishes them), no driver options, the dataset in ``out``
    return dataclasses.replace(
        cfg, camera=dataclasses.replace(cfg.camera, driver="zenoh", options={}),
        hands=dataclasses.replace(cfg.hands, driver="zenoh", options={}),
        speech=dataclasses.replace(cfg.speech, driver="zenoh", options={}),
        slam=dataclasses.replace(cfg.slam, driver="zenoh"), base=dataclasses.replace(cfg.base, driver="zenoh"),
        dataset=dataclasses.replace(cfg.dataset, root=str(pathlib.Path(out).expanduser())),
        zenoh=ZenohConfig(listen=(f"tcp/127.0.0.1:{free_port()}",)))


def _raw_of(cfg: Config) -> dict:
    return raw(cfg)


class BagClock:
    """The service's clock in a replay: the bag time of the message being replayed."""

    def __init__(self, start_ns: int) -> None:
        self._ns = int(start_ns)

    def set(self, ns: int) -> None:
        self._ns = max(self._ns, int(ns))

    def __call__(self) -> int:
        return self._ns


class ReplayPacer(NoPacer):
    """The replay's :class:`~labelbot.service.core.pacer.Pacer`: counts handled inbox items per
    kind and whether a halt is held for a write, and lets the replay wait on them (the base's goals
    it ignores, as :class:`NoPacer` does: the bag has the base's own odometry)."""

    def __init__(self, stall_s: float) -> None:
        self.stall_s = stall_s
        self._cond = threading.Condition()
        self._handled: dict[str, int] = {}
        self._holding = False
        self.last_error: Callable[[], str | None] = lambda: None

    # --- the Pacer (the service's worker thread) ------------------------------------------------
    def handled(self, kind: InboxKind, stamp_ns: int) -> None:
        with self._cond:
            self._handled[kind] = self._handled.get(kind, 0) + 1
            self._cond.notify_all()

    def hold(self, holding: bool) -> None:
        with self._cond:
            self._holding = holding
            self._cond.notify_all()

    # --- the replay's waits -----------------------------------------------------------------------
    def count(self, kind: str) -> int:
        with self._cond:
            return self._handled.get(kind, 0)

    def _wait(self, done: Callable[[], bool], what: Callable[[], str]) -> None:
        deadline = time.monotonic() + self.stall_s
        with self._cond:
            while not done():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise ReplayError(f"{what()} within {self.stall_s:g} s (last error: {self.last_error()})")
                self._cond.wait(min(left, 0.05))

    def wait_handled(self, kind: str, count: int, what: str) -> None:
        self._wait(lambda: self._handled.get(kind, 0) >= count, lambda: f"the service did not handle {what}")

    def wait_released(self) -> None:
        self._wait(lambda: not self._holding, lambda: "a view's write did not finish")


@dataclass
class _Message:
    role: str
    bag_ns: int
    payload: bytes
    compressed_depth: bool = False      # depth as ROS's compressedDepth (PNG), published as the Image it holds


def _messages(folder: pathlib.Path) -> tuple[Iterator[_Message], dict[int, bytes], int, int, Any]:
    """The replayed messages in bag order, the odometry attachments by header stamp, the first and
    last bag time, and the reader (to close)."""
    reader = _reader(folder)
    by_topic = {topic_of(role): role for role in REPLAYED_ROLES}
    by_topic[topic_of("camera_depth", "raw")] = "camera_depth"      # a bag with raw depth (before 2026-12-22)
    conns = [c for c in reader.connections if c.topic in by_topic]
    if not any(by_topic[c.topic] == "camera_info" for c in conns):
        reader.close()
        raise ReplayError(f"{folder}: the bag has no {topic_of('camera_info')} (is it a labelbot recording?)")
    attachments, bad = odometry_attachments(reader, ODOM_ATTACHMENT_TOPIC)
    if bad:
        log.warning("%d odometry attachments of the bag are unreadable: skipped", bad)

    png_depth = topic_of("camera_depth", "png")

    def gen() -> Iterator[_Message]:
        for conn, t, data in messages_of(reader, conns):
            yield _Message(by_topic[conn.topic], int(t), bytes(data), conn.topic == png_depth)
    return gen(), attachments, int(reader.start_time), int(reader.end_time), reader


def _first_camera_info(folder: pathlib.Path) -> bytes:
    reader = _reader(folder)
    try:
        conns = [c for c in reader.connections if c.topic == topic_of("camera_info")]
        for _c, _t, data in messages_of(reader, conns):
            try:
                return prepare("camera_info", bytes(data), {}, "").payload
            except BadMessage:
                continue            # the first one that decodes starts the camera
    finally:
        reader.close()
    raise ReplayError(f"{folder}: the bag holds no readable camera_info message")


def replay(bag: str | pathlib.Path, cfg: Config, *, realtime: bool = False, stall_s: float = 60.0,
           progress: Callable[[str], None] | None = None, show_bar: bool = False) -> ReplayResult:
    """Runs the service on the bag's messages and writes a new dataset into ``cfg.dataset.root``;
    ``show_bar``: a progress bar of the recorded seconds replayed on stderr (a terminal only)."""

    say = progress or (lambda text: None)
    folder = bag_folder(bag)
    first_info = _first_camera_info(folder)
    stream, attachments, t0, t1, reader = _messages(folder)
    wall0 = time.monotonic()
    clock = BagClock(t0)
    pacer = ReplayPacer(stall_s)
    cfg.dataset.root_path.mkdir(parents=True, exist_ok=True)
    count = 0
    publisher: _Publisher | None = None
    try:
        # the bag's publications block rather than drop when zenoh's queue is full (zenoh's default
        # drops after a millisecond, which a loaded machine reaches): none may be lost
        with Bus(cfg) as service_bus, Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=service_bus.endpoints,
                                          connect_timeout_s=2.0, block=True) as bag_bus:
            service_bus.identity("replay")         # what its status says it is
            drivers = build_drivers(cfg, service_bus)
            node = ServiceNode(cfg, service_bus, drivers, clock=clock, pacer=pacer)
            camera = drivers["camera"]
            pacer.last_error = lambda: (f"{node.service.board.last_error}; camera frames delivered "
                                        f"{getattr(camera, 'delivered', '?')}, skipped {getattr(camera, 'skipped', '?')}")
            try:
                _start(node, bag_bus, first_info)
                say(f"labelbot replay: {folder} ({(t1 - t0) / 1e9:.1f} s recorded) into {cfg.dataset.root_path}")
                publisher = _Publisher(bag_bus, pacer, attachments, cfg.slam.msgtype)
                with bar("replay", round((t1 - t0) / 1e9, 1), show_bar, unit="s") as shown:
                    def moved(bag_ns: int) -> None:
                        shown.update(round((bag_ns - t0) / 1e9, 1) - shown.n)
                    count = _publish_all(stream, publisher, clock, realtime, t0, wall0, moved)
                pacer.wait_released()
                if realtime:
                    time.sleep(max(0.0, wall0 + (t1 - t0) / 1e9 - time.monotonic()))
                advance(clock, t1)     # to the bag's end: what the service did after its last input
                _settle(node, pacer)
            finally:
                node.stop()
    finally:
        reader.close()
    service = node.service
    sessions = sorted({pathlib.Path(p) for p in _sessions(cfg.dataset.root_path)})
    return ReplayResult(sessions, len(service.board.views_saved), count, (t1 - t0) / 1e9, time.monotonic() - wall0,
                        service.board.last_error, str(service.dialog.state),
                        dict(publisher.skipped) if publisher is not None else {})


def _sessions(root: pathlib.Path) -> list[pathlib.Path]:
    return [p for p in root.iterdir() if (p / "dataset.json").is_file()] if root.is_dir() else []


def _start(node: Any, bus: Any, first_info: bytes) -> None:
    """Starts the service; its camera waits for a camera_info, which the bag's first one gives."""
    error: list[BaseException] = []

    def start() -> None:
        try:
            node.start()
        except BaseException as exc:  # noqa: BLE001 - reported below
            error.append(exc)
    starter = threading.Thread(target=start, name="replay-start", daemon=True)
    starter.start()
    deadline = time.monotonic() + 60.0
    while starter.is_alive():
        bus.publish("camera_info", first_info)
        starter.join(0.1)
        if time.monotonic() > deadline:
            raise ReplayError("the service did not start within 60 s")
    if error:
        raise ReplayError(f"the service did not start: {error[0]}")
    for role in REPLAYED_ROLES:     # else the first messages of a fresh publisher could go nowhere
        if not bus.wait_matched(role, 10.0):
            raise ReplayError(f"the service does not subscribe to {bus.keys.key(role)}")


STEP_NS = 100_000_000      # the dialog's tick: a gap in the bag is crossed in steps this long
STEP_WAIT_S = 0.04         # ... each left to the worker's loop (it runs every 20 ms at least)


def advance(clock: BagClock, to_ns: int) -> None:
    """Moves the clock to ``to_ns`` through a gap in the bag one tick at a time, so the service's
    timers (the dialog's timeouts, stale inputs) fire at the times they fired live."""
    while to_ns - clock() > STEP_NS:
        clock.set(clock() + STEP_NS)
        time.sleep(STEP_WAIT_S)
    clock.set(to_ns)


class _Publisher:
    """Publishes the bag's messages one by one, each once the service handled the one before; a
    message that does not decode is skipped and counted (one log line per role)."""

    def __init__(self, bus: Any, pacer: ReplayPacer, attachments: dict[int, bytes], slam_msgtype: str) -> None:
        self.bus, self.pacer, self.attachments, self.slam_msgtype = bus, pacer, attachments, slam_msgtype
        self.parts: dict[int, set[str]] = {}
        self.frames = pacer.count("frame")
        self.counts = {kind: pacer.count(kind) for kind in _KIND_OF.values()}
        self.skipped: dict[str, int] = {}

    def _skip(self, m: _Message, why: str) -> None:
        if m.role not in self.skipped:
            log.warning("skipping %s messages of the bag that do not decode (and counting them): %s", m.role, why)
        self.skipped[m.role] = self.skipped.get(m.role, 0) + 1

    def publish(self, m: _Message, t0: int) -> None:
        try:
            out = prepare(m.role, m.payload, self.attachments, self.slam_msgtype, m.compressed_depth)
            stamp = _camera_stamp(m) if m.role in ("camera_info", "camera_depth", "camera_color") else None
        except BadMessage as exc:
            self._skip(m, str(exc))
            return
        self.bus.publish(out.role, out.payload, out.encoding, attachment=out.attachment)
        if stamp is not None:
            got = self.parts.setdefault(stamp, set())
            got.add(m.role)
            if len(got) == 3:
                del self.parts[stamp]
                for old in [s for s in self.parts if s < stamp]:
                    del self.parts[old]       # the camera drops older incomplete frames too
                self.frames += 1
                self.pacer.wait_handled("frame", self.frames, f"the camera frame of t={stamp / 1e9:.3f} s")
            return
        kind = _KIND_OF[m.role]
        self.counts[kind] += 1
        self.pacer.wait_handled(kind, self.counts[kind], f"the {m.role} message of bag time {(m.bag_ns - t0) / 1e9:.3f} s")


def _publish_all(stream: Iterator[_Message], publisher: _Publisher, clock: BagClock, realtime: bool, t0: int,
                 wall0: float, moved: Callable[[int], None] = lambda bag_ns: None) -> int:
    n = 0
    for m in stream:
        publisher.pacer.wait_released()
        if realtime:
            delay = wall0 + (m.bag_ns - t0) / 1e9 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        advance(clock, m.bag_ns)
        moved(m.bag_ns)
        n += 1
        publisher.publish(m, t0)
    return n


def _camera_stamp(m: _Message) -> int:
    stamp = cdr_stamp_ns(m.payload)
    if stamp is None:
        raise BadMessage("no header stamp")
    return stamp


def _settle(node: Any, pacer: ReplayPacer) -> None:
    """The bag is over: give the worker a moment to run the dialog on the last messages (the
    writer's last views complete in ``node.stop()``)."""
    time.sleep(0.2)
    pacer.wait_released()


def compare_sessions(recorded: str | pathlib.Path, replayed: str | pathlib.Path, tol_m: float = 1e-3) -> list[str]:
    """The differences between two sessions' labels (empty: the same): the same views in the same
    order, the same objects in each, every corner (world and camera) within ``tol_m`` and every 2D
    box within ``tol_m * 1000`` px. Each side is taken as the service wrote it during its scan (before
    any relabel revision: a relabel from a corrected trajectory is a later step, not the session)."""

    a = original_session(load_session(pathlib.Path(recorded)))
    b = original_session(load_session(pathlib.Path(replayed)))
    out: list[str] = []
    if len(a.views) != len(b.views):
        out.append(f"{len(a.views)} views recorded, {len(b.views)} replayed")
    for va, vb in zip(a.views, b.views):
        la, lb = va.labels(), vb.labels()
        ida = [o["id"] for o in la["objects"]]
        idb = [o["id"] for o in lb["objects"]]
        if ida != idb:
            out.append(f"view {va.id}: objects {ida} recorded, {idb} replayed")
            continue
        if la["stamp_ns"] != lb["stamp_ns"]:
            out.append(f"view {va.id}: frame stamp {la['stamp_ns']} recorded, {lb['stamp_ns']} replayed")
        for oa, ob in zip(la["objects"], lb["objects"]):
            for key in ("corners_world_m", "corners_camera_m"):
                d = float(np.max(np.abs(np.asarray(oa[key], float) - np.asarray(ob[key], float))))
                if d > tol_m:
                    out.append(f"view {va.id} {oa['id']}: {key} differ by {d:.3g} m")
            ba, bb = oa.get("box_2d_px"), ob.get("box_2d_px")
            if (ba is None) != (bb is None) or (ba is not None and np.max(np.abs(np.subtract(ba, bb))) > tol_m * 1e3):
                out.append(f"view {va.id} {oa['id']}: box_2d_px {ba} recorded, {bb} replayed")
    return out
