"""Every key of the configuration, declared once: its name, type, default, allowed values or range and
the sentence that documents it (:func:`labelbot.wire.setting.setting`).

The sections are frozen dataclasses, so a validated :class:`Config` can be read from every thread.
``loader.py`` validates a TOML file against these declarations; ``render.py`` writes the packaged
``default_config.toml`` and the docs' table (docs/configuration.md) from them, and tests check both
are current. Two sections are declared where their code lives: ``[zenoh]`` (``labelbot.wire.bus.ZenohConfig``)
and ``[dialog]`` (``labelbot.dialogs.config.DialogConfig``).
"""
from __future__ import annotations

import pathlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from labelbot.dialogs.config import DialogConfig
from labelbot.dialogs.flow import POINT_NAMES, TOUCH_STATES
from labelbot.wire.bus import ZenohConfig
from labelbot.wire.keys import DEFAULT_ROBOT, Keys
from labelbot.wire.setting import setting

POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped")


@dataclass(frozen=True)
class RobotConfig:
    """Who this robot is on the bus."""

    name: str = setting(DEFAULT_ROBOT, "zenoh keys live under labelbot/<name>/")


@dataclass(frozen=True)
class CameraConfig:
    """The RGB-D camera and how it is mounted."""

    driver: str = setting("zenoh", "zenoh (published by `labelbot driver camera`) | k4a (Azure Kinect, setup.sh "
                          "--kinect) | k4a_playback (a k4arecorder .mkv through the Kinect's SDK, setup.sh --kinect) "
                          "| replay | sim", choices=("k4a", "k4a_playback", "replay", "zenoh", "sim"))
    up_from: str = setting("slam", "gravity for upright boxes: slam (map z) | tilt | imu (the camera's own "
                           "accelerometer: a Kinect's, live or recorded; the camera's -y without one) | camera_y",
                           choices=("slam", "tilt", "imu", "camera_y"))
    tilt_deg: float = setting(0.0, "with up_from = \"tilt\": the camera is pitched down by this much",
                              low=-90.0, high=90.0)
    T_camerabase_camera: list = setting(
        factory=list, doc="the color optical frame in the frame SLAM reports, 4 rows; [] = the ROS camera_link "
        "convention (x forward, y left, z up -> x right, y down, z forward)",
        shape="a 4x4 rigid transform as 4 rows of 4 numbers (a rotation and a translation in metres; or empty)")
    options: Mapping[str, Any] = setting(
        factory=dict, doc="passed to the camera driver; unknown options are rejected. k4a: device_id = 0, "
        "get_timeout_ms = 500, fps = 30 (5 | 15 | 30), color_format = \"mjpg\" (the device's JPEG, decoded only "
        "where read) | \"bgra\" (the SDK decodes every frame). k4a_playback: path = \"recording.mkv\" (required), "
        "rate = \"recording\" (its own timing) | \"fast\" (as fast as the service takes frames), loop = false, "
        "registration = \"auto\" (the SDK's where it works, else the CPU's) | \"sdk\" | \"cpu\", restamp = false "
        "(host-clock stamps when sent), progress = true (a bar on a terminal). replay: folder = \"recording\" (required), "
        "rate_hz = 10.0, loop = true, depth_scale = 1000.0, restamp = true (stamp frames with the host clock "
        "when sent: a live service needs this)")


def _watch_rates() -> dict[str, float]:
    return {"idle": 3.0, "name": 3.0, "clash": 10.0, "P0": 10.0, "P1": 10.0, "P2": 10.0, "P3": 10.0,
            "Aux1": 10.0, "Aux2": 10.0, "validate": 3.0, "ready": 3.0, "touch": 10.0, "proposing": 3.0,
            "proposal": 10.0, "more": 10.0}


