"""Wire formats of labelbot on zenoh (see docs/messages.md for every one).

Where a standard ROS 2 type fits, the payload is that type CDR-encoded (rosbags, ROS 2 Humble
definitions), so a zenoh-bridge-ros2dds can feed labelbot with bare topic keys:

* color ``sensor_msgs/msg/Image`` rgb8, depth ``sensor_msgs/msg/Image`` 16UC1 millimetres registered
  to color, ``sensor_msgs/msg/CameraInfo`` (one RGBDFrame = these three with the same header stamp);
* SLAM pose ``geometry_msgs/msg/PoseStamped`` (T_world_camerabase), odometry ``nav_msgs/msg/Odometry``,
  base goal ``geometry_msgs/msg/PoseStamped``; preview ``sensor_msgs/msg/CompressedImage`` (jpeg).

labelbot extras a ROS type has no field for (goal id) travel in the zenoh attachment as JSON.
Everything else is JSON (encoding ``application/json``) with a ``"schema": "labelbot/<name>/v1"`` field.
Any malformed payload raises :class:`MessageError` with the reason.
"""
from __future__ import annotations

import json
import math
import struct
import time
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from labelbot.wire import images
from labelbot.wire.spatial import matrix_from_quat, quat_from_matrix
from labelbot.wire.types import (
    BaseGoal,
    CameraIntrinsics,
    EncodedColorFrame,
    Hand,
    HandsObservation,
    OdometrySample,
    RGBDFrame,
    SlamPose,
    Utterance,
)

CDR = "application/cdr"
JSON = "application/json"

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
ODOMETRY = "nav_msgs/msg/Odometry"


if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

# A rosbags message object (or message class): generated per ROS type, so its fields are not typed here.
RosMsg = Any


class MessageError(ValueError):
    """A payload could not be decoded or encoded; the message says what is wrong."""


_typestore: Typestore | None = None


def typestore() -> Typestore:
    """The rosbags ROS 2 Humble type store (built once)."""
    global _typestore
    if _typestore is None:
        from rosbags.typesys import Stores, get_typestore  # lazy: start-up cost (rosbags, only where it is used)
        _typestore = get_typestore(Stores.ROS2_HUMBLE)
    return _typestore


def _t(name: str) -> RosMsg:
    return typestore().types[name]


def _serialize(msg: RosMsg, msgtype: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, msgtype))


def _deserialize(payload: bytes, msgtype: str) -> RosMsg:
    if not isinstance(payload, (bytes, bytearray, memoryview)):
        raise MessageError(f"{msgtype}: payload must be bytes, got {type(payload).__name__}")
    try:
        return typestore().deserialize_cdr(bytes(payload), msgtype)
    except Exception as exc:  # rosbags raises SerdeError, struct.error, IndexError, ...  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
        raise MessageError(f"not a CDR-encoded {msgtype} ({len(payload)} bytes): {exc}") from None


# --- header / time -----------------------------------------------------------------------------

def _header(stamp_ns: int, frame_id: str) -> RosMsg:
    if not isinstance(stamp_ns, (int, np.integer)) or stamp_ns < 0:
        raise MessageError(f"stamp_ns must be a non-negative integer, got {stamp_ns!r}")
    Time, Header = _t("builtin_interfaces/msg/Time"), _t("std_msgs/msg/Header")
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    if sec >= 2**31:
        raise MessageError(f"stamp_ns {stamp_ns} does not fit a ROS time (int32 seconds)")
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=str(frame_id))


def stamp_ns_of(header: RosMsg) -> int:
    """ROS header stamp -> integer nanoseconds."""
    if header.stamp.sec < 0 or not 0 <= header.stamp.nanosec < 1_000_000_000:
        raise MessageError(f"header stamp {header.stamp.sec}.{header.stamp.nanosec} is not a valid time")
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# --- images ------------------------------------------------------------------------------------

_COLOR_ENCODINGS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4}
_DEPTH_ENCODINGS = {"16UC1": 2, "mono16": 2, "32FC1": 4}


