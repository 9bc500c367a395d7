"""A live Foxglove WebSocket server (``[foxglove] enabled = true``, ``--foxglove``; docs/foxglove.md).

It listens to the service's own labelbot keys on its zenoh session and logs Foxglove messages with the
schemas and conversions of the MCAP export (service/dataset/export/mcap.py), so the layout file
docs/foxglove-layout.json fits both (its image panel reads ``/camera/image``, ``/camera/calibration``
and ``/camera/annotations``).

Threads: zenoh's callbacks only keep the newest inputs (:class:`LiveInputs`); one worker thread turns
them into messages at bounded rates: the color image as JPEG with its :class:`ImageAnnotations` (hand
skeletons, the confirmed feature points, the known boxes in 2D) at most ``max_fps``, the scene point
cloud at most ``cloud_max_fps``, and each only while a client is subscribed to it.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import foxglove
import numpy as np
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformChannel,
    GridChannel,
    ImageAnnotationsChannel,
    PointCloudChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    CubePrimitive,
    FrameTransform,
    ImageAnnotations,
    KeyValuePair,
    PackedElementField,
    PackedElementFieldNumericType,
    Point2,
    PointCloud,
    PointsAnnotation,
    PointsAnnotationType,
    PoseInFrame,
    SceneEntity,
    SceneUpdate,
    TextAnnotation,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from labelbot.drivers.hands import HAND_CONNECTIONS
from labelbot.service.adapters.foxglove_gate import FoxgloveGate
from labelbot.service.adapters.foxglove_plan import grid_message, plan_scene
from labelbot.service.adapters.taps import tap_drivers
from labelbot.service.config.sections import Config
from labelbot.service.dataset.export.mcap import TOPICS as MCAP_TOPICS
from labelbot.service.dataset.export.mcap import _color, _pose, _translation_rotation
from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.cuboid import box_corners
from labelbot.service.geometry.lens import project_points
from labelbot.service.geometry.projection import project_box
from labelbot.wire import messages as msg
from labelbot.wire.bus import Bus
from labelbot.wire.navigation import OccupancyGrid, grid_from_cdr
from labelbot.wire.ros_msgs import Box
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL, invert_T
from labelbot.wire.types import CameraIntrinsics, EncodedColorFrame, HandsObservation, RGBDFrame, SlamPose

log = logging.getLogger("labelbot.foxglove")

WORLD_FRAME, BASE_FRAME, CAMERA_FRAME = "world", "camera_base", "camera"
TOPICS = {"preview": "/labelbot/preview", "state": "/labelbot/state", "pose": "/labelbot/pose",
          "tf": "/tf", "boxes": "/labelbot/boxes", "image": MCAP_TOPICS["image"],
          "calibration": MCAP_TOPICS["calibration"], "annotations": MCAP_TOPICS["annotations"],
          "cloud": "/camera/points", "floor_grid": "/labelbot/floor_grid", "scan_plan": "/labelbot/scan_plan"}
HAND_WAIT_S = 0.5               # the newest images wait at most this long (wall clock) for their hands
POSE_SKEW_NS = 200_000_000      # the 2D boxes need a SLAM pose this close to the image
CLOUD_FIELDS = (("x", 0, "Float32"), ("y", 4, "Float32"), ("z", 8, "Float32"),
                ("red", 12, "Uint8"), ("green", 13, "Uint8"), ("blue", 14, "Uint8"), ("alpha", 15, "Uint8"))
CLOUD_STRIDE_BYTES = 16
_HAND_RGB = {"right": (0.2, 0.9, 0.3), "left": (1.0, 0.55, 0.1)}
_POINT_RGB = (1.0, 0.2, 0.8)


@dataclass(frozen=True)
class ColorSample:
    """One color image: the sensor_msgs/Image CDR from the bus (decoded only when sent), a camera's own
    JPEG from the bus (sent as it came), or an in-process camera's frame (its color read only when sent:
    a Kinect's JPEG is decoded then, if at all)."""

    stamp_ns: int
    payload: bytes | None = None
    frame: RGBDFrame | None = None
    seq: int = 0                        # arrival order (stamps may jump back: a replay loops)
    jpeg: bytes | None = None

    def camera_jpeg(self) -> bytes | None:
        """The camera's own JPEG of this image, if it came as one (then it is sent as it is)."""
        if self.jpeg is not None:
            return self.jpeg
        if isinstance(self.frame, EncodedColorFrame) and self.frame.encoding == "jpeg":
            return self.frame.encoded
        return None

    def image(self) -> np.ndarray:
        if self.frame is not None:
            return self.frame.color_rgb
        if self.jpeg is not None:
            return msg.jpeg_to_rgb(self.jpeg)
        assert self.payload is not None
        return msg.color_from_cdr(self.payload)[2]