@dataclass(frozen=True)
class HandsConfig:
    """The hand tracker and its rate per dialog state (docs/hands.md)."""

    driver: str = setting("mediapipe", "mediapipe | zenoh | sim", choices=("mediapipe", "zenoh", "sim"))
    model_path: str | None = setting(None, "the hand model; unset = the model installed with labelbot",
                                     example='"hand_landmarker.task"')
    mirrored: bool = setting(False, "true when the camera image is mirrored (selfie view)")
    split: bool = setting(True, "two hands at camera rate on 2 cores: a one-hand tracker per image part, in parallel")
    gate: bool = setting(True, "the hand model's rate per dialog state (docs/hands.md \"The model's rate\")")
    full_rate_states: tuple[str, ...] = setting((), "dialog states with every frame, whatever the hands show")
    low_rate_hz: float = setting(3.0, "the states that take no hand command (scan, save, done, ...); at least "
                                 "2 / [slam] stale_after_s keeps hands fresh", low=0.0, low_open=True, high=120.0)
    wake_on: str = setting("command", "what raises the rate: command (the state's right-hand gesture with the "
                           "left fist) | hand (any hand)", choices=("command", "hand"))
    awake_rate_hz: float = setting(15.0, "once a frame shows it: this rate (0 = every frame; 15 Hz: the pointing "
                                   "peak 1.51 -> 0.93 cores, docs/benchmarks.md) ...", low=0.0, high=120.0)
    wake_s: float = setting(0.5, "... until this long after the last frame that showed it", low=0.0, high=60.0)
    watch_rate_hz: Mapping[str, float] = setting(
        factory=_watch_rates, doc="the states that take hand commands: the rate until a frame shows one's start "
        "(a state given here sets its rate; the others keep theirs)")
    options: Mapping[str, Any] = setting(factory=dict, doc="passed to the hand tracker")


@dataclass(frozen=True)
class SpeechConfig:
    """The spoken label (docs/speech.md)."""

    driver: str = setting("pocketsphinx", "pocketsphinx | azure | typed | zenoh | sim",
                          choices=("pocketsphinx", "azure", "typed", "zenoh", "sim"))
    vocabulary: str | None = setting(None, "a vocabulary TOML; unset = the packaged vocabulary",
                                     example='"my-vocabulary.toml"')
    language: str = setting("en-US", "the recogniser's language")
    azure_key_env: str = setting("AZURE_SPEECH_KEY", "names of the environment variables holding the Azure secrets")
    azure_region_env: str = setting("AZURE_SPEECH_REGION", "... key, then region")
    options: Mapping[str, Any] = setting(factory=dict, doc="passed to the speech driver")


@dataclass(frozen=True)
class SlamConfig:
    """The SLAM pose."""

    driver: str = setting("zenoh", "zenoh | sim", choices=("zenoh", "sim"))
    stale_after_s: float = setting(1.0, "no pose for this long = SLAM stale", low=0.0, low_open=True, high=60.0)
    msgtype: str = setting("geometry_msgs/msg/PoseStamped", "the pose's ROS type", choices=POSE_TYPES)


@dataclass(frozen=True)
class BaseConfig:
    """The mobile base and its halt rule."""

    driver: str = setting("zenoh", "zenoh | sim | none", choices=("zenoh", "sim", "none"))
    halt_speed_mps: float = setting(0.01, "halted = slower than both thresholds ...", low=0.0, high=1.0)
    halt_angular_radps: float = setting(0.02, "... (angular) ...", low=0.0, high=2.0)
    settle_s: float = setting(0.5, "... for this long", low=0.0, high=30.0)


@dataclass(frozen=True)
class GeometryConfig:
    """The box fit and its refinement (docs/geometry.md)."""

    method: str = setting("default", "default | paper", choices=("default", "paper"))
    tolerance_deg: float = setting(3.0, "P1->P2 vs Aux1->Aux2 direction check", low=0.0, low_open=True, high=45.0)
    margin_m: list = setting(factory=lambda: [0.03, 0.03, 0.02],
                             doc="crop margins (m) added on each side of length, width, height",
                             shape="3 numbers, each 0..1 (length, width, height margins)")
    min_inliers: int = setting(10, "fingertip samples that must agree for a feature point ...", low=1, high=1000)
    max_spread_m: float = setting(0.015, "... within this RMS spread", low=0.0, low_open=True, high=0.5)
    refine: bool = setting(True, "align the box in each view to the object's own points (SLAM error)")
    final_refit: bool = setting(True, "with refine: when the scan ends, refit the box from every saved view's points "
                                "and relabel the session with it (the scan's labels kept as a revision; "
                                "docs/geometry.md)")
    contact: str = setting("finger", "where the finger touches: finger (front surface + the finger's radius, "
                           "benchmarks/pointing.py) | centre (the depth at the tip, the paper's) | beyond",
                           choices=("finger", "centre", "beyond"))