def color_to_cdr(stamp_ns: int, color_rgb: np.ndarray, frame_id: str = "camera_color_optical") -> bytes:
    """RGB uint8 (H, W, 3) -> sensor_msgs/Image rgb8."""
    img = np.asarray(color_rgb)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise MessageError(f"color image must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    h, w = img.shape[:2]
    msg = _t(IMAGE)(header=_header(stamp_ns, frame_id), height=h, width=w, encoding="rgb8", is_bigendian=0,
                    step=w * 3, data=np.ascontiguousarray(img).reshape(-1))
    return _serialize(msg, IMAGE)


def depth_to_cdr(stamp_ns: int, depth_mm: np.ndarray, frame_id: str = "camera_color_optical") -> bytes:
    """Depth uint16 (H, W) millimetres -> sensor_msgs/Image 16UC1 (little-endian)."""
    d = np.asarray(depth_mm)
    if d.dtype != np.uint16 or d.ndim != 2:
        raise MessageError(f"depth image must be uint16 (H, W) millimetres, got {d.dtype} {d.shape}")
    h, w = d.shape
    data = np.ascontiguousarray(d.astype("<u2", copy=False)).view(np.uint8).reshape(-1)
    msg = _t(IMAGE)(header=_header(stamp_ns, frame_id), height=h, width=w, encoding="16UC1", is_bigendian=0,
                    step=w * 2, data=data)
    return _serialize(msg, IMAGE)


# ROS image_transport's compressedDepth plugin (compressed_depth_image_transport): a 16UC1 depth image as PNG
# behind its 12-byte ConfigHeader (int32 compression format, 0 = INV_DEPTH; two float32 depth parameters,
# used only for 32FC1 inverse-depth coding, 0 for 16UC1), the ``format`` "16UC1; compressedDepth png"
COMPRESSED_DEPTH_FORMAT = "16UC1; compressedDepth png"
_COMPRESSED_DEPTH_HEADER = struct.pack("<iff", 0, 0.0, 0.0)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def compressed_depth_to_cdr(stamp_ns: int, depth_mm: np.ndarray, frame_id: str = "camera_color_optical",
                            level: int = 1) -> bytes:
    """Depth uint16 (H, W) millimetres -> sensor_msgs/CompressedImage as ROS's compressedDepth transport writes
    it (lossless PNG, zlib ``level`` 0-9: 1 is the fast one)."""
    d = np.asarray(depth_mm)
    if d.dtype != np.uint16 or d.ndim != 2:
        raise MessageError(f"depth image must be uint16 (H, W) millimetres, got {d.dtype} {d.shape}")
    ok, png = cv2.imencode(".png", d, [cv2.IMWRITE_PNG_COMPRESSION, int(level)])
    if not ok:
        raise MessageError("png encoding of the depth image failed")
    data = np.concatenate([np.frombuffer(_COMPRESSED_DEPTH_HEADER, np.uint8), np.asarray(png, np.uint8).reshape(-1)])
    msg = _t(COMPRESSED_IMAGE)(header=_header(stamp_ns, frame_id), format=COMPRESSED_DEPTH_FORMAT, data=data)
    return _serialize(msg, COMPRESSED_IMAGE)


def compressed_depth_from_cdr(payload: bytes) -> tuple[int, str, np.ndarray]:
    """sensor_msgs/CompressedImage of the compressedDepth transport (16UC1, png) -> (stamp_ns, frame_id, uint16
    mm (H, W)); MessageError for another format (32FC1 inverse depth, rvl) or bytes that are not one."""
    msg = _deserialize(payload, COMPRESSED_IMAGE)
    fmt = str(msg.format)
    if not fmt.startswith(("16UC1", "mono16")) or "compressedDepth" not in fmt or "rvl" in fmt:   # png, said or not
        raise MessageError(f"CompressedImage format {fmt!r} is not a 16UC1 compressedDepth png")
    data = bytes(np.asarray(msg.data, np.uint8))
    png = data[len(_COMPRESSED_DEPTH_HEADER):]
    if not png.startswith(_PNG_SIGNATURE):
        raise MessageError(f"compressedDepth data ({len(data)} bytes) holds no PNG after its 12-byte header")
    try:         # through the header guard: a PNG declaring gigapixels is refused before decoding
        depth = images.decode_image(png, flags=cv2.IMREAD_UNCHANGED, max_pixels=MAX_JPEG_PIXELS,
                                    what="compressedDepth PNG", formats=("png",))
    except images.ImageError as exc:
        raise MessageError(str(exc)) from None
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise MessageError(f"compressedDepth PNG decoded to {depth.dtype} {depth.shape}, not uint16 (H, W)")
    return stamp_ns_of(msg.header), msg.header.frame_id, depth


def _image_rows(msg: RosMsg, bytes_per_px: int) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise MessageError(f"Image has no pixels ({w}x{h})")
    if step < w * bytes_per_px:
        raise MessageError(f"Image step {step} is less than width {w} x {bytes_per_px} bytes")
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size < step * h:
        raise MessageError(f"Image data has {data.size} bytes, {step}x{h} = {step * h} expected")
    return data[: step * h].reshape(h, step)[:, : w * bytes_per_px]


def image_header(payload: bytes) -> tuple[int, str, str, int, int]:
    """(stamp_ns, frame_id, encoding, width, height) of an Image without converting pixels."""
    msg = _deserialize(payload, IMAGE)
    return stamp_ns_of(msg.header), msg.header.frame_id, msg.encoding, int(msg.width), int(msg.height)


def color_from_cdr(payload: bytes) -> tuple[int, str, np.ndarray]:
    """sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8) -> (stamp_ns, frame_id, RGB uint8 (H, W, 3))."""
    msg = _deserialize(payload, IMAGE)
    enc = msg.encoding
    if enc not in _COLOR_ENCODINGS:
        raise MessageError(f"color Image encoding {enc!r} is not one of {', '.join(_COLOR_ENCODINGS)}")
    n = _COLOR_ENCODINGS[enc]
    img = _image_rows(msg, n).reshape(int(msg.height), int(msg.width), n)
    if enc.startswith("bgr"):
        img = img[:, :, 2::-1]
    rgb = np.ascontiguousarray(img[:, :, :3])
    return stamp_ns_of(msg.header), msg.header.frame_id, rgb


def depth_from_cdr(payload: bytes) -> tuple[int, str, np.ndarray]:
    """sensor_msgs/Image (16UC1/mono16 mm, or 32FC1 metres) -> (stamp_ns, frame_id, uint16 mm (H, W))."""
    msg = _deserialize(payload, IMAGE)
    enc = msg.encoding
    if enc not in _DEPTH_ENCODINGS:
        raise MessageError(f"depth Image encoding {enc!r} is not one of {', '.join(_DEPTH_ENCODINGS)}")
    n = _DEPTH_ENCODINGS[enc]
    rows = np.ascontiguousarray(_image_rows(msg, n))
    order = ">" if msg.is_bigendian else "<"
    h, w = int(msg.height), int(msg.width)
    if n == 2:
        depth = rows.view(f"{order}u2").reshape(h, w).astype(np.uint16)
    else:
        metres = rows.view(f"{order}f4").reshape(h, w).astype(np.float64)
        metres = np.where(np.isfinite(metres) & (metres > 0), metres, 0.0)
        depth = np.clip(np.round(metres * 1000.0), 0, 65535).astype(np.uint16)
    return stamp_ns_of(msg.header), msg.header.frame_id, depth


def camera_info_to_cdr(stamp_ns: int, intrinsics: CameraIntrinsics,
                       frame_id: str = "camera_color_optical") -> bytes:
    """CameraIntrinsics -> sensor_msgs/CameraInfo, distortion_model rational_polynomial (8 coefficients)."""
    K = intrinsics.K
    P = np.zeros((3, 4))
    P[:, :3] = K
    Roi = _t("sensor_msgs/msg/RegionOfInterest")
    msg = _t(CAMERA_INFO)(header=_header(stamp_ns, frame_id), height=intrinsics.height, width=intrinsics.width,
                          distortion_model="rational_polynomial",
                          d=np.asarray(intrinsics.distortion, np.float64), k=K.reshape(-1).astype(np.float64),
                          r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0, binning_y=0,
                          roi=Roi(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    return _serialize(msg, CAMERA_INFO)


def camera_info_from_cdr(payload: bytes) -> tuple[int, str, CameraIntrinsics]:
    """sensor_msgs/CameraInfo (plumb_bob 5 / rational_polynomial 8 / none) -> (stamp_ns, frame_id, intrinsics)."""
    msg = _deserialize(payload, CAMERA_INFO)
    d = np.asarray(msg.d, np.float64)
    model = msg.distortion_model
    allowed = {"rational_polynomial": (8,), "plumb_bob": (5,), "": (0,)}
    if model not in allowed:
        raise MessageError(f"CameraInfo distortion_model {model!r} is not supported "
                           "(rational_polynomial, plumb_bob or empty)")
    if d.size not in allowed[model] and not (model == "rational_polynomial" and d.size in (5, 8)):
        raise MessageError(f"CameraInfo distortion_model {model!r} with {d.size} coefficients")
    try:
        intr = CameraIntrinsics(int(msg.width), int(msg.height), np.asarray(msg.k, np.float64).reshape(3, 3), d)
    except ValueError as exc:
        raise MessageError(f"CameraInfo: {exc}") from None
    return stamp_ns_of(msg.header), msg.header.frame_id, intr


def rgbd_to_cdr(frame: RGBDFrame) -> tuple[bytes, bytes, bytes]:
    """RGBDFrame -> (color Image, depth Image, CameraInfo), all with the frame's stamp and frame_id."""
    h, w = frame.intrinsics.height, frame.intrinsics.width
    if frame.color_rgb.shape[:2] != (h, w) or frame.depth_mm.shape != (h, w):
        raise MessageError(f"RGBDFrame sizes disagree: color {frame.color_rgb.shape[:2]}, depth "
                           f"{frame.depth_mm.shape}, intrinsics {(h, w)}")
    return (color_to_cdr(frame.stamp_ns, frame.color_rgb, frame.frame_id),
            depth_to_cdr(frame.stamp_ns, frame.depth_mm, frame.frame_id),
            camera_info_to_cdr(frame.stamp_ns, frame.intrinsics, frame.frame_id))


def camera_parts_to_cdr(frame: RGBDFrame) -> list[tuple[str, bytes]]:
    """A camera frame as the bus carries it, (role, payload) in the order sent: camera_info,
    camera_depth, then the color: a camera's own JPEG as it came (camera_color_jpeg, never decoded
    here) or raw rgb8 (camera_color)."""
    if isinstance(frame, EncodedColorFrame) and frame.encoding == "jpeg":
        return [("camera_info", camera_info_to_cdr(frame.stamp_ns, frame.intrinsics, frame.frame_id)),
                ("camera_depth", depth_to_cdr(frame.stamp_ns, frame.depth_mm, frame.frame_id)),
                ("camera_color_jpeg", jpeg_bytes_to_cdr(frame.stamp_ns, frame.encoded, frame.frame_id))]
    color, depth, info = rgbd_to_cdr(frame)
    return [("camera_info", info), ("camera_depth", depth), ("camera_color", color)]


def rgbd_from_parts(color: tuple[int, str, np.ndarray | bytes], depth: tuple[int, str, np.ndarray],
                    intrinsics: CameraIntrinsics, seq: int = 0) -> RGBDFrame:
    """Decoded color + depth (same stamp, same size as the intrinsics) -> RGBDFrame. Color given as a
    JPEG's bytes (from :func:`jpeg_from_cdr`) -> an EncodedColorFrame, decoded by its first reader."""
    (c_ns, c_frame, rgb), (d_ns, _d_frame, dep) = color, depth
    if c_ns != d_ns:
        raise MessageError(f"color stamp {c_ns} and depth stamp {d_ns} differ")
    if isinstance(rgb, bytes):
        if dep.shape != (intrinsics.height, intrinsics.width):
            raise MessageError(f"depth {dep.shape} and camera_info {(intrinsics.height, intrinsics.width)} sizes "
                               "disagree (depth must be registered to color)")
        return EncodedColorFrame(stamp_ns=c_ns, encoded=rgb, decode=jpeg_to_rgb, depth_mm=dep, intrinsics=intrinsics,
                                 frame_id=c_frame, seq=seq)
    if rgb.shape[:2] != dep.shape or rgb.shape[:2] != (intrinsics.height, intrinsics.width):
        raise MessageError(f"color {rgb.shape[:2]}, depth {dep.shape} and camera_info "
                           f"{(intrinsics.height, intrinsics.width)} sizes disagree (depth must be registered to color)")
    return RGBDFrame(stamp_ns=c_ns, color_rgb=rgb, depth_mm=dep, intrinsics=intrinsics, frame_id=c_frame, seq=seq)


def preview_to_cdr(stamp_ns: int, color_rgb: np.ndarray, quality: int = 80,
                   frame_id: str = "camera_color_optical") -> bytes:
    """RGB uint8 image -> sensor_msgs/CompressedImage, JPEG."""
    return compressed_to_cdr(stamp_ns, color_rgb, "jpeg", quality, frame_id)


def compressed_to_cdr(stamp_ns: int, color_rgb: np.ndarray, fmt: str = "jpeg", quality: int = 80,
                      frame_id: str = "camera_color_optical") -> bytes:
    """RGB uint8 image -> sensor_msgs/CompressedImage, ``fmt`` jpeg (``quality`` 1..100) or png (lossless),
    with the ``format`` strings of ROS image_transport's compressed plugin."""
    img = np.asarray(color_rgb)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise MessageError(f"compressed image must be uint8 (H, W, 3), got {img.dtype} {img.shape}")
    if fmt == "jpeg":
        ok, data = cv2.imencode(".jpg", img[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    elif fmt == "png":
        ok, data = cv2.imencode(".png", img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise MessageError(f"compressed image format {fmt!r} is not jpeg or png")
    if not ok:
        raise MessageError(f"{fmt} encoding of the image failed")
    msg = _t(COMPRESSED_IMAGE)(header=_header(stamp_ns, frame_id), format=f"rgb8; {fmt} compressed bgr8",
                               data=np.asarray(data, np.uint8).reshape(-1))
    return _serialize(msg, COMPRESSED_IMAGE)


def jpeg_bytes_to_cdr(stamp_ns: int, data: bytes, frame_id: str = "camera_color_optical") -> bytes:
    """A JPEG's bytes as they are (a camera's own, not decoded and encoded again) ->
    sensor_msgs/CompressedImage, with the ``format`` string of :func:`compressed_to_cdr`'s jpeg."""
    if len(data) < 4 or data[:2] != b"\xff\xd8":
        raise MessageError(f"{len(data)} bytes are not a JPEG (no start-of-image marker)")
    msg = _t(COMPRESSED_IMAGE)(header=_header(stamp_ns, frame_id), format="rgb8; jpeg compressed bgr8",
                               data=np.frombuffer(data, np.uint8).copy())
    return _serialize(msg, COMPRESSED_IMAGE)


def jpeg_from_cdr(payload: bytes) -> tuple[int, str, bytes]:
    """sensor_msgs/CompressedImage (jpeg) -> (stamp_ns, frame_id, the JPEG's bytes), not decoded."""
    msg = _deserialize(payload, COMPRESSED_IMAGE)
    if "jpeg" not in msg.format:
        raise MessageError(f"CompressedImage format {msg.format!r} is not jpeg")
    data = bytes(np.asarray(msg.data, np.uint8))
    if data[:2] != b"\xff\xd8":
        raise MessageError(f"CompressedImage data ({len(data)} bytes) is not a JPEG (no start-of-image marker)")
    return stamp_ns_of(msg.header), msg.header.frame_id, data


def jpeg_size(jpeg: bytes) -> tuple[int, int]:
    """(width, height) of the frame libjpeg will decode, from the header alone
    (:func:`labelbot.wire.images.jpeg_size`); MessageError when the decoder would not read it."""
    try:
        return images.jpeg_size(jpeg)
    except images.ImageError as exc:
        raise MessageError(f"{len(jpeg)} bytes: {exc}") from None


MAX_JPEG_PIXELS = images.MAX_FRAME_PIXELS   # a larger frame size in a JPEG's header is refused before decoding it


def jpeg_to_rgb(data: bytes) -> np.ndarray:
    """A JPEG's bytes -> (H, W, 3) uint8 RGB; MessageError (a ValueError) if they are not an image, or
    if its header claims more than MAX_JPEG_PIXELS (a torn or hostile header must not allocate gigabytes)."""
    if data[:2] != b"\xff\xd8":
        raise MessageError(f"{len(data)} bytes are not a JPEG (no start-of-image marker)")
    try:
        bgr = images.decode_image(data, max_pixels=MAX_JPEG_PIXELS, what="JPEG")
    except images.ImageError as exc:
        raise MessageError(str(exc)) from None
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def compressed_from_cdr(payload: bytes) -> tuple[int, str, np.ndarray]:
    """sensor_msgs/CompressedImage (jpeg or png) -> (stamp_ns, frame_id, RGB uint8); a header declaring
    more than MAX_JPEG_PIXELS is refused before decoding."""
    msg = _deserialize(payload, COMPRESSED_IMAGE)
    if "jpeg" not in msg.format and "png" not in msg.format:
        raise MessageError(f"CompressedImage format {msg.format!r} is not jpeg or png")
    try:
        bgr = images.decode_image(np.asarray(msg.data, np.uint8), max_pixels=MAX_JPEG_PIXELS,
                                  what="CompressedImage data")
    except images.ImageError as exc:
        raise MessageError(str(exc)) from None
    return stamp_ns_of(msg.header), msg.header.frame_id, np.ascontiguousarray(bgr[:, :, ::-1])


def preview_from_cdr(payload: bytes) -> tuple[int, np.ndarray]:
    """sensor_msgs/CompressedImage (jpeg or png) -> (stamp_ns, RGB uint8)."""
    stamp_ns, _frame_id, rgb = compressed_from_cdr(payload)
    return stamp_ns, rgb


# --- poses -------------------------------------------------------------------------------------

def _pose_msg(T: np.ndarray) -> RosMsg:
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise MessageError("pose must be a finite 4x4 matrix")
    Pose, Point, Quat = _t("geometry_msgs/msg/Pose"), _t("geometry_msgs/msg/Point"), _t("geometry_msgs/msg/Quaternion")
    x, y, z, w = quat_from_matrix(T[:3, :3])
    return Pose(position=Point(x=T[0, 3], y=T[1, 3], z=T[2, 3]), orientation=Quat(x=x, y=y, z=z, w=w))


def _matrix_of(pose: RosMsg) -> np.ndarray:
    p, o = pose.position, pose.orientation
    vals = [p.x, p.y, p.z]
    if not all(math.isfinite(v) for v in vals):
        raise MessageError(f"pose position {vals} is not finite")
    try:
        R = matrix_from_quat([o.x, o.y, o.z, o.w])
    except ValueError as exc:
        raise MessageError(f"pose orientation: {exc}") from None
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = vals
    return T


def slam_pose_to_cdr(pose: SlamPose) -> bytes:
    """SlamPose -> geometry_msgs/PoseStamped. A lost pose (tracking=False) is sent as a zero quaternion."""
    msg = _t(POSE_STAMPED)(header=_header(pose.stamp_ns, pose.frame_id), pose=_pose_msg(pose.T_world_camerabase))
    if not pose.tracking:
        o = msg.pose.orientation
        o.x = o.y = o.z = o.w = 0.0
    return _serialize(msg, POSE_STAMPED)


def slam_pose_from_cdr(payload: bytes, msgtype: str = POSE_STAMPED) -> SlamPose:
    """geometry_msgs/PoseStamped (or PoseWithCovarianceStamped, e.g. rtabmap/localization_pose) -> SlamPose.

    A zero quaternion means SLAM is lost (tracking=False, identity matrix).
    """
    if msgtype not in (POSE_STAMPED, POSE_COV_STAMPED):
        raise MessageError(f"SLAM pose type {msgtype!r} is not {POSE_STAMPED} or {POSE_COV_STAMPED}")
    msg = _deserialize(payload, msgtype)
    pose = msg.pose.pose if msgtype == POSE_COV_STAMPED else msg.pose
    o = pose.orientation
    stamp = stamp_ns_of(msg.header)
    if o.x == 0 and o.y == 0 and o.z == 0 and o.w == 0:
        return SlamPose(stamp_ns=stamp, T_world_camerabase=np.eye(4), tracking=False, quality=0.0,
                        frame_id=msg.header.frame_id)
    return SlamPose(stamp_ns=stamp, T_world_camerabase=_matrix_of(pose), tracking=True, quality=1.0,
                    frame_id=msg.header.frame_id)


def _yaw_matrix(x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x_m, y_m
    return T


def _yaw_of(T: np.ndarray) -> float:
    return math.atan2(T[1, 0], T[0, 0])


def _attachment_json(attachment: bytes | None) -> dict:
    if not attachment:
        return {}
    try:
        extra = json.loads(bytes(attachment).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MessageError(f"attachment is not JSON: {exc}") from None
    if not isinstance(extra, dict):
        raise MessageError("attachment must be a JSON object")
    return extra


def _goal_id_of(extra: dict) -> int | None:
    gid = extra.get("goal_id")
    if gid is not None and (not isinstance(gid, int) or isinstance(gid, bool)):
        raise MessageError(f"attachment goal_id must be an integer, got {gid!r}")
    return gid


def goal_attachment(goal_id: int | None, limits: dict[str, float] | None = None) -> bytes | None:
    if goal_id is None and not limits:
        return None
    body: dict = {} if goal_id is None else {"goal_id": int(goal_id)}
    return json.dumps({**body, **(limits or {})}).encode()


GOAL_LIMITS = ("max_speed_mps", "max_yaw_rate_radps")   # optional BaseGoal speed limits, in the attachment


def _goal_limits_of(extra: dict) -> dict[str, float]:
    out = {}
    for key in GOAL_LIMITS:
        v = extra.get(key)
        if v is None:
            continue
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
            raise MessageError(f"attachment {key} must be a number > 0, got {v!r}")
        out[key] = float(v)
    return out


def base_goal_to_cdr(goal: BaseGoal, stamp_ns: int, frame_id: str = "map") -> tuple[bytes, bytes | None]:
    """BaseGoal -> (geometry_msgs/PoseStamped in the world frame, attachment JSON {"goal_id"})."""
    vals = (goal.x_m, goal.y_m, goal.yaw_rad)
    if not all(math.isfinite(v) for v in vals):
        raise MessageError(f"base goal {vals} is not finite")
    msg = _t(POSE_STAMPED)(header=_header(stamp_ns, frame_id), pose=_pose_msg(_yaw_matrix(*vals)))
    limits = {k: float(getattr(goal, k)) for k in GOAL_LIMITS if getattr(goal, k) is not None}
    return _serialize(msg, POSE_STAMPED), goal_attachment(goal.goal_id, limits)


def base_goal_from_cdr(payload: bytes, attachment: bytes | None = None) -> BaseGoal:
    """PoseStamped (+ optional attachment {"goal_id"}) -> BaseGoal; without an id, the stamp in ms is the id."""
    msg = _deserialize(payload, POSE_STAMPED)
    T = _matrix_of(msg.pose)
    extra = _attachment_json(attachment)
    gid = _goal_id_of(extra)
    if gid is None:
        gid = stamp_ns_of(msg.header) // 1_000_000
    return BaseGoal(goal_id=gid, x_m=float(T[0, 3]), y_m=float(T[1, 3]), yaw_rad=_yaw_of(T), **_goal_limits_of(extra))


def odometry_to_cdr(sample: OdometrySample, frame_id: str = "odom",
                    child_frame_id: str = "base_link") -> tuple[bytes, bytes | None]:
    """OdometrySample -> (nav_msgs/Odometry, attachment JSON {"goal_id"} or None)."""
    vals = (sample.linear_mps, sample.angular_radps, sample.x_m, sample.y_m, sample.yaw_rad)
    if not all(math.isfinite(v) for v in vals):
        raise MessageError(f"odometry values {vals} are not finite")
    Vec, Twist = _t("geometry_msgs/msg/Vector3"), _t("geometry_msgs/msg/Twist")
    PoseCov, TwistCov = _t("geometry_msgs/msg/PoseWithCovariance"), _t("geometry_msgs/msg/TwistWithCovariance")
    twist = Twist(linear=Vec(x=float(sample.linear_mps), y=0.0, z=0.0),
                  angular=Vec(x=0.0, y=0.0, z=float(sample.angular_radps)))
    msg = _t(ODOMETRY)(header=_header(sample.stamp_ns, frame_id), child_frame_id=child_frame_id,
                       pose=PoseCov(pose=_pose_msg(_yaw_matrix(sample.x_m, sample.y_m, sample.yaw_rad)),
                                    covariance=np.zeros(36)),
                       twist=TwistCov(twist=twist, covariance=np.zeros(36)))
    return _serialize(msg, ODOMETRY), goal_attachment(sample.goal_id)


def odometry_from_cdr(payload: bytes, attachment: bytes | None = None) -> OdometrySample:
    """nav_msgs/Odometry -> OdometrySample (signed planar speed, yaw rate, planar pose)."""
    msg = _deserialize(payload, ODOMETRY)
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    if not all(math.isfinite(v) for v in (lin.x, lin.y, ang.z)):
        raise MessageError("Odometry twist is not finite")
    speed = math.copysign(math.hypot(lin.x, lin.y), lin.x if lin.x != 0 else 1.0)
    T = _matrix_of(msg.pose.pose)
    return OdometrySample(stamp_ns=stamp_ns_of(msg.header), linear_mps=speed, angular_radps=float(ang.z),
                          x_m=float(T[0, 3]), y_m=float(T[1, 3]), yaw_rad=_yaw_of(T),
                          goal_id=_goal_id_of(_attachment_json(attachment)))


# --- JSON messages -----------------------------------------------------------------------------

_NUM = (int, float)
# name -> required fields and their JSON types; extra fields are allowed (forward compatible)
JSON_SCHEMAS: dict[str, dict[str, tuple[type, ...]]] = {
    "hands": {"stamp_ns": (int,), "image_width": (int,), "image_height": (int,), "frame_seq": (int,),
              "hands": (list,)},
    "utterance": {"stamp_ns": (int,), "text": (str,), "is_final": (bool,), "source": (str,)},
    "dialog_state": {"stamp_ns": (int,), "state": (str,), "object": (str, type(None)), "points": (int,)},
    "prompt": {"stamp_ns": (int,), "text": (str,)},
    "countdown": {"stamp_ns": (int,), "what": (str,), "remaining_s": _NUM, "total_s": _NUM},
    "status": {"state": (str,), "object": (str, type(None)), "points": (int,), "views_saved": (int,),
               "drivers": (dict,), "last_error": (str, type(None))},
    "scan_plan": {"plan": (str,), "active": (bool,), "stops": (list,), "coverage": (dict,)},
    "control_request": {"op": (str,)},
    "control_reply": {"op": (str,), "ok": (bool,), "result": (dict,), "error": (str, type(None))},
    "instance": {"instance": (str,), "robot": (str,), "host": (str,), "pid": (int,), "started_ns": (int,)},
}


def schema_id(name: str) -> str:
    return f"labelbot/{name}/v1"


def _check_fields(name: str, body: dict) -> None:
    for field, types in JSON_SCHEMAS[name].items():
        if field not in body:
            raise MessageError(f"{schema_id(name)}: missing field {field!r}")
        value = body[field]
        if isinstance(value, bool) and bool not in types:
            raise MessageError(f"{schema_id(name)}: field {field!r} must be {_names(types)}, got a boolean")
        if not isinstance(value, types):
            raise MessageError(f"{schema_id(name)}: field {field!r} must be {_names(types)}, "
                               f"got {type(value).__name__}")


def _names(types: tuple[type, ...]) -> str:
    return " or ".join("null" if t is type(None) else t.__name__ for t in types)


def encode_json(name: str, body: dict[str, Any]) -> bytes:
    """A JSON message of schema ``labelbot/<name>/v1`` (the schema field is added)."""
    if name not in JSON_SCHEMAS:
        raise MessageError(f"unknown JSON message {name!r}; known: {', '.join(JSON_SCHEMAS)}")
    body = {"schema": schema_id(name), **{k: v for k, v in body.items() if k != "schema"}}
    _check_fields(name, body)
    try:
        return json.dumps(body, allow_nan=False, separators=(",", ":")).encode("utf-8")
    except (TypeError, ValueError) as exc:
        raise MessageError(f"{schema_id(name)}: not JSON-serialisable: {exc}") from None


def decode_json(payload: bytes, name: str) -> dict[str, Any]:
    """Parses and checks a ``labelbot/<name>/v1`` JSON message."""
    if name not in JSON_SCHEMAS:
        raise MessageError(f"unknown JSON message {name!r}; known: {', '.join(JSON_SCHEMAS)}")
    try:
        body = json.loads(bytes(payload).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, TypeError) as exc:
        raise MessageError(f"{schema_id(name)}: payload is not UTF-8 JSON: {exc}") from None
    if not isinstance(body, dict):
        raise MessageError(f"{schema_id(name)}: payload must be a JSON object, got {type(body).__name__}")
    if body.get("schema") != schema_id(name):
        raise MessageError(f"expected schema {schema_id(name)!r}, got {body.get('schema')!r}")
    _check_fields(name, body)
    return body


def _array(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise MessageError(f"{what} is not a numeric array") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise MessageError(f"{what} must be a finite array of shape {shape}, got shape {a.shape}")
    return a


def hands_to_json(obs: HandsObservation) -> bytes:
    hands = [{"handedness": h.handedness, "score": float(h.score),
              "landmarks_px": np.asarray(h.landmarks_px, float).tolist(),
              "landmarks_z": np.asarray(h.landmarks_z, float).tolist(),
              "world_m": None if h.world_m is None else np.asarray(h.world_m, float).tolist()}
             for h in obs.hands]
    return encode_json("hands", {"stamp_ns": int(obs.stamp_ns), "image_width": int(obs.image_width),
                                 "image_height": int(obs.image_height), "frame_seq": int(obs.frame_seq),
                                 "hands": hands})


def hands_from_json(payload: bytes) -> HandsObservation:
    body = decode_json(payload, "hands")
    hands = []
    for i, h in enumerate(body["hands"]):
        what = f"hands[{i}]"
        if not isinstance(h, dict):
            raise MessageError(f"{what} must be an object")
        if h.get("handedness") not in ("left", "right"):
            raise MessageError(f"{what}.handedness must be 'left' or 'right', got {h.get('handedness')!r}")
        score = h.get("score")
        if not isinstance(score, _NUM) or isinstance(score, bool) or not 0 <= score <= 1:
            raise MessageError(f"{what}.score must be a number in 0..1, got {score!r}")
        world = h.get("world_m")
        hands.append(Hand(handedness=h["handedness"], score=float(score),
                          landmarks_px=_array(h.get("landmarks_px"), (21, 2), f"{what}.landmarks_px"),
                          landmarks_z=_array(h.get("landmarks_z"), (21,), f"{what}.landmarks_z"),
                          world_m=None if world is None else _array(world, (21, 3), f"{what}.world_m")))
    return HandsObservation(stamp_ns=body["stamp_ns"], hands=tuple(hands), image_width=body["image_width"],
                            image_height=body["image_height"], frame_seq=body["frame_seq"])


def utterance_to_json(u: Utterance) -> bytes:
    return encode_json("utterance", {"stamp_ns": int(u.stamp_ns), "text": u.text, "is_final": bool(u.is_final),
                                     "source": u.source, "confidence": u.confidence})


def utterance_from_json(payload: bytes, now_ns: int | None = None) -> Utterance:
    """A ``labelbot/utterance/v1`` message, or plain UTF-8 text (a final typed utterance stamped ``now_ns``)."""
    raw = bytes(payload)
    if not raw.lstrip().startswith(b"{"):
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            raise MessageError("speech payload is neither JSON nor UTF-8 text") from None
        if not text:
            raise MessageError("speech payload is empty text")
        return Utterance(stamp_ns=time.time_ns() if now_ns is None else now_ns, text=text, source="typed")
    body = decode_json(raw, "utterance")
    conf = body.get("confidence")
    if conf is not None and (not isinstance(conf, _NUM) or isinstance(conf, bool)):
        raise MessageError(f"utterance confidence must be a number or null, got {conf!r}")
    return Utterance(stamp_ns=body["stamp_ns"], text=body["text"], is_final=body["is_final"],
                     source=body["source"], confidence=None if conf is None else float(conf))
