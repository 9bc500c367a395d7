"""A live Foxglove WebSocket server (``[foxglove] enabled = true``, ``--foxglove``; docs/foxglove.md).

It listens to the service's own labelbot keys on its zenoh session and logs Foxglove messages with the
schemas and conversions of the MCAP export (service/dataset/export/mcap.py), so the layout file
docs/foxglove-layout.json fits both.
"""
from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from labelbot.service.runtime.config import Config
from labelbot.wire import messages as msg
from labelbot.wire.bus import Bus
from labelbot.wire.ros_msgs import Box

log = logging.getLogger("labelbot.foxglove")

WORLD_FRAME, BASE_FRAME = "world", "camera_base"
TOPICS = {"preview": "/labelbot/preview", "state": "/labelbot/state", "pose": "/labelbot/pose",
          "tf": "/tf", "boxes": "/labelbot/boxes"}


class FoxgloveLive:
    def __init__(self, cfg: Config, bus: Bus, boxes: Callable[[], Sequence[Box]] | None = None) -> None:
        self.cfg, self.bus, self._boxes = cfg, bus, boxes
        self._server: Any = None
        self._subs: list[Any] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_state: dict | None = None
        self._last_image = 0.0
        self.port = cfg.foxglove.port

    def start(self) -> "FoxgloveLive":
        import foxglove
        from foxglove.channels import (
            CompressedImageChannel,
            FrameTransformChannel,
            PoseInFrameChannel,
            SceneUpdateChannel,
        )
        f = self.cfg.foxglove
        self._ctx = foxglove.Context()
        self._server = foxglove.start_server(name=f"labelbot {self.cfg.robot.name}", host=f.host, port=f.port,
                                             context=self._ctx)
        self.port = self._server.port
        self._image = CompressedImageChannel(TOPICS["preview"], context=self._ctx)
        self._pose = PoseInFrameChannel(TOPICS["pose"], context=self._ctx)
        self._tf = FrameTransformChannel(TOPICS["tf"], context=self._ctx)
        self._scene = SceneUpdateChannel(TOPICS["boxes"], context=self._ctx)
        self._state = foxglove.Channel(TOPICS["state"], message_encoding="json", context=self._ctx,
                                       schema={"type": "object"})
        self._subs.append(self.bus.subscribe("dialog_state", self._on_state,
                                             lambda r: msg.decode_json(r.payload, "dialog_state")))
        self._subs.append(self.bus.subscribe("preview", self._on_preview, lambda r: msg.preview_from_cdr(r.payload)))
        self._subs.append(self.bus.subscribe("slam_pose", self._on_pose,
                                             lambda r: msg.slam_pose_from_cdr(r.payload, self.cfg.slam.msgtype)))
        self._thread = threading.Thread(target=self._loop, name="labelbot-foxglove", daemon=True)
        self._thread.start()
        log.info("Foxglove WebSocket on ws://%s:%d", f.host, self.port)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for sub in self._subs:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        if self._server is not None:
            self._server.stop()
            self._server = None

    # --- conversions -------------------------------------------------------------------------
    @staticmethod
    def _ts(stamp_ns: int) -> Any:
        from foxglove.messages import Timestamp
        return Timestamp(int(stamp_ns) // 1_000_000_000, int(stamp_ns) % 1_000_000_000)

    def _on_state(self, body: dict) -> None:
        self._last_state = body
        self._state.log(json.dumps(body))

    def _on_preview(self, decoded) -> None:
        import cv2
        from foxglove.messages import CompressedImage
        now = time.monotonic()
        if now - self._last_image < 1.0 / self.cfg.foxglove.max_fps:
            return
        self._last_image = now
        stamp_ns, rgb = decoded
        ok, jpg = cv2.imencode(".jpg", rgb[:, :, ::-1])
        if ok:
            self._image.log(CompressedImage(timestamp=self._ts(stamp_ns), frame_id="camera", data=jpg.tobytes(),
                                            format="jpeg"))

    def _on_pose(self, pose) -> None:
        from foxglove.messages import FrameTransform, PoseInFrame

        from labelbot.service.dataset.export.mcap import _pose, _translation_rotation
        ts = self._ts(pose.stamp_ns)
        translation, rotation = _translation_rotation(pose.T_world_camerabase)
        self._tf.log(FrameTransform(timestamp=ts, parent_frame_id=WORLD_FRAME, child_frame_id=BASE_FRAME,
                                    translation=translation, rotation=rotation))
        self._pose.log(PoseInFrame(timestamp=ts, frame_id=WORLD_FRAME, pose=_pose(pose.T_world_camerabase)))

    def _log_boxes(self) -> None:
        if self._boxes is None:
            return
        import numpy as np
        from foxglove.messages import CubePrimitive, SceneEntity, SceneUpdate, TextPrimitive, Vector3

        from labelbot.service.dataset.export.mcap import _color, _pose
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
        ticks = 0
        while not self._stop.wait(1.0):
            try:
                if self._last_state is not None:
                    self._state.log(json.dumps(self._last_state))      # a new client has the state within 1 s
                ticks += 1
                if ticks % 2 == 0:
                    self._log_boxes()
            except Exception:  # noqa: BLE001 - the viewer must never stop the service
                log.exception("Foxglove live")