@dataclass(frozen=True)
class ScanConfig:
    """The scan's stops and what it captures."""

    plan: str = setting("coverage", "coverage: the next-best view on the floor grid ([map]; docs/scan-plan.md) | circle: "
                        "count stops on a circle of radius_m | list: the stops below (\"around\" and \"stops\", the "
                        "old names of circle and list, still read)",
                        choices=("coverage", "circle", "list", "around", "stops"))
    views_max: int = setting(8, "coverage: at most this many stops after the labeling spot (the view budget)", low=1,
                             high=64)
    coverage_target: float = setting(0.9, "coverage: a face is covered with this share of its area seen ...", low=0.1,
                                     high=1.0)
    max_incidence_deg: float = setting(60.0, "... by a view within this angle of its normal", low=10.0, high=89.0)
    max_distance_m: float = setting(2.0, "coverage: a stop's camera at most this far from the object's centre (a face "
                                    "seen from 0.3 m farther does not count: its labels are seldom refined)",
                                    low=0.5, high=10.0)
    stop_cost_m: float = setting(0.5, "coverage: a halt costs as much as driving this far (fewer, better stops)",
                                 low=0.0, high=10.0)
    count: int = setting(7, "circle: stops after the labeling spot", low=0, high=64)
    radius_m: float = setting(1.2, "circle: camera distance from the object centre", low=0.0, low_open=True,
                              high=10.0)
    stops: list = setting(factory=list, doc="list: [[x_m, y_m, yaw_deg], ...] in the map frame",
                          shape="a list of at most 64 [x_m, y_m, yaw_deg]")
    save_timeout_s: float = setting(5.0, "wait this long at a halt for time-consistent color, depth and pose",
                                    low=0.0, low_open=True, high=120.0)
    known_count: int = setting(3, "a scan of known objects (ctl scan / thumb up in idle) with plan circle or list: "
                               "stops around each object (coverage plans them all at once)", low=1, high=32)
    clearance_m: float = setting(0.35, "... no stop nearer than this to any known object's footprint (robot radius "
                                 "+ margin)", low=0.0, high=5.0)
    area_m: list = setting(factory=list, doc="... and stops inside [x_min, y_min, x_max, y_max] of the map, less the "
                           "clearance ([] = anywhere)",
                           shape="empty, or [x_min, y_min, x_max, y_max] in the map frame (min < max)")
    @property
    def plan_kind(self) -> str:
        """``plan`` with the old names read as the new ones: coverage | circle | list."""
        return {"around": "circle", "stops": "list"}.get(self.plan, self.plan)

    capture: str = setting("halts", "halts: one view per stop (the paper) | continuous: also views while driving "
                           "slowly between stops", choices=("halts", "continuous"))
    capture_every_m: float = setting(0.10, "continuous: a view every this much camera travel ...", low=0.0,
                                     low_open=True, high=10.0)
    capture_every_deg: float = setting(5.0, "... or this much camera rotation since the last view", low=0.0,
                                       low_open=True, high=360.0)
    capture_speed_mps: float = setting(0.30, "continuous: the base's speed limit between stops (a drive barely "
                                       "blurs; turns do)", low=0.0, low_open=True, high=2.0)
    capture_yaw_rate_degps: float = setting(30.0, "... and its turn rate limit", low=0.0, low_open=True, high=360.0)
    capture_min_sharpness: float = setting(0.6, "a moving frame's sharpness / the last halt frame's (below: rejected "
                                           "as blurred)", low=0.0, high=1.0)
    capture_min_quality: float = setting(0.5, "the SLAM quality (0..1) a moving frame's pose needs", low=0.0,
                                         high=1.0)
    capture_max_truncation: float = setting(0.5, "a moving view must show an object with at most this fraction of "
                                            "its 2D box cut off", low=0.0, high=1.0)
    capture_min_visible: float = setting(0.0, "> 0: ... and at least this fraction of its camera-facing surface "
                                         "visible in the depth (0: off; judged with the SLAM pose before "
                                         "refinement: 0.8 rejected most in-view frames)", low=0.0, high=1.0)