class LiveInputs:
    """The newest inputs, written by zenoh's callbacks, read by the worker (one lock, small rings)."""

    def __init__(self, colors: int = 10, hands: int = 30, poses: int = 120) -> None:
        self._lock = threading.Lock()
        self._colors: deque[ColorSample] = deque(maxlen=colors)
        self._hands: OrderedDict[int, HandsObservation] = OrderedDict()
        self._hands_max = hands
        self._poses: deque[tuple[int, np.ndarray]] = deque(maxlen=poses)
        self.depth: bytes | tuple[int, np.ndarray] | None = None     # CDR from the bus, or (stamp, mm)
        self.intrinsics: CameraIntrinsics | None = None
        self.status: dict | None = None
        self._seq = 0
        self._sent_seq = 0
        self._waiting_since: float | None = None

    def add_color(self, payload: bytes) -> None:
        stamp_ns = msg.image_header(payload)[0]
        with self._lock:
            self._seq += 1
            self._colors.append(ColorSample(stamp_ns, payload, seq=self._seq))

    def add_color_jpeg(self, decoded: tuple[int, str, bytes]) -> None:
        with self._lock:
            self._seq += 1
            self._colors.append(ColorSample(decoded[0], seq=self._seq, jpeg=decoded[2]))

    def add_frame(self, frame: RGBDFrame) -> None:
        """A frame of an in-process camera (no copy: the service holds the same arrays, read-only)."""
        with self._lock:
            self._seq += 1
            self._colors.append(ColorSample(frame.stamp_ns, frame=frame, seq=self._seq))
            self.depth = (frame.stamp_ns, frame.depth_mm)
            self.intrinsics = frame.intrinsics

    def depth_image(self) -> tuple[int, np.ndarray] | None:
        depth = self.depth
        if depth is None or isinstance(depth, tuple):
            return depth
        stamp_ns, _frame, mm = msg.depth_from_cdr(depth)
        return stamp_ns, mm

    def add_hands(self, obs: HandsObservation) -> None:
        with self._lock:
            self._hands[obs.stamp_ns] = obs
            while len(self._hands) > self._hands_max:
                self._hands.popitem(last=False)

    def add_pose(self, stamp_ns: int, T_world_camerabase: np.ndarray) -> None:
        with self._lock:
            self._poses.append((stamp_ns, T_world_camerabase))

    def pick_color(self, now_s: float | None = None) -> tuple[ColorSample, HandsObservation | None] | None:
        """The newest image not sent yet whose hands came, with them. While the hands of the newest images
        may still come (hands arrive in stamp order: not for an image older than the newest hands), None,
        for at most ``HAND_WAIT_S``; then the newest image alone."""
        now_s = time.monotonic() if now_s is None else now_s
        with self._lock:
            fresh = [c for c in self._colors if c.seq > self._sent_seq]
            if not fresh:
                return None
            newest = fresh[-1]
            with_hands = [c for c in fresh if c.stamp_ns in self._hands]
            if with_hands:
                pick = with_hands[-1]
            else:
                may_come = bool(self._hands) and newest.stamp_ns > max(self._hands)
                if may_come and (self._waiting_since is None or now_s - self._waiting_since < HAND_WAIT_S):
                    if self._waiting_since is None:
                        self._waiting_since = now_s
                    return None
                pick = newest
            self._waiting_since = None
            self._sent_seq = pick.seq
            return pick, self._hands.get(pick.stamp_ns)

    def color_at(self, stamp_ns: int) -> ColorSample | None:
        with self._lock:
            return next((c for c in reversed(self._colors) if c.stamp_ns == stamp_ns), None)

    def pose_near(self, stamp_ns: int, max_skew_ns: int = POSE_SKEW_NS) -> np.ndarray | None:
        with self._lock:
            if not self._poses:
                return None
            stamp, T = min(self._poses, key=lambda p: abs(p[0] - stamp_ns))
        return T if abs(stamp - stamp_ns) <= max_skew_ns else None


