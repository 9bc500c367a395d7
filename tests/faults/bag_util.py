"""Small rosbag2 (MCAP) recordings for the replay's hostile-input tests, written with rosbags as the
recorder writes them (the topics of labelbot.service.adapters.recorder), each message given as its
raw bytes so a test can put anything on any topic."""
from __future__ import annotations

import json
import pathlib
import time

import cv2
import numpy as np
import scene_util as su

from labelbot.service.adapters.recorder import CONFIG_TOPIC, ODOM_ATTACHMENT_TOPIC, topics
from labelbot.wire import messages as msg
from labelbot.wire.ros_msgs import STRING, string_to_cdr
from labelbot.wire.types import HandsObservation, SlamPose, Utterance

INTR = su.intrinsics(64, 48, 60.0)
NS = 1_000_000_000


def frame_messages(t_ns: int, color: bytes | None = None) -> list[tuple[str, int, bytes]]:
    """(role, bag time, payload) of one camera frame: camera_info, depth, a JPEG color."""
    img = np.full((INTR.height, INTR.width, 3), 90, np.uint8)
    if color is None:
        ok, buf = cv2.imencode(".jpg", img)
        color = msg.jpeg_bytes_to_cdr(t_ns, buf.tobytes())
    return [("camera_info", t_ns, msg.camera_info_to_cdr(t_ns, INTR)),
            ("camera_depth", t_ns + 1, msg.depth_to_cdr(t_ns, np.full((INTR.height, INTR.width), 1000, np.uint16))),
            ("camera_color", t_ns + 2, color)]


def session_messages(start_ns: int, frames: int = 20) -> list[tuple[str, int, bytes]]:
    """A short session: frames at 10 Hz, a SLAM pose with each, and a spoken label after the first."""
    out: list[tuple[str, int, bytes]] = []
    for k in range(frames):
        t = start_ns + k * NS // 10
        out += frame_messages(t)
        out.append(("slam_pose", t + 3, msg.slam_pose_to_cdr(SlamPose(stamp_ns=t, T_world_camerabase=np.eye(4)))))
        out.append(("hands", t + 4, string_to_cdr(msg.hands_to_json(HandsObservation(t, (), INTR.width,
                                                                                    INTR.height)).decode())))
        if k == 2:
            out.append(("speech", t + 5, string_to_cdr(msg.utterance_to_json(Utterance(stamp_ns=t,
                                                                                          text="start mug end")).decode())))
    return out


def write_bag(folder: pathlib.Path, messages: list[tuple[str, int, bytes]], config: bool = True,
              attachments: bool = True, compression: bool = True) -> pathlib.Path:
    """A bag of ``messages`` (role or a raw topic name, bag time, payload); with ``config`` the default
    config on /labelbot/record/config, with ``attachments`` the odometry attachment topic (empty)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    writer = Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP)
    if compression:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    store = msg.typestore()
    conns = {role: writer.add_connection(topic, msgtype, typestore=store) for role, (topic, msgtype)
             in topics(depth_format="raw").items()}     # frame_messages writes raw depth (sensor_msgs/Image)
    if attachments:
        conns["attachment"] = writer.add_connection(ODOM_ATTACHMENT_TOPIC, STRING, typestore=store)
    first = min((t for _r, t, _p in messages), default=time.time_ns())
    if config:
        conns["config"] = writer.add_connection(CONFIG_TOPIC, STRING, typestore=store)
        writer.write(conns["config"], first - 1, string_to_cdr(json.dumps({})))
    for role, t, payload in sorted(messages, key=lambda m: m[1]):
        writer.write(conns[role], t, payload)
    writer.close()
    return folder