@dataclass(frozen=True)
class MapConfig:
    """The floor grid the scan plans on (docs/scan-plan.md): the camera's depth placed by its SLAM poses, merged with
    the robot's own map where one is published."""

    use_published: bool = setting(True, "merge the robot's own map (key map: a map server's /map or Nav2's "
                                  "/global_costmap/costmap, nav_msgs/OccupancyGrid) when one is published")
    stale_after_s: float = setting(0.0, "a published map not updated for this long is stale: not used, and said (0: "
                                   "never stale, a map server's latched map; a costmap: e.g. 5)", low=0.0, high=86400.0)
    free_max: int = setting(25, "published cells of 0 .. this are free floor", low=0, high=100)
    occupied_min: int = setting(65, "published cells of this .. 100 are obstacles (a costmap's 99 inscribed and 100 "
                                "lethal too)", low=1, high=100)
    resolution_m: float = setting(0.05, "the grid's cell size", low=0.01, high=0.5)
    size_m: float = setting(30.0, "the grid covers this square of the map, centred where the service had its first "
                            "pose", low=2.0, high=200.0)
    robot_radius_m: float = setting(0.25, "the robot's footprint (a disk): no stop nearer than this to an obstacle, "
                                    "the grid inflated by it", low=0.05, high=2.0)
    robot_height_m: float = setting(1.2, "depth points between the floor and this height are obstacles", low=0.1,
                                    high=5.0)
    floor_tolerance_m: float = setting(0.06, "depth points within this of the floor (map z = 0) are floor", low=0.005,
                                       high=0.5)
    max_range_m: float = setting(3.0, "depth farther than this is not put in the grid", low=0.5, high=20.0)
    integrate_hz: float = setting(2.0, "frames with a SLAM pose put in the grid per second", low=0.0, low_open=True,
                                  high=30.0)
    publish_hz: float = setting(0.5, "the grid is published (key floor_grid) at most this often while it changes",
                                low=0.0, low_open=True, high=10.0)

    def validate(self) -> "MapConfig":
        if self.free_max >= self.occupied_min:
            raise ValueError(f"free_max ({self.free_max}) must be below occupied_min ({self.occupied_min})")
        return self


@dataclass(frozen=True)
class DatasetConfig:
    """Where the dataset goes and what each view holds (docs/dataset.md)."""

    root: str = setting("~/labelbot-data", "the folder of every session and the object maps")
    map: str = setting("default", "the SLAM map's id: objects-<robot>-<map>.json under root holds its known objects")
    scene_cloud: str = setting("on_demand", "each view's whole-scene cloud: on_demand (it is depth + color + "
                               "intrinsics; `labelbot export --format ply` writes it) | ply (scene.ply in every "
                               "view, 11 MB)", choices=("on_demand", "ply"))
    masks: str = setting("grabcut", "instance masks (instances.png + an RLE per object in labels.json): grabcut "
                         "(depth points in the box refined with colour) | depth (the depth points only) | off",
                         choices=("grabcut", "depth", "off"))
    complete: bool = setting(True, "keep every finished session of this robot and map in line with the object map, "
                             "in the background: an object taught later is labeled in the earlier views that show "
                             "it, a removed or renamed one follows (each a revision; docs/dataset.md)")

    @property
    def root_path(self) -> pathlib.Path:
        return pathlib.Path(self.root).expanduser()


@dataclass(frozen=True)
class SyncConfig:
    """Time: how far stamps may be apart, ahead or behind."""

    max_skew_s: float = setting(0.05, "largest stamp difference between color, depth and SLAM pose", low=0.0,
                                low_open=True, high=1.0)
    pose_wait_s: float = setting(0.3, "at a halt, wait up to this long (SLAM latency) for a pose after the captured "
                                 "frame", low=0.0, high=10.0)
    max_ahead_s: float = setting(2.0, "a driver message stamped further ahead of the service's clock is dropped "
                                 "(counted in status)", low=0.0, low_open=True, high=3600.0)
    max_behind_s: float = setting(30.0, "... and one stamped further behind it; staleness is judged on arrival time",
                                  low=0.0, low_open=True, high=86400.0)


@dataclass(frozen=True)
class ScreenConfig:
    """The robot's screen (``labelbot screen``, docs/screen.md)."""

    host: str = setting("127.0.0.1", "loopback: the robot's own kiosk browser; other hosts need remote_access")
    port: int = setting(8470, "http(s)://<host>:<port>/", low=1, high=65535)
    remote_access: bool = setting(False, "opt-in: serve beyond this machine (then a token is required, and "
                                  "tls_cert and tls_key beyond loopback)")
    token: str | None = setting(None, "the password a browser must give; required with remote_access (12 "
                                "characters or more)", example='"a long shared secret"')
    server_names: tuple[str, ...] = setting((), "with remote_access: the host names the page may be asked by "
                                            "(a reverse proxy's name); loopback names and IP addresses are always "
                                            "taken, any other Host is refused (DNS rebinding)",
                                            shape="a list of host names")
    tls_cert: str | None = setting(None, "HTTPS certificate chain (PEM)", example='"/etc/labelbot/screen-cert.pem"')
    tls_key: str | None = setting(None, "HTTPS private key (PEM)", example='"/etc/labelbot/screen-key.pem"')
    tts: tuple[str, ...] = setting(("espeak-ng", "-s", "150"), "speaks each prompt: this command with the text "
                                   "appended; [] = silent; [\"azure\"] = Azure's voices (the azure extra, key/region "
                                   "as [speech])")
    mute: bool = setting(False, "true: the robot shows prompts but does not speak them")
    view_width: int = setting(640, "width of the camera view sent to the page (JPEG), pixels", low=64, high=4096)
    jpeg_quality: int = setting(75, "the camera view's JPEG quality", low=1, high=100)
    max_fps: float = setting(15.0, "the camera view is sent at most this often", low=0.0, low_open=True, high=60.0)


