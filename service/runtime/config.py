"""The TOML configuration of ``labelbot run --config FILE`` / ``labelbot driver KIND --config FILE``.

``load_config(path)`` (or ``parse_config(dict)``) validates every key before anything is built and
returns frozen dataclasses with the defaults filled in. A bad value raises :class:`ConfigError`
naming the section and key, e.g. ``[camera] driver: 'kinnect' is not one of k4a, k4a_playback, replay, zenoh, sim``.
Unknown sections and keys are rejected. The packaged ``default_config.toml`` lists every key.
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from labelbot.wire.bus import DEFAULT_PORT, ZenohConfig  # noqa: F401 (DEFAULT_PORT is part of the config's API)
from labelbot.wire.endpoints import Endpoint, EndpointError, is_loopback, parse_endpoint
from labelbot.wire.keys import DEFAULT_ROBOT, ROLES, KeyExprError, Keys, check_key

DEFAULT_CONFIG_FILE = pathlib.Path(__file__).with_name("default_config.toml")


class ConfigError(ValueError):
    """A configuration value is wrong; the message names ``[section] key`` and what is allowed."""


@dataclass(frozen=True)
class RobotConfig:
    name: str = DEFAULT_ROBOT


@dataclass(frozen=True)
class CameraConfig:
    driver: str = "zenoh"             # the default needs no extra: k4a needs the kinect extra and the SDK
    options: Mapping[str, Any] = field(default_factory=dict)
    # pose of the color optical frame in the frame SLAM reports (4x4 rows); empty = the ROS
    # camera_link -> optical rotation (x forward, y left, z up -> x right, y down, z forward)
    T_camerabase_camera: list = field(default_factory=list)
    up_from: str = "slam"             # gravity for upright boxes: slam | tilt | imu (the camera's own) | camera_y
    tilt_deg: float = 0.0             # with up_from = "tilt": camera pitched down by this much


@dataclass(frozen=True)
class HandsConfig:
    driver: str = "mediapipe"
    model_path: str | None = None       # None = the model installed with labelbot
    mirrored: bool = False
    split: bool = True                  # one one-hand tracker per image half, in parallel (2+ cores)
    gate: bool = True                   # the model's rate per dialog state (drivers/hands_rate.py)
    full_rate_states: tuple[str, ...] = ()   # every frame, whatever the hands show
    low_rate_hz: float = 3.0            # the states that take no hand command (scan, save, done, ...)
    # the states that take hand commands: this rate until a frame shows a command's start ...
    watch_rate_hz: Mapping[str, float] = field(default_factory=lambda: {
        "idle": 3.0, "name": 3.0, "clash": 10.0, "P0": 10.0, "P1": 10.0, "P2": 10.0, "P3": 10.0,
        "Aux1": 10.0, "Aux2": 10.0, "validate": 3.0, "ready": 3.0})
    wake_on: str = "command"            # ... what starts it: command (the state's gesture with the left fist) | hand
    awake_rate_hz: float = 15.0         # ... then this rate (0 = every frame) ...
    wake_s: float = 0.5                 # ... until this long after the last frame that showed it
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SpeechConfig:
    driver: str = "pocketsphinx"
    vocabulary: str | None = None       # a vocabulary TOML; None = the packaged default
    language: str = "en-US"
    azure_key_env: str = "AZURE_SPEECH_KEY"
    azure_region_env: str = "AZURE_SPEECH_REGION"
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SlamConfig:
    driver: str = "zenoh"
    stale_after_s: float = 1.0
    msgtype: str = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class BaseConfig:
    driver: str = "zenoh"
    halt_speed_mps: float = 0.01
    halt_angular_radps: float = 0.02
    settle_s: float = 0.5


@dataclass(frozen=True)
class GeometryConfig:
    method: str = "default"
    tolerance_deg: float = 3.0
    margin_m: list = field(default_factory=lambda: [0.03, 0.03, 0.02])  # crop margins per object axis
    min_inliers: int = 10             # fingertip samples that must agree for a feature point
    max_spread_m: float = 0.015       # ... within this RMS spread
    refine: bool = True               # refine the box in each view against the object's own points
    final_refit: bool = True          # at the scan's end: refit the box from every view, relabel (a revision)
    contact: str = "finger"           # the touched point: finger (the finger's radius) | centre | beyond


@dataclass(frozen=True)
class ScanConfig:
    plan: str = "around"              # around: stops on a circle around the object; stops: the list below
    count: int = 7                    # around: stops after the labeling spot
    radius_m: float = 1.2             # around: distance of the camera from the object centre
    stops: list = field(default_factory=list)   # stops: [[x_m, y_m, yaw_deg], ...] in the map frame
    save_timeout_s: float = 5.0       # wait this long at a halt for consistent color, depth and pose
    known_count: int = 3              # a scan of known objects: stops around each chosen object (radius_m away)
    clearance_m: float = 0.35         # ... never nearer than this to any known object's footprint
    area_m: list = field(default_factory=list)   # ... and inside [x_min, y_min, x_max, y_max] (map frame; [] = anywhere)
    capture: str = "halts"            # halts: a view per stop (the paper) | continuous: also views on the way
    capture_every_m: float = 0.10     # continuous: a view every this much camera travel ...
    capture_every_deg: float = 5.0    # ... or this much camera rotation since the last view
    capture_speed_mps: float = 0.30   # continuous: the base's speed limit between stops (a drive barely blurs)
    capture_yaw_rate_degps: float = 30.0   # ... and its turn rate limit
    capture_min_sharpness: float = 0.6     # a moving frame's sharpness / the last halt frame's (blur rejection)
    capture_min_quality: float = 0.5       # the SLAM quality (0..1) a moving frame's pose needs
    capture_max_truncation: float = 0.5    # a moving view must show an object with at most this of its 2D box cut off
    capture_min_visible: float = 0.0       # > 0: ... and at least this of its camera-facing surface visible (0: off)


@dataclass(frozen=True)
class DatasetConfig:
    root: str = "~/labelbot-data"
    map: str = "default"              # the SLAM map's id: the object map is per robot and map
    scene_cloud: str = "on_demand"    # the whole scene's cloud per view: on_demand (rebuilt from depth) | ply
    masks: str = "grabcut"            # instance masks per view: grabcut (depth seeds + colour) | depth | off

    @property
    def root_path(self) -> pathlib.Path:
        return pathlib.Path(self.root).expanduser()


@dataclass(frozen=True)
class SyncConfig:
    max_skew_s: float = 0.05
    pose_wait_s: float = 0.3
    max_ahead_s: float = 2.0       # a message stamped further ahead of the service's clock is dropped
    max_behind_s: float = 30.0     # ... and one stamped further behind it


@dataclass(frozen=True)
class ScreenConfig:
    """The robot's screen (``labelbot screen``, docs/screen.md)."""

    host: str = "127.0.0.1"           # loopback = the robot's own kiosk browser only
    port: int = 8470
    remote_access: bool = False       # opt-in: serve beyond this machine (needs tls_cert, tls_key and token)
    token: str | None = None          # shared secret (password) the browser must present; required off loopback
    tls_cert: str | None = None       # PEM certificate chain for HTTPS
    tls_key: str | None = None        # PEM private key for HTTPS
    tts: tuple[str, ...] = ("espeak-ng", "-s", "150")   # speaks each prompt: this command + the text
    mute: bool = False                # true: never speak
    view_width: int = 640             # the camera view is sent at this width (JPEG), pixels
    jpeg_quality: int = 75            # 1..100
    max_fps: float = 15.0             # the camera view is sent at most this often