def _fox(px: Sequence[float]) -> Any:
    """Our pixel (centre of the top-left pixel = 0, 0) as a Foxglove image point (its edge = 0, 0)."""
    return Point2(x=float(px[0]) + 0.5, y=float(px[1]) + 0.5)


def _rgba(rgb: tuple[float, float, float], a: float = 1.0) -> Any:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _meta(**kv: str) -> list[Any]:
    return [KeyValuePair(key=k, value=str(v)) for k, v in kv.items()]


def image_annotations(stamp_ns: int, hands: HandsObservation | None, intr: CameraIntrinsics,
                      points_m: dict[str, Sequence[float]], boxes_cam: Sequence[tuple[str, str, np.ndarray, Any]],
                      ts: Any) -> Any:
    """The ImageAnnotations of one image: per hand its skeleton (LINE_LIST, metadata kind=hand_skeleton)
    and its 21 landmarks (POINTS, kind=hand), the confirmed feature points (POINTS, kind=feature_points,
    one text per name), per box in the camera frame its 2D box (LINE_LOOP, kind=box_2d), its projected
    edges (LINE_LIST, kind=box_edges) and its name."""


    points, texts = [], []
    for hand in (hands.hands if hands is not None else ()):
        lm = np.asarray(hand.landmarks_px, float)
        rgb = _HAND_RGB.get(hand.handedness, (0.9, 0.9, 0.9))
        points.append(PointsAnnotation(
            timestamp=ts, type=PointsAnnotationType.LineList, thickness=2.0, outline_color=_rgba(rgb),
            points=[_fox(lm[i]) for a, b in HAND_CONNECTIONS for i in (a, b)],
            metadata=_meta(kind="hand_skeleton", handedness=hand.handedness)))
        points.append(PointsAnnotation(
            timestamp=ts, type=PointsAnnotationType.Points, thickness=5.0, outline_color=_rgba(rgb),
            points=[_fox(p) for p in lm], metadata=_meta(kind="hand", handedness=hand.handedness)))
    names = [n for n, p in points_m.items() if len(p) == 3 and float(p[2]) > 0]
    if names:
        px = project_points(np.asarray([points_m[n] for n in names], float), intr)
        points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.Points, thickness=9.0,
                                       outline_color=_rgba(_POINT_RGB), points=[_fox(p) for p in px],
                                       metadata=_meta(kind="feature_points", names=",".join(names))))
        texts += [TextAnnotation(timestamp=ts, position=_fox((p[0] + 6, p[1] - 6)), text=n, font_size=14.0,
                                 text_color=_rgba(_POINT_RGB), background_color=_rgba((0, 0, 0), 0.5))
                  for n, p in zip(names, px)]
    for k, (box_id, name, T_camera_object, dims) in enumerate(boxes_cam):
        proj = project_box(box_corners(T_camera_object, dims), intr)
        if proj.box_2d_px is None:
            continue
        x0, y0, x1, y1 = proj.box_2d_px
        points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineLoop, thickness=2.0,
                                       outline_color=_color(k, 1.0),
                                       points=[_fox((x0, y0)), _fox((x1, y0)), _fox((x1, y1)), _fox((x0, y1))],
                                       metadata=_meta(kind="box_2d", id=box_id, name=name)))
        if proj.edges_px:
            points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineList, thickness=1.0,
                                           outline_color=_color(k, 0.8),
                                           points=[_fox(p) for seg in proj.edges_px for p in seg],
                                           metadata=_meta(kind="box_edges", id=box_id)))
        texts.append(TextAnnotation(timestamp=ts, position=_fox((x0, max(0.0, y0 - 2.0))), text=name,
                                    font_size=12.0, text_color=_color(k, 1.0)))
    return ImageAnnotations(timestamp=ts, points=points, texts=texts, metadata=_meta(stamp_ns=str(stamp_ns)))