def _topic(default: str, doc: str) -> Any:
    return setting(default, doc + " (\"\" = none)", empty_ok=True)


@dataclass(frozen=True)
class Ros2Config:
    """Native ROS 2 over zenoh, laid out as rmw_zenoh does (docs/ros2.md). The inputs are relayed to the role of
    each driver set to "zenoh"."""

    enabled: bool = setting(False, "true: labelbot is a ROS 2 node (`ros2 node list` shows /labelbot)")
    domain_id: int = setting(0, "ROS_DOMAIN_ID of the graph to join", low=0, high=232)
    node_name: str = setting("labelbot", "the node's name (one plain word)")
    namespace: str = setting("/", "the node's namespace: / or /a/b")
    color_topic: str = _topic("/camera/color/image_raw", "input: sensor_msgs/msg/Image (camera)")
    depth_topic: str = _topic("/camera/aligned_depth_to_color/image_raw",
                              "input: sensor_msgs/msg/Image 16UC1, registered to color")
    camera_info_topic: str = _topic("/camera/color/camera_info", "input: sensor_msgs/msg/CameraInfo")
    pose_topic: str = _topic("/rtabmap/localization_pose", "input: the SLAM pose (slam)")
    pose_msgtype: str = setting("geometry_msgs/msg/PoseWithCovarianceStamped", "the pose topic's type",
                                choices=POSE_TYPES)
    odom_topic: str = _topic("/odom", "input: nav_msgs/msg/Odometry (base)")
    state_topic: str = _topic("/labelbot/state", "output: std_msgs/msg/String, the dialog state as JSON")
    preview_topic: str = _topic("/labelbot/preview/compressed", "output: sensor_msgs/msg/CompressedImage (jpeg)")
    boxes_topic: str = _topic("/labelbot/boxes", "output: the known objects' 3D boxes in the map")
    boxes_msgtype: str = setting("visualization_msgs/msg/MarkerArray", "the boxes topic's type",
                                 choices=("visualization_msgs/msg/MarkerArray", "vision_msgs/msg/Detection3DArray"))
    goal_topic: str = _topic("/goal_pose", "output: geometry_msgs/msg/PoseStamped, Nav2's goal topic")
    goal_status_topic: str = _topic("/navigate_to_pose/_action/status", "input: action_msgs/msg/GoalStatusArray, "
                                    "Nav2's verdict on the goals (base)")
    map_topic: str = _topic("/map", "input: nav_msgs/msg/OccupancyGrid, the robot's own map (transient local, as a map "
                            "server latches it; /global_costmap/costmap for Nav2's costmap)")
    grid_topic: str = _topic("/labelbot/floor_grid", "output: nav_msgs/msg/OccupancyGrid, the floor grid the scan "
                             "plans on")
    plan_topic: str = _topic("/labelbot/scan_plan", "output: visualization_msgs/msg/MarkerArray, the scan's stops, "
                             "path and faces' coverage")


@dataclass(frozen=True)
class FoxgloveConfig:
    """A live Foxglove WebSocket server (docs/foxglove.md)."""

    enabled: bool = setting(False, "true: serve ws://<host>:<port> (`labelbot run --foxglove` too)")
    host: str = setting("127.0.0.1", "loopback only: the server has no authentication (use an SSH tunnel)")
    port: int = setting(8765, "the server's TCP port", low=1, high=65535)
    max_fps: float = setting(10.0, "the color image (JPEG, with its annotations) is sent at most this often",
                             low=0.0, low_open=True, high=60.0)
    jpeg_quality: int = setting(80, "the color image's JPEG quality", low=1, high=100)
    cloud_max_fps: float = setting(2.0, "the scene point cloud is sent at most this often", low=0.0, low_open=True,
                                   high=30.0)
    cloud_stride: int = setting(8, "the cloud takes every cloud_stride-th pixel of each row and column", low=1,
                                high=64)