@dataclass(frozen=True)
class Ros2Config:
    """Native ROS 2 over zenoh, laid out as rmw_zenoh does (docs/ros2.md)."""

    enabled: bool = False
    domain_id: int = 0
    node_name: str = "labelbot"
    namespace: str = "/"
    # inputs, relayed to the roles of the drivers set to "zenoh" ("" = not subscribed)
    color_topic: str = "/camera/color/image_raw"
    depth_topic: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info_topic: str = "/camera/color/camera_info"
    pose_topic: str = "/rtabmap/localization_pose"
    pose_msgtype: str = "geometry_msgs/msg/PoseWithCovarianceStamped"
    odom_topic: str = "/odom"
    # outputs ("" = not published)
    state_topic: str = "/labelbot/state"
    preview_topic: str = "/labelbot/preview/compressed"
    boxes_topic: str = "/labelbot/boxes"
    boxes_msgtype: str = "visualization_msgs/msg/MarkerArray"
    goal_topic: str = "/goal_pose"


@dataclass(frozen=True)
class FoxgloveConfig:
    """A live Foxglove WebSocket server (docs/foxglove.md)."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765
    max_fps: float = 10.0             # the color image (with its annotations) at most this often
    jpeg_quality: int = 80            # 1..100, of the color image
    cloud_max_fps: float = 2.0        # the scene point cloud at most this often
    cloud_stride: int = 8             # the cloud takes every cloud_stride-th pixel of each row and column


@dataclass(frozen=True)
class RelabelConfig:
    """Relabel finished sessions from a corrected SLAM trajectory (docs/dataset.md, Relabel)."""

    live: bool = True                 # subscribe to the slam_trajectory key and relabel in the background
    frame: str = "camerabase"         # the trajectory's poses: camerabase (T_world_camerabase) | camera (optical)
    min_move_m: float = 0.01          # relabel a session when a view's pose moves more than this ...
    min_turn_deg: float = 0.5         # ... or turns more than this


@dataclass(frozen=True)
class RecordConfig:
    """Recording a session as a rosbag2 in MCAP (docs/record.md)."""

    enabled: bool = False             # true: record (`labelbot run --record` too)
    path: str | None = None           # the bag's folder (must not exist); None = <dataset root>/recordings/<UTC time>
    low_rate_hz: float = 2.0          # color + depth outside the full-rate states (and while the base moves)
    # dialog states in which every frame is recorded (in scan also while the base stands still)
    full_rate_states: tuple[str, ...] = ("P0", "P1", "P2", "P3", "Aux1", "Aux2", "validate", "rejected",
                                         "ready", "save")
    color_format: str = "jpeg"        # color as sensor_msgs/CompressedImage: jpeg | png (lossless)
    jpeg_quality: int = 90            # 1..100
    compression: str = "zstd"         # MCAP chunk compression: zstd | none
    queue_mb: int = 512               # the recorder's queue; a message that does not fit is dropped and counted


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = RobotConfig()
    zenoh: ZenohConfig = ZenohConfig()
    keys: Mapping[str, str] = field(default_factory=dict)
    camera: CameraConfig = CameraConfig()
    hands: HandsConfig = HandsConfig()
    speech: SpeechConfig = SpeechConfig()
    slam: SlamConfig = SlamConfig()
    base: BaseConfig = BaseConfig()
    dialog: Mapping[str, Any] = field(default_factory=dict)  # passed to the dialog's DialogConfig.from_dict
    geometry: GeometryConfig = GeometryConfig()
    scan: ScanConfig = ScanConfig()
    dataset: DatasetConfig = DatasetConfig()
    sync: SyncConfig = SyncConfig()
    screen: ScreenConfig = ScreenConfig()
    ros2: Ros2Config = Ros2Config()
    foxglove: FoxgloveConfig = FoxgloveConfig()
    relabel: RelabelConfig = RelabelConfig()
    record: RecordConfig = RecordConfig()
    source: str | None = None           # the file it was read from

    def key_map(self) -> Keys:
        return Keys(self.robot.name, self.keys)


# --- validation ----------------------------------------------------------------------------------

CHOICES: dict[tuple[str, str], tuple[str, ...]] = {
    ("camera", "driver"): ("k4a", "k4a_playback", "replay", "zenoh", "sim"),
    ("hands", "driver"): ("mediapipe", "zenoh", "sim"),
    ("hands", "wake_on"): ("command", "hand"),
    ("zenoh", "shared_memory"): ("auto", "on", "off"),
    ("speech", "driver"): ("pocketsphinx", "azure", "typed", "zenoh", "sim"),
    ("slam", "driver"): ("zenoh", "sim"),
    ("slam", "msgtype"): ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    ("base", "driver"): ("zenoh", "sim", "none"),
    ("geometry", "method"): ("default", "paper"),
    ("geometry", "contact"): ("finger", "centre", "beyond"),
    ("dataset", "scene_cloud"): ("on_demand", "ply"),
    ("dataset", "masks"): ("grabcut", "depth", "off"),
    ("camera", "up_from"): ("slam", "tilt", "imu", "camera_y"),
    ("scan", "plan"): ("around", "stops"),
    ("scan", "capture"): ("halts", "continuous"),
    ("ros2", "pose_msgtype"): ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    ("ros2", "boxes_msgtype"): ("visualization_msgs/msg/MarkerArray", "vision_msgs/msg/Detection3DArray"),
    ("relabel", "frame"): ("camerabase", "camera"),
    ("record", "color_format"): ("jpeg", "png"),
    ("record", "compression"): ("zstd", "none"),
}
# values that must be > 0 (the rest of the numbers must be >= 0)
POSITIVE = {("zenoh", "port"), ("hands", "low_rate_hz"), ("slam", "stale_after_s"),
            ("geometry", "tolerance_deg"),
            ("geometry", "min_inliers"), ("geometry", "max_spread_m"), ("scan", "radius_m"),
            ("scan", "save_timeout_s"), ("sync", "max_skew_s"), ("screen", "port"), ("screen", "view_width"),
            ("screen", "jpeg_quality"), ("screen", "max_fps"), ("foxglove", "port"), ("foxglove", "max_fps"),
            ("sync", "max_ahead_s"), ("sync", "max_behind_s"), ("scan", "known_count"), ("foxglove", "jpeg_quality"),
            ("foxglove", "cloud_max_fps"), ("foxglove", "cloud_stride"),
            ("record", "low_rate_hz"), ("record", "jpeg_quality"), ("record", "queue_mb"),
            ("scan", "capture_every_m"), ("scan", "capture_every_deg"), ("scan", "capture_speed_mps"),
            ("scan", "capture_yaw_rate_degps")}
# list-valued keys: (shape description, checker)
LISTS = {
    ("camera", "T_camerabase_camera"): "a 4x4 matrix as 4 rows of 4 numbers (or empty)",
    ("geometry", "margin_m"): "3 numbers >= 0 (length, width, height margins)",
    ("scan", "stops"): "a list of [x_m, y_m, yaw_deg]",
    ("scan", "area_m"): "empty, or [x_min, y_min, x_max, y_max] in the map frame (min < max)",
}
SECTIONS = {"robot": RobotConfig, "zenoh": ZenohConfig, "camera": CameraConfig, "hands": HandsConfig,
            "speech": SpeechConfig, "slam": SlamConfig, "base": BaseConfig, "geometry": GeometryConfig,
            "scan": ScanConfig, "dataset": DatasetConfig, "sync": SyncConfig, "screen": ScreenConfig,
            "ros2": Ros2Config, "foxglove": FoxgloveConfig, "relabel": RelabelConfig,
            "record": RecordConfig}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_list(section: str, key: str, value: Any) -> list:
    where = f"[{section}] {key}"
    what = LISTS[(section, key)]
    bad = ConfigError(f"{where}: must be {what}, got {value!r}")
    if not isinstance(value, list):
        raise bad
    if key == "T_camerabase_camera":
        if value and (len(value) != 4 or not all(isinstance(r, list) and len(r) == 4 and all(map(_is_number, r))
                                                 for r in value)):
            raise bad
        if value and [float(x) for x in value[3]] != [0.0, 0.0, 0.0, 1.0]:
            raise ConfigError(f"{where}: the last row must be [0, 0, 0, 1]")
    elif key == "margin_m":
        if len(value) != 3 or not all(_is_number(v) and v >= 0 for v in value):
            raise bad
    elif key == "stops":
        if not all(isinstance(s, list) and len(s) == 3 and all(map(_is_number, s)) for s in value):
            raise bad
    elif key == "area_m":
        if value and (len(value) != 4 or not all(map(_is_number, value)) or not (
                value[0] < value[2] and value[1] < value[3])):
            raise bad
    return [list(map(float, v)) if isinstance(v, list) else float(v) for v in value]


def _type_name(t) -> str:
    return {str: "a string", int: "an integer", float: "a number", bool: "true or false",
            tuple: "a list of strings", dict: "a table"}.get(t, str(t))


def _check_value(section: str, key: str, value: Any, default: Any, annotation: str) -> Any:
    where = f"[{section}] {key}"
    if annotation.startswith("tuple"):
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: must be a list of strings, got {value!r}")
        return tuple(value)
    if annotation == "list":
        return _check_list(section, key, value)
    if annotation.startswith("Mapping"):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: must be a table, got {value!r}")
        return dict(value)
    if annotation.startswith("str"):
        if not isinstance(value, str) or (value == "" and "None" not in annotation):
            raise ConfigError(f"{where}: must be a non-empty string, got {value!r}")
        choices = CHOICES.get((section, key))
        if choices and value not in choices:
            raise ConfigError(f"{where}: {value!r} is not one of {', '.join(choices)}")
        return value
    if annotation == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if annotation in ("int", "float"):
        ok_types = (int,) if annotation == "int" else (int, float)
        if isinstance(value, bool) or not isinstance(value, ok_types) or not math.isfinite(value):
            raise ConfigError(f"{where}: must be {_type_name(int if annotation == 'int' else float)}, got {value!r}")
        if (section, key) in POSITIVE and value <= 0:
            raise ConfigError(f"{where}: must be > 0, got {value!r}")
        if value < 0:
            raise ConfigError(f"{where}: must be >= 0, got {value!r}")
        return float(value) if annotation == "float" else int(value)
    raise AssertionError(f"no rule for {where} ({annotation})")


def _section(name: str, raw: Any):
    cls = SECTIONS[name]
    if not isinstance(raw, dict):
        raise ConfigError(f"[{name}]: must be a table, got {raw!r}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"[{name}] {unknown[0]}: unknown key; known keys are {', '.join(known)}")
    values = {k: _check_value(name, k, v, None, str(known[k].type)) for k, v in raw.items()}
    return cls(**values)


# --- zenoh endpoints and remote access (docs/remote-access.md) ----------------------------------

# what a zenoh JSON5 file must set before labelbot listens or connects beyond loopback
_TLS = "transport/link/tls"
_TLS_FILES = {"root CA": ("root_ca_certificate",),
              "listen": ("listen_certificate", "listen_private_key"),
              "connect": ("connect_certificate", "connect_private_key")}


def _endpoints(key: str, endpoints: tuple[str, ...]) -> list[Endpoint]:
    out = []
    for text in endpoints:
        try:
            out.append(parse_endpoint(text))
        except EndpointError as exc:
            raise ConfigError(f"[zenoh] {key}: {exc}") from None
    return out


def _zenoh_json(conf: Any, path: str) -> Any:
    return json.loads(conf.get_json(path))


def _load_zenoh_file(config_file: str) -> Any:
    import zenoh
    path = pathlib.Path(config_file).expanduser()
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        why = str(exc).split(" at /", 1)[0].strip()     # zenoh appends its source location
        raise ConfigError(f"[zenoh] config_file: {config_file!r} is not a usable zenoh configuration: {why}") from None


def _check_secure_file(z: ZenohConfig, conf: Any, need: tuple[str, ...], why: str) -> None:
    """Raises ConfigError unless ``conf`` has mutual TLS (CA and the certificate+key of ``need``) and a
    deny-by-default access control."""
    where = f"[zenoh] config_file: {z.config_file!r} (needed because {why})"
    if _zenoh_json(conf, f"{_TLS}/enable_mtls") is not True:
        raise ConfigError(f"{where} does not enable mutual TLS: set {_TLS}/enable_mtls = true")
    for part in ("root CA", *need):
        for name in _TLS_FILES[part]:
            value = _zenoh_json(conf, f"{_TLS}/{name}")
            if value is None and _zenoh_json(conf, f"{_TLS}/{name}_base64") is None:
                raise ConfigError(f"{where} has no {_TLS}/{name} (the {part} certificate/key of mutual TLS)")
            if value is not None and not pathlib.Path(str(value)).expanduser().is_file():
                raise ConfigError(f"{where}: {_TLS}/{name} {value!r} does not exist")
    if _zenoh_json(conf, "access_control/enabled") is not True:
        raise ConfigError(f"{where} does not enable access control: set access_control/enabled = true "
                          "with rules for operators and viewers")
    if _zenoh_json(conf, "access_control/default_permission") != "deny":
        raise ConfigError(f"{where}: access_control/default_permission must be \"deny\" (allow what each "
                          "subject may do, nothing else)")


def check_zenoh(z: ZenohConfig, listen: tuple[str, ...] | None = None,
                connect: tuple[str, ...] | None = None) -> None:
    """The remote-access rule for every listen and connect endpoint (``None`` = the configured ones).

    Loopback endpoints are always allowed. Anything else needs ``remote_access = true``, a TLS
    protocol (tls, quic) and ``config_file`` with mutual TLS and deny-by-default access control.
    Raises :class:`ConfigError` naming the key and what is missing.
    """
    listen_eps = _endpoints("listen", z.listen_endpoints if listen is None else listen)
    connect_eps = _endpoints("connect", z.connect if connect is None else connect)
    for ep in connect_eps:
        if ep.port == 0:
            raise ConfigError(f"[zenoh] connect: {ep.text!r}: port 0 cannot be connected to")
    conf = _load_zenoh_file(z.config_file) if z.config_file is not None else None
    beyond = [("listen", ep) for ep in listen_eps if not ep.is_loopback]
    beyond += [("connect", ep) for ep in connect_eps if not ep.is_loopback]
    for key, ep in beyond:
        if not z.remote_access:
            raise ConfigError(f"[zenoh] {key}: {ep.text!r} is not a loopback address; reaching beyond this "
                              "machine needs remote_access = true (see docs/remote-access.md)")
        if not ep.is_tls:
            raise ConfigError(f"[zenoh] {key}: {ep.text!r} is not loopback and not TLS; beyond this machine "
                              "use tls/ or quic/ with mutual TLS (see docs/remote-access.md)")
        if conf is None:
            raise ConfigError(f"[zenoh] config_file: missing; {key} {ep.text!r} goes beyond this machine and "
                              "needs a zenoh JSON5 file with mutual TLS and access control")
        _check_secure_file(z, conf, (key,), f"[zenoh] {key} has {ep.text!r}")


def parse_config(raw: Mapping[str, Any], source: str | None = None) -> Config:
    """Validates a parsed TOML document (a dict) and builds the Config."""
    if not isinstance(raw, Mapping):
        raise ConfigError("the configuration must be a TOML table")
    allowed = set(SECTIONS) | {"keys", "dialog"}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ConfigError(f"[{unknown[0]}]: unknown section; sections are {', '.join(sorted(allowed))}")
    built: dict[str, Any] = {name: _section(name, raw[name]) for name in SECTIONS if name in raw}
    if "hands" in built:    # a [hands.watch_rate_hz] given sets those states' rates; the others keep theirs
        h = built["hands"]
        built["hands"] = dataclasses.replace(h, watch_rate_hz={**HandsConfig().watch_rate_hz, **h.watch_rate_hz})

    keys = raw.get("keys", {})
    if not isinstance(keys, dict):
        raise ConfigError(f"[keys]: must be a table of role = \"key\", got {keys!r}")
    for role, key in keys.items():
        if role not in ROLES:
            raise ConfigError(f"[keys] {role}: unknown role; roles are {', '.join(ROLES)}")
        try:
            check_key(key, "key")
        except KeyExprError as exc:
            raise ConfigError(f"[keys] {role}: {exc}") from None
    dialog = raw.get("dialog", {})
    if not isinstance(dialog, dict):
        raise ConfigError(f"[dialog]: must be a table, got {dialog!r}")

    cfg = Config(**built, keys=dict(keys), dialog=dict(dialog), source=source)
    try:
        Keys(cfg.robot.name, cfg.keys)
    except KeyExprError as exc:
        raise ConfigError(f"[robot] name: {exc}") from None
    z = cfg.zenoh
    if z.port > 65535:
        raise ConfigError(f"[zenoh] port: {z.port} is not a TCP port (1..65535)")
    if z.config_file is not None and not pathlib.Path(z.config_file).expanduser().is_file():
        raise ConfigError(f"[zenoh] config_file: {z.config_file!r} does not exist")
    check_zenoh(z)
    _check_hands(cfg)
    _check_screen(cfg.screen)
    _check_ros2(cfg.ros2)
    _check_record(cfg)
    f = cfg.foxglove
    if f.port > 65535:
        raise ConfigError(f"[foxglove] port: {f.port} is not a TCP port (1..65535)")
    if f.jpeg_quality > 100:
        raise ConfigError(f"[foxglove] jpeg_quality: must be 1..100, got {f.jpeg_quality}")
    if f.enabled and not _loopback_host(f.host):
        raise ConfigError(f"[foxglove] host: {f.host!r} is not a loopback address; the Foxglove server has no "
                          "authentication, reach it through an SSH tunnel (docs/foxglove.md)")
    return cfg


def _check_ros2(r: Ros2Config) -> None:
    from labelbot.wire.rmw_zenoh import Ros2Error, check_topic
    if not 0 <= r.domain_id <= 232:
        raise ConfigError(f"[ros2] domain_id: must be 0..232, got {r.domain_id}")
    if not r.node_name or set(r.node_name) & set("/*$#?%, "):
        raise ConfigError(f"[ros2] node_name: one plain word, got {r.node_name!r}")
    if not r.namespace.startswith("/") or (r.namespace != "/" and (r.namespace.endswith("/") or "//" in r.namespace)):
        raise ConfigError(f"[ros2] namespace: / or /a/b, got {r.namespace!r}")
    for key in ("color_topic", "depth_topic", "camera_info_topic", "pose_topic", "odom_topic", "state_topic",
                "preview_topic", "boxes_topic", "goal_topic"):
        value = getattr(r, key)
        if value:
            try:
                check_topic(value)
            except Ros2Error as exc:
                raise ConfigError(f"[ros2] {key}: {exc}") from None


def _check_states(section: str, key: str, states: tuple[str, ...]) -> None:
    """Every name in ``[section] key`` is a dialog state."""
    from labelbot.dialogs.machine import STATE_NAMES
    bad = [state for state in states if state not in STATE_NAMES]
    if bad:
        raise ConfigError(f"[{section}] {key}: {bad[0]!r} is not a dialog state; states are {', '.join(STATE_NAMES)}")


def _check_low_rate(section: str, rate_hz: float, cfg: Config, what: str, key: str = "low_rate_hz") -> None:
    """Inputs go stale (and the dialog pauses) after ``[slam] stale_after_s`` without one: two frames at
    ``[section] key`` must fit in it."""
    if 2.0 / rate_hz > cfg.slam.stale_after_s:
        raise ConfigError(f"[{section}] {key}: {rate_hz:g} Hz is too low; {what} go stale after "
                          f"[slam] stale_after_s = {cfg.slam.stale_after_s:g} s, so at least "
                          f"{2.0 / cfg.slam.stale_after_s:g} Hz is needed")


def _check_hands(cfg: Config) -> None:
    h = cfg.hands
    _check_states("hands", "full_rate_states", h.full_rate_states)
    _check_states("hands", "watch_rate_hz", tuple(h.watch_rate_hz))
    for state, rate in h.watch_rate_hz.items():
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not rate > 0:
            raise ConfigError(f"[hands] watch_rate_hz: {state} must be a rate > 0 Hz, got {rate!r}")
    if h.gate:
        _check_low_rate("hands", h.low_rate_hz, cfg, "hands")
        for state, rate in h.watch_rate_hz.items():
            _check_low_rate("hands", float(rate), cfg, "hands", f"watch_rate_hz.{state}")


def _check_record(cfg: Config) -> None:
    r = cfg.record
    if r.jpeg_quality > 100:
        raise ConfigError(f"[record] jpeg_quality: must be 1..100, got {r.jpeg_quality}")
    _check_states("record", "full_rate_states", r.full_rate_states)
    _check_low_rate("record", r.low_rate_hz, cfg, "the replayed camera's frames would")


def _check_screen(s: ScreenConfig) -> None:
    """The screen's access rules (docs/screen.md): loopback unless opted in, and then HTTPS + a token."""
    if s.port > 65535:
        raise ConfigError(f"[screen] port: {s.port} is not a TCP port (1..65535)")
    if s.jpeg_quality > 100:
        raise ConfigError(f"[screen] jpeg_quality: must be 1..100, got {s.jpeg_quality}")
    if (s.tls_cert is None) != (s.tls_key is None):
        missing = "tls_key" if s.tls_key is None else "tls_cert"
        raise ConfigError(f"[screen] {missing}: HTTPS needs both tls_cert and tls_key")
    for key in ("tls_cert", "tls_key"):
        value = getattr(s, key)
        if value is not None and not pathlib.Path(value).expanduser().is_file():
            raise ConfigError(f"[screen] {key}: {value!r} does not exist")
    if s.token is not None and len(s.token) < 12:
        raise ConfigError("[screen] token: must be at least 12 characters")
    host = f"[{s.host}]" if ":" in s.host and not s.host.startswith("[") else s.host
    if not is_loopback(f"tcp/{host}:1"):
        if not s.remote_access:
            raise ConfigError(f"[screen] host: {s.host!r} is not a loopback address; serving the screen beyond "
                              "this machine needs remote_access = true (see docs/screen.md)")
        if s.tls_cert is None:
            raise ConfigError("[screen] tls_cert: serving the screen beyond this machine needs HTTPS "
                              "(tls_cert and tls_key)")
        if s.token is None:
            raise ConfigError("[screen] token: serving the screen beyond this machine needs a token")


def load_config(path: str | pathlib.Path | None = None) -> Config:
    """Reads and validates a TOML config file; ``None`` gives all defaults."""
    if path is None:
        return parse_config({}, None)
    p = pathlib.Path(path).expanduser()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    try:
        return parse_config(raw, str(p))
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def _loopback_host(host: str) -> bool:
    import ipaddress
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