def cloud_bytes(color_rgb: np.ndarray | None, depth_mm: np.ndarray, intr: CameraIntrinsics,
                stride: int) -> tuple[bytes, int]:
    """Every ``stride``-th pixel with a depth as packed points (x, y, z float32, r, g, b, a uint8; 16 bytes
    each) in the camera frame; gray when there is no color of the same stamp. Returns (data, count)."""
    rgb = color_rgb if color_rgb is not None else np.full(depth_mm.shape + (3,), 160, np.uint8)
    pts, cols = rgbd_to_cloud(rgb, depth_mm, intr, stride=stride)
    packed = np.zeros(len(pts), dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    packed["xyz"] = pts
    packed["rgba"][:, :3] = cols
    packed["rgba"][:, 3] = 255
    return packed.tobytes(), len(pts)


def tap_in_process(drivers: dict[str, Any], inputs: LiveInputs) -> dict[str, Any]:
    """The drivers with an in-process camera and hand tracker tapped into ``inputs`` (remote ones come
    over the bus, where the live server listens anyway)."""
    return tap_drivers(drivers, camera=inputs.add_frame, hands=inputs.add_hands)


class FoxgloveLive:
    def __init__(self, cfg: Config, bus: Bus, boxes: Callable[[], Sequence[Box]] | None = None,
                 T_camerabase_camera: np.ndarray | None = None, inputs: LiveInputs | None = None) -> None:
        self.cfg, self.bus, self._boxes = cfg, bus, boxes
        if T_camerabase_camera is None:
            T_camerabase_camera = np.eye(4)
            T_camerabase_camera[:3, :3] = R_CAMERABASE_OPTICAL
        self.T_cb_c = np.asarray(T_camerabase_camera, float)
        self.inputs = inputs or LiveInputs()
        self._server: Any = None
        self._gate: FoxgloveGate | None = None
        self._subs: list[Any] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_state: dict | None = None
        self._last_preview = 0.0
        self.port = cfg.foxglove.port
        self.sent: dict[str, int] = {}       # topic -> messages sent (tests, status)

    def start(self) -> "FoxgloveLive":
        f = self.cfg.foxglove
        self._ctx = foxglove.Context()
        # the SDK's server on a loopback port of its own, behind the gate on [foxglove] host:port, which
        # takes the clients of both subprotocols (service/adapters/foxglove_gate.py)
        self._server = foxglove.start_server(name=f"labelbot {self.cfg.robot.name}", host="127.0.0.1", port=0,
                                             context=self._ctx)
        self._gate = FoxgloveGate(f.host, f.port, self._server.port).start()
        self.port = self._gate.port
        c = self._ctx
        self._preview = CompressedImageChannel(TOPICS["preview"], context=c)
        self._image = CompressedImageChannel(TOPICS["image"], context=c)
        self._calibration = CameraCalibrationChannel(TOPICS["calibration"], context=c)
        self._annotations = ImageAnnotationsChannel(TOPICS["annotations"], context=c)
        self._cloud = PointCloudChannel(TOPICS["cloud"], context=c)
        self._pose = PoseInFrameChannel(TOPICS["pose"], context=c)
        self._tf = FrameTransformChannel(TOPICS["tf"], context=c)
        self._scene = SceneUpdateChannel(TOPICS["boxes"], context=c)
        self._grid = GridChannel(TOPICS["floor_grid"], context=c)
        self._plan = SceneUpdateChannel(TOPICS["scan_plan"], context=c)
        self._state = foxglove.Channel(TOPICS["state"], message_encoding="json", context=c,
                                       schema={"type": "object"})
        inp, slam_type = self.inputs, self.cfg.slam.msgtype
        for role, callback, decode in (
                ("dialog_state", self._on_state, lambda r: msg.decode_json(r.payload, "dialog_state")),
                ("status", self._on_status, lambda r: msg.decode_json(r.payload, "status")),
                ("preview", self._on_preview, lambda r: msg.preview_from_cdr(r.payload)),
                ("slam_pose", self._on_pose, lambda r: msg.slam_pose_from_cdr(r.payload, slam_type)),
                ("camera_color", inp.add_color, lambda r: r.payload),
                ("camera_color_jpeg", inp.add_color_jpeg, lambda r: msg.jpeg_from_cdr(r.payload)),
                ("camera_depth", self._on_depth, lambda r: r.payload),
                ("camera_info", self._on_info, lambda r: msg.camera_info_from_cdr(r.payload)[2]),
                ("hands", inp.add_hands, lambda r: msg.hands_from_json(r.payload)),
                ("floor_grid", self._on_grid, lambda r: grid_from_cdr(r.payload)),
                ("scan_plan", self._on_plan, lambda r: msg.decode_json(r.payload, "scan_plan"))):
            self._subs.append(self.bus.subscribe(role, callback, decode))
        self._thread = threading.Thread(target=self._loop, name="labelbot-foxglove", daemon=True)
        self._thread.start()
        log.info("Foxglove WebSocket on ws://%s:%d", f.host, self.port)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        if self._gate is not None:
            self._gate.stop()
            self._gate = None
        if self._server is not None:
            self._server.stop()
            self._server = None

    # --- zenoh callbacks: keep the newest ------------------------------------------------------
    @staticmethod
    def _ts(stamp_ns: int) -> Any:
        return Timestamp(int(stamp_ns) // 1_000_000_000, int(stamp_ns) % 1_000_000_000)

    def _count(self, topic: str) -> None:
        self.sent[topic] = self.sent.get(topic, 0) + 1

    def _on_state(self, body: dict) -> None:
        self._last_state = body
        self._state.log(json.dumps(body))

    def _on_status(self, body: dict) -> None:
        self.inputs.status = body

    def _on_grid(self, grid: OccupancyGrid) -> None:
        self._grid.log(grid_message(grid, self._ts(time.time_ns())))
        self._count(TOPICS["floor_grid"])

    def _on_plan(self, plan: dict) -> None:
        self._plan.log(plan_scene(plan, self._ts(time.time_ns())))
        self._count(TOPICS["scan_plan"])

    def _on_depth(self, payload: bytes) -> None:
        self.inputs.depth = payload

    def _on_info(self, intr: CameraIntrinsics) -> None:
        self.inputs.intrinsics = intr

    def _on_preview(self, decoded: tuple[int, np.ndarray]) -> None:
        now = time.monotonic()
        if not self._preview.has_sinks() or now - self._last_preview < 1.0 / self.cfg.foxglove.max_fps:
            return
        self._last_preview = now
        stamp_ns, rgb = decoded
        ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1])
        if ok:
            self._preview.log(CompressedImage(timestamp=self._ts(stamp_ns), frame_id=CAMERA_FRAME,
                                              data=jpg.tobytes(), format="jpeg"))

    def _on_pose(self, pose: SlamPose) -> None:

        self.inputs.add_pose(pose.stamp_ns, pose.T_world_camerabase)
        ts = self._ts(pose.stamp_ns)
        translation, rotation = _translation_rotation(pose.T_world_camerabase)
        self._tf.log(FrameTransform(timestamp=ts, parent_frame_id=WORLD_FRAME, child_frame_id=BASE_FRAME,
                                    translation=translation, rotation=rotation))
        translation, rotation = _translation_rotation(self.T_cb_c)
        self._tf.log(FrameTransform(timestamp=ts, parent_frame_id=BASE_FRAME, child_frame_id=CAMERA_FRAME,
                                    translation=translation, rotation=rotation))
        self._pose.log(PoseInFrame(timestamp=ts, frame_id=WORLD_FRAME, pose=_pose(pose.T_world_camerabase)))

    # --- the worker: images, annotations, cloud, boxes -----------------------------------------
    def boxes_in_camera(self, stamp_ns: int) -> list[tuple[str, str, np.ndarray, Any]]:
        """(id, name, T_camera_object, dimensions) of the boxes to draw on the image of ``stamp_ns``: the
        known objects (with the SLAM pose nearest the image) or, before the scan, the box just fitted."""
        out: list[tuple[str, str, np.ndarray, Any]] = []
        T_wb = self.inputs.pose_near(stamp_ns)
        if self._boxes is not None and T_wb is not None:
            T_cw = invert_T(np.asarray(T_wb, float) @ self.T_cb_c)
            out += [(b.id, b.name, T_cw @ np.asarray(b.T_world_object, float), b.dimensions_m) for b in self._boxes()]
        status = self.inputs.status or {}
        fitted = status.get("box_camera")
        if fitted and status.get("state") in ("validate", "ready") and not any(o[0] == status.get("object")
                                                                                for o in out):
            name = str(status.get("object") or "object")
            out.append((name, name, np.asarray(fitted["T_camera_object"], float), fitted["dimensions_m"]))
        return out

    def _send_image(self) -> bool:
        intr = self.inputs.intrinsics
        if intr is None or not (self._image.has_sinks() or self._annotations.has_sinks()):
            return False
        picked = self.inputs.pick_color()
        if picked is None:
            return False
        color, hands = picked
        stamp_ns = color.stamp_ns
        ts = self._ts(stamp_ns)
        if self._image.has_sinks():
            jpeg = color.camera_jpeg()       # a camera's own JPEG goes out as it came
            if jpeg is None:
                try:
                    rgb = color.image()
                except ValueError as exc:    # a camera's compressed frame that does not decode
                    log.warning("Foxglove live: an image not sent: %s", exc)
                    return False
                ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, self.cfg.foxglove.jpeg_quality])
                jpeg = jpg.tobytes() if ok else None
            if jpeg is not None:
                self._image.log(CompressedImage(timestamp=ts, frame_id=CAMERA_FRAME, data=jpeg, format="jpeg"))
                self._count(TOPICS["image"])
        K = np.asarray(intr.K, float)
        self._calibration.log(CameraCalibration(
            timestamp=ts, frame_id=CAMERA_FRAME, width=intr.width, height=intr.height,
            distortion_model="rational_polynomial", D=[float(v) for v in intr.distortion], K=K.ravel().tolist(),
            R=np.eye(3).ravel().tolist(), P=np.hstack([K, np.zeros((3, 1))]).ravel().tolist()))
        if self._annotations.has_sinks():
            status = self.inputs.status or {}
            points_m = status.get("points_m") or {}
            self._annotations.log(image_annotations(stamp_ns, hands, intr, points_m, self.boxes_in_camera(stamp_ns),
                                                    ts))
            self._count(TOPICS["annotations"])
        return True

    def _send_cloud(self) -> bool:
        intr = self.inputs.intrinsics
        if intr is None or self.inputs.depth is None or not self._cloud.has_sinks():
            return False
        stamp_ns, depth = self.inputs.depth_image() or (0, np.zeros((0, 0), np.uint16))
        if depth.shape != (intr.height, intr.width):
            return False
        same = self.inputs.color_at(stamp_ns)
        try:
            rgb = None if same is None else same.image()
        except ValueError:                   # the cloud goes grey; the image's warning says why
            rgb = None
        data, _n = cloud_bytes(rgb, depth, intr, self.cfg.foxglove.cloud_stride)
        fields = [PackedElementField(name=n, offset=o, type=getattr(PackedElementFieldNumericType, t))
                  for n, o, t in CLOUD_FIELDS]
        self._cloud.log(PointCloud(timestamp=self._ts(stamp_ns), frame_id=CAMERA_FRAME, point_stride=CLOUD_STRIDE_BYTES,
                                   fields=fields, data=data))
        self._count(TOPICS["cloud"])
        return True

    def _log_boxes(self) -> None:
        if self._boxes is None:
            return

        ts = self._ts(time.time_ns())
        entities = []
        for k, b in enumerate(self._boxes()):
            length, width, height = (float(v) for v in b.dimensions_m)
            T = np.asarray(b.T_world_object, float)
            above = np.eye(4)
            above[:3, 3] = T[:3, 3] + [0.0, 0.0, height / 2.0 + 0.05]
            entities.append(SceneEntity(
                timestamp=ts, frame_id=WORLD_FRAME, id=b.id,
                cubes=[CubePrimitive(pose=_pose(T), size=Vector3(x=length, y=width, z=height), color=_color(k, 0.45))],
                texts=[TextPrimitive(pose=_pose(above), billboard=True, font_size=14.0, scale_invariant=True,
                                     color=_color(k, 1.0), text=b.name)]))
        self._scene.log(SceneUpdate(entities=entities))

    def _loop(self) -> None:
        f = self.cfg.foxglove
        image_every, cloud_every = 1.0 / f.max_fps, 1.0 / f.cloud_max_fps
        next_image = next_cloud = next_second = time.monotonic()
        seconds = 0
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if now >= next_image and self._send_image():
                    next_image = now + image_every
                if now >= next_cloud and self._send_cloud():
                    next_cloud = now + cloud_every
                if now >= next_second:
                    next_second = now + 1.0
                    seconds += 1
                    if self._last_state is not None:
                        self._state.log(json.dumps(self._last_state))   # a new client has the state within 1 s
                    if seconds % 2 == 0:
                        self._log_boxes()
            except Exception:  # noqa: BLE001 - the viewer must never stop the service
                log.exception("Foxglove live")
            self._stop.wait(min(0.02, image_every))