@dataclass(frozen=True)
class RelabelConfig:
    """Labels that stay right: relabel finished sessions from a corrected SLAM trajectory (docs/dataset.md)."""

    live: bool = setting(True, "relabel in the background when a corrected trajectory arrives (key slam_trajectory, "
                         "nav_msgs/Path; map it in [keys], e.g. slam_trajectory = \"rtabmap/mapPath\")")
    frame: str = setting("camerabase", "the trajectory's poses: camerabase (as slam_pose) | camera (color optical "
                         "frame)", choices=("camerabase", "camera"))
    min_move_m: float = setting(0.01, "relabel a session when the correction moves a view's camera more than "
                                "this ...", low=0.0, high=1.0)
    min_turn_deg: float = setting(0.5, "... or turns it more than this", low=0.0, high=45.0)


def _full_rate_record_states() -> tuple[str, ...]:
    """Where the service reads the person's hands and depth: every frame, so a replay sees what it saw."""
    return (*POINT_NAMES, "validate", "rejected", "ready", *TOUCH_STATES, "save")


@dataclass(frozen=True)
class RecordConfig:
    """The session as a rosbag2 in MCAP, for `labelbot replay` (docs/record.md)."""

    enabled: bool = setting(False, "true: record (`labelbot run --record`, `labelbot demo --record` too)")
    path: str | None = setting(None, "the bag's folder (must not exist); unset = <dataset root>/recordings/<UTC "
                               "time>", example='"..."')
    low_rate_hz: float = setting(2.0, "color + depth outside the full-rate states and while the base moves",
                                 low=0.0, low_open=True, high=60.0)
    full_rate_states: tuple[str, ...] = setting(factory=_full_rate_record_states,
                                                doc="dialog states in which every frame is recorded (in scan also "
                                                "while the base stands still)")
    color_format: str = setting("jpeg", "color as sensor_msgs/CompressedImage: jpeg | png (lossless)",
                                choices=("jpeg", "png"))
    jpeg_quality: int = setting(90, "the recorded color's JPEG quality", low=1, high=100)
    depth_format: str = setting("png", "depth: png (ROS's compressedDepth: lossless PNG as a sensor_msgs/"
                                "CompressedImage on /camera/depth/image_raw/compressedDepth) | raw (sensor_msgs/Image "
                                "16UC1 on /camera/depth/image_raw, left to the chunk compression)", choices=("png", "raw"))
    compression: str = setting("zstd", "MCAP chunk compression: zstd | none", choices=("zstd", "none"))
    queue_mb: int = setting(512, "the recorder's queue; what does not fit is dropped and counted", low=1,
                            high=65536)


@dataclass(frozen=True)
class Config:
    robot: RobotConfig = RobotConfig()
    zenoh: ZenohConfig = ZenohConfig()
    keys: Mapping[str, str] = setting(factory=dict, doc="role = \"key\" overrides, e.g. for zenoh-bridge-ros2dds "
                                      "topics or RTAB-Map: slam_pose = \"rtabmap/localization_pose\", "
                                      "base_odom = \"odom\"")
    camera: CameraConfig = CameraConfig()
    hands: HandsConfig = HandsConfig()
    speech: SpeechConfig = SpeechConfig()
    slam: SlamConfig = SlamConfig()
    base: BaseConfig = BaseConfig()
    dialog: DialogConfig = DialogConfig()
    geometry: GeometryConfig = GeometryConfig()
    scan: ScanConfig = ScanConfig()
    map: MapConfig = MapConfig()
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


# section name -> its dataclass, in the order of the default file ([keys] is a table of its own)
SECTIONS: dict[str, type] = {
    "robot": RobotConfig, "zenoh": ZenohConfig, "camera": CameraConfig, "hands": HandsConfig,
    "speech": SpeechConfig, "slam": SlamConfig, "base": BaseConfig, "dialog": DialogConfig,
    "geometry": GeometryConfig, "scan": ScanConfig, "map": MapConfig, "dataset": DatasetConfig, "sync": SyncConfig,
    "screen": ScreenConfig, "ros2": Ros2Config, "foxglove": FoxgloveConfig, "relabel": RelabelConfig,
    "record": RecordConfig}
