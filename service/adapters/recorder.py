"""Recording a session as a rosbag2 in MCAP (``[record]``, ``labelbot run --record``; docs/record.md).

The :class:`Recorder` is one more subscriber on the bus, beside the service and never in its frame
path: zenoh callbacks only take the payload (bounded: color and depth at full rate only in the
dialog states that need them and while the base stands still in the scan, ``low_rate_hz``
otherwise) and put it in a bounded queue; the recorder's own thread compresses color and writes the
bag with rosbags. A message that does not fit the queue is dropped and counted (one log line, then
every 100th). Every message's bag time is the recorder's clock when it arrived (the service's clock:
the simulation's in ``labelbot demo``), made strictly increasing so that the bag's order is the
arrival order; ``labelbot replay`` runs the service on that clock.

Topics (ROS 2 Humble types, CDR; the names are the roles' default keys of ``labelbot.wire.keys``):

* ``/camera/color/image_raw/compressed`` sensor_msgs/CompressedImage (jpeg or png; a camera's own JPEG as it
  came), ``/camera/depth/image_raw/compressedDepth`` sensor_msgs/CompressedImage (16UC1 mm as lossless PNG, ROS's
  compressedDepth transport; ``[record] depth_format = "raw"``: ``/camera/depth/image_raw`` sensor_msgs/Image
  16UC1), ``/camera/color/camera_info`` CameraInfo;
* ``/hands`` and ``/speech/text``: std_msgs/String whose ``data`` is the labelbot/hands/v1 or
  labelbot/utterance/v1 JSON (no standard ROS type carries them);
* ``/slam/pose`` the SLAM pose type of ``[slam] msgtype``, ``/base/odom`` nav_msgs/Odometry, and
  ``/base/odom/attachment`` std_msgs/String: the odometry's zenoh attachment (``{"goal_id"}``) with
  the odometry's header stamp, which no Odometry field holds;
* ``/base/goal_status`` action_msgs/GoalStatusArray (the base's verdict on its goals) and ``/map``
  nav_msgs/OccupancyGrid (the robot's own map), as they came (replayed);
* ``/dialog/state`` std_msgs/String (labelbot/dialog_state/v1 JSON: what the service said; not replayed) and
  ``/scan/floor_grid`` nav_msgs/OccupancyGrid (the floor grid the scan planned on; not replayed);
* ``/labelbot/record/config`` std_msgs/String, once at the start: the service's config as JSON, so a
  replay runs with the recorded settings.
"""
from __future__ import annotations

import collections
import dataclasses
import functools
import json
import logging
import pathlib
import struct
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from labelbot.service.adapters import taps
from labelbot.service.config.sections import SECTIONS, Config
from labelbot.wire import messages as msg
from labelbot.wire.bus import Bus, Received
from labelbot.wire.keys import DEFAULT_KEYS
from labelbot.wire.navigation import GOAL_STATUS_ARRAY, OCCUPANCY_GRID
from labelbot.wire.ros_msgs import STRING, string_to_cdr
from labelbot.wire.types import EncodedColorFrame

log = logging.getLogger("labelbot.record")

CAMERA_ROLES = ("camera_info", "camera_depth", "camera_color")
# the inputs of the service, in the order a replay needs them, and the service's own state
RECORDED_ROLES = (*CAMERA_ROLES, "hands", "speech", "slam_pose", "base_odom", "base_goal_status", "map", "dialog_state",
                  "floor_grid")
REPLAYED_ROLES = RECORDED_ROLES[:-2]
CONFIG_TOPIC = "/labelbot/record/config"
ODOM_ATTACHMENT_TOPIC = "/base/odom/attachment"


class RecordError(RuntimeError):
    """The bag cannot be written (e.g. its folder exists); the message says which and why."""


# what image_transport appends to an image topic for its compressed transports
_TRANSPORT_SUFFIX = {"camera_color": "/compressed", ("camera_depth", "png"): "/compressedDepth"}


def topic_of(role: str, depth_format: str = "png") -> str:
    """The bag topic of a role: its default key (``/camera/color/image_raw/compressed`` for color,
    ``/camera/depth/image_raw/compressedDepth`` for depth as PNG, ``/camera/depth/image_raw`` raw)."""
    suffix = _TRANSPORT_SUFFIX.get(role) or _TRANSPORT_SUFFIX.get((role, depth_format), "")
    return "/" + DEFAULT_KEYS[role] + suffix


def topics(slam_msgtype: str = msg.POSE_STAMPED, depth_format: str = "png") -> dict[str, tuple[str, str]]:
    """role -> (bag topic, ROS 2 type) of every recorded role."""
    types = {"camera_color": msg.COMPRESSED_IMAGE, "camera_info": msg.CAMERA_INFO,
             "camera_depth": msg.COMPRESSED_IMAGE if depth_format == "png" else msg.IMAGE,
             "hands": STRING, "speech": STRING, "slam_pose": slam_msgtype, "base_odom": msg.ODOMETRY,
             "base_goal_status": GOAL_STATUS_ARRAY, "map": OCCUPANCY_GRID, "dialog_state": STRING,
             "floor_grid": OCCUPANCY_GRID}
    return {role: (topic_of(role, depth_format), types[role]) for role in RECORDED_ROLES}


def default_path(cfg: Config) -> pathlib.Path:
    """``<dataset root>/recordings/<UTC time>`` (the bag's folder)."""
    return cfg.dataset.root_path / "recordings" / time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def _plain(value: Any) -> Any:
    """A config value as TOML/JSON has it: tuples as lists, tables as dicts, None left out."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def recorded_config(cfg: Config, stops: list | None = None) -> dict:
    """The config as a dict ``parse_config`` takes back; ``stops`` ([[x, y, yaw_deg]], what the demo's
    scene gives the service) become ``[scan] plan = "list"``."""
    if stops is not None:
        cfg = dataclasses.replace(cfg, scan=dataclasses.replace(cfg.scan, plan="list",
                                                                stops=[[float(v) for v in s] for s in stops]))
    raw: dict[str, Any] = {name: _plain(dataclasses.asdict(getattr(cfg, name))) for name in SECTIONS}
    raw["keys"] = dict(cfg.keys)
    return raw


def cdr_stamp_ns(payload: bytes) -> int | None:
    """The header stamp of a CDR message that starts with a std_msgs/Header (Image, CameraInfo,
    CompressedImage, Odometry, PoseStamped), read from its first 12 bytes; None if it has none."""
    if len(payload) < 12 or payload[0] != 0 or payload[1] not in (0, 1):
        return None
    sec, nsec = struct.unpack("<iI" if payload[1] == 1 else ">iI", payload[4:12])
    if sec < 0 or nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


@dataclasses.dataclass
class _Item:
    role: str
    log_ns: int
    payload: bytes
    attachment: bytes | None
    message: Any = None       # a typed message of an in-process driver (encoded on the recorder's thread)
    size: int = 0

    def __post_init__(self) -> None:
        self.size = self.size or len(self.payload)


class _Gate:
    """Which camera stamps are recorded: all in the full-rate states and while the base stands still
    in the scan, else at ``low_rate_hz`` (:meth:`keep`). The first part of a stamp decides for all three."""

    def __init__(self, cfg: Config) -> None:
        self.full_states = set(cfg.record.full_rate_states)
        self.gap_ns = int(round(1e9 / cfg.record.low_rate_hz))
        self.halt_speed, self.halt_angular = cfg.base.halt_speed_mps, cfg.base.halt_angular_radps
        self.state: str | None = None
        self.still = True
        self._last_kept: int | None = None
        self._last_seen: int | None = None
        self._decided: collections.OrderedDict[int, bool] = collections.OrderedDict()
        self.thinned = 0

    def odometry(self, payload: bytes) -> None:
        try:
            o = msg.odometry_from_cdr(payload)
        except msg.MessageError:
            return
        self.still = abs(o.linear_mps) <= self.halt_speed and abs(o.angular_radps) <= self.halt_angular

    def keep(self, stamp_ns: int) -> bool:
        """Record the frame stamped ``stamp_ns``? Outside the full rate, a frame is kept when the next
        one (a camera period later, as the last two frames were apart) would be more than ``1 /
        low_rate_hz`` after the last kept one: so no gap in the bag exceeds that unless the camera's
        own does (a replayed camera goes stale only when the live one did)."""
        decided = self._decided.get(stamp_ns)
        if decided is not None:
            return decided
        period = stamp_ns - self._last_seen if self._last_seen is not None and stamp_ns > self._last_seen else 0
        self._last_seen = stamp_ns if self._last_seen is None else max(self._last_seen, stamp_ns)
        full = self.state in self.full_states or (self.state == "scan" and self.still)
        keep = full or self._last_kept is None or stamp_ns - self._last_kept + period > self.gap_ns
        if keep:
            self._last_kept = stamp_ns if self._last_kept is None else max(self._last_kept, stamp_ns)
        else:
            self.thinned += 1
        self._decided[stamp_ns] = keep
        while len(self._decided) > 32:
            self._decided.popitem(last=False)
        return keep


class Recorder:
    """Records the bus of one robot into a rosbag2 (MCAP) folder until ``stop()``.

    Threads: zenoh's callback threads call ``_on_sample`` (quick: gate, stamp, enqueue); the
    recorder's thread converts and writes. ``stats`` may be read from any thread.
    """

    def __init__(self, cfg: Config, bus: Bus, *, clock: Callable[[], int] = time.time_ns,
                 stops: list | None = None, path: str | pathlib.Path | None = None) -> None:
        self.cfg = cfg
        self.bus = bus
        self.path = pathlib.Path(path or cfg.record.path or default_path(cfg)).expanduser()
        self._clock = clock
        self._config_json = json.dumps(recorded_config(cfg, stops), separators=(",", ":"))
        self._topics = topics(cfg.slam.msgtype, cfg.record.depth_format)
        self._gate = _Gate(cfg)
        self._lock = threading.Lock()                 # the gate, the bag clock, the queue
        self._cond = threading.Condition(self._lock)
        self._queue: collections.deque[_Item] = collections.deque()
        self._queued_bytes = 0
        self._max_bytes = cfg.record.queue_mb * 1024 * 1024
        self._last_ns = -1
        self._stopping = False
        self._subs: list[Any] = []
        self._thread: threading.Thread | None = None
        self._writer: Any = None
        self._conns: dict[str, Any] = {}
        self.written = 0
        self.dropped = 0          # did not fit the queue
        self.bad = 0              # could not be converted (logged)
        self.failed: str | None = None   # the bag could not be written any more (e.g. the disk is full)

    # --- lifecycle ---------------------------------------------------------------------------
    def start(self) -> "Recorder":
        from rosbags.rosbag2 import (  # lazy: start-up cost (rosbags, only where it is used)
            CompressionFormat,
            CompressionMode,
            StoragePlugin,
            Writer,
            WriterError,
        )

        try:
            writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            if self.cfg.record.compression == "zstd":
                writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
            writer.open()
        except (WriterError, OSError) as exc:
            raise RecordError(f"[record] path: cannot write a bag in {self.path}: {exc}") from None
        store = msg.typestore()
        self._conns = {role: writer.add_connection(topic, msgtype, typestore=store)
                       for role, (topic, msgtype) in self._topics.items()}
        self._conns["attachment"] = writer.add_connection(ODOM_ATTACHMENT_TOPIC, STRING, typestore=store)
        self._conns["config"] = writer.add_connection(CONFIG_TOPIC, STRING, typestore=store)
        self._writer = writer
        with self._lock:
            self._enqueue(_Item("config", self._next_ns(), self._config_json.encode(), None))
        self._thread = threading.Thread(target=self._run, name="labelbot-recorder", daemon=True)
        self._thread.start()
        # a camera's own JPEG (camera_color_jpeg) is written on the color topic as it came
        for role in (*RECORDED_ROLES, "camera_color_jpeg"):
            self._subs.append(self.bus.subscribe(role, functools.partial(self._on_sample, role)))
        log.info("recording to %s", self.path)
        return self

    def stop(self) -> dict:
        """Stops subscribing, writes what is queued, closes the bag; returns :meth:`stats`."""
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001 - stopping must go on
                pass
        self._subs.clear()
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._writer is not None:
            try:
                self._writer.close()
            except OSError as exc:
                self.failed = self.failed or f"closing the bag failed: {exc}"
            self._writer = None
            stats = self.stats()
            log.info("recorded %d messages (%.1f MB) to %s; %d frames thinned, %d messages dropped", stats["written"],
                     stats["bytes"] / 1e6, self.path, stats["thinned"], stats["dropped"])
        return self.stats()

    def stats(self) -> dict:
        size = sum(p.stat().st_size for p in self.path.glob("*.mcap")) if self.path.is_dir() else 0
        return {"path": str(self.path), "written": self.written, "thinned": self._gate.thinned,
                "dropped": self.dropped, "bad": self.bad, "failed": self.failed, "bytes": size}

    # --- zenoh callbacks -----------------------------------------------------------------------
    def _next_ns(self) -> int:
        self._last_ns = max(int(self._clock()), self._last_ns + 1)
        return self._last_ns

    def _on_sample(self, role: str, rec: Received) -> None:
        if rec.deleted:
            return
        with self._lock:
            if self._stopping:
                return
            if role == "dialog_state":
                try:
                    self._gate.state = str(json.loads(rec.payload).get("state"))
                except (ValueError, AttributeError):
                    pass
            elif role == "base_odom":
                self._gate.odometry(rec.payload)
            elif role in CAMERA_ROLES or role == "camera_color_jpeg":
                stamp = cdr_stamp_ns(rec.payload)
                if stamp is not None and not self._gate.keep(stamp):
                    return
            self._enqueue(_Item(role, self._next_ns(), rec.payload, rec.attachment))

    def offer(self, role: str, message: Any) -> None:
        """A message of an in-process driver (``camera`` RGBDFrame, ``hands`` HandsObservation,
        ``speech`` Utterance), which never crosses the bus: queued as it is, encoded on the
        recorder's thread. Called from the driver's thread; never blocks."""
        with self._lock:
            if self._stopping:
                return
            size = 1024
            if role == "camera":
                if not self._gate.keep(int(message.stamp_ns)):
                    return
                color = len(message.encoded) if isinstance(message, EncodedColorFrame) else message.color_rgb.nbytes
                size = int(color + message.depth_mm.nbytes)
            log_ns = self._next_ns()
            if role == "camera":
                self._last_ns += 2          # its three parts get three bag times, in the bus's order
            self._enqueue(_Item(role, log_ns, b"", None, message, size))

    def _enqueue(self, item: _Item) -> None:
        size = item.size
        if self._queued_bytes + size > self._max_bytes:
            self.dropped += 1
            if self.dropped == 1 or self.dropped % 100 == 0:
                log.warning("recorder queue full ([record] queue_mb = %d): dropping a %s message (%d dropped so far)",
                            self.cfg.record.queue_mb, item.role, self.dropped)
            return
        self._queue.append(item)
        self._queued_bytes += size
        self._cond.notify_all()

    # --- the recorder's thread -------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._queue or self._stopping)
                if not self._queue:
                    return
                item = self._queue.popleft()
                self._queued_bytes -= item.size
            if self.failed is not None:
                continue
            try:
                self._write(item)
            except msg.MessageError as exc:
                self.bad += 1
                log.warning("not recorded: a %s message: %s", item.role, exc)
            except OSError as exc:
                self.failed = f"writing {self.path} failed: {exc}"
                log.error("recording stopped: %s", self.failed)

    def _write(self, item: _Item) -> None:
        if item.message is not None:
            for k, (role, payload) in enumerate(self._encode(item.role, item.message)):
                self._write(_Item(role, item.log_ns + k, payload, None))
            return
        role, payload = item.role, item.payload
        if role == "camera_color_jpeg":    # the camera's own JPEG: as it came, or as the bag's png
            role = "camera_color"
            if self.cfg.record.color_format == "jpeg":
                msg.jpeg_from_cdr(payload)     # checked: a CompressedImage holding a JPEG
            else:
                stamp, frame_id, rgb = msg.compressed_from_cdr(payload)
                payload = msg.compressed_to_cdr(stamp, rgb, self.cfg.record.color_format, 0, frame_id)
        elif role == "camera_color":
            stamp, frame_id, rgb = msg.color_from_cdr(payload)
            r = self.cfg.record
            payload = msg.compressed_to_cdr(stamp, rgb, r.color_format, r.jpeg_quality, frame_id)
        elif role == "camera_depth" and self.cfg.record.depth_format == "png":
            stamp, frame_id, depth = msg.depth_from_cdr(payload)
            payload = msg.compressed_depth_to_cdr(stamp, depth, frame_id)
        elif role == "speech":     # plain typed text gets its stamp here, as the service gives it one
            u = msg.utterance_from_json(payload, now_ns=item.log_ns)
            payload = string_to_cdr(msg.utterance_to_json(u).decode())
        elif role in ("hands", "dialog_state", "config"):
            try:
                payload = string_to_cdr(bytes(payload).decode("utf-8"))
            except UnicodeDecodeError:
                raise msg.MessageError("payload is not UTF-8 text") from None
        elif role == "base_odom" and item.attachment:
            odom_stamp = cdr_stamp_ns(payload)
            body = {"stamp_ns": odom_stamp, "attachment": bytes(item.attachment).decode("utf-8", "replace")}
            self._writer.write(self._conns["attachment"], item.log_ns, string_to_cdr(json.dumps(body)))
        self._writer.write(self._conns[role], item.log_ns, payload)
        self.written += 1

    def _encode(self, kind: str, message: Any) -> list[tuple[str, bytes]]:
        """An in-process driver's message as the bus would carry it: (role, payload) in bus order. A
        camera frame that came as JPEG (a Kinect's MJPEG) goes as the camera driver's process would send
        it (camera_color_jpeg): with the bag's color jpeg it is never decoded here, nor encoded again."""
        if kind == "camera":
            return msg.camera_parts_to_cdr(message)
        if kind == "hands":
            return [("hands", msg.hands_to_json(message))]
        if kind == "speech":
            return [("speech", msg.utterance_to_json(message))]
        raise msg.MessageError(f"no recording for in-process {kind} messages")


def tap_drivers(drivers: dict[str, Any], recorder: Recorder) -> dict[str, Any]:
    """The service's drivers with the in-process ones (camera, hand tracker, speech) also feeding
    the recorder (``Recorder.offer`` never blocks); drivers fed over the bus are recorded from the bus."""
    return taps.tap_drivers(drivers, camera=lambda frame: recorder.offer("camera", frame),
                            speech=lambda utterance: recorder.offer("speech", utterance),
                            hands=lambda obs: recorder.offer("hands", obs))
