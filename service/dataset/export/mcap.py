"""The finished dataset as one MCAP file (``dataset.mcap``) with Foxglove's well-known schemas.

Written with the Foxglove SDK (protobuf message encoding, the schemas as FileDescriptorSets,
zstd chunks). Per exported view, all at ``log_time`` = the view's ``stamp_ns`` (message
timestamps the same):

- ``/camera/image`` (``foxglove.CompressedImage``): the view's ``color.png`` bytes as they are,
  ``format`` "png", ``frame_id`` "camera".
- ``/camera/calibration`` (``foxglove.CameraCalibration``): width, height, ``K``, ``R`` = I,
  ``P`` = [K | 0], ``D`` (8, OpenCV rational order), ``distortion_model`` "rational_polynomial".
- ``/tf`` (``foxglove.FrameTransform``): ``world`` → ``camera``, the view's ``T_world_camera``.
- ``/boxes`` (``foxglove.SceneUpdate``): one entity per kept object, ``id`` = object id,
  ``frame_id`` "world": a cube (pose = the view's ``T_world_object``, size = length, width,
  height), a text (the name, above the box); ``metadata`` name, owner, place, visibility, truncation.
- ``/camera/annotations`` (``foxglove.ImageAnnotations``): per kept object the 2D box
  (``LINE_LOOP``, 4 points), the projected 3D box edges (``LINE_LIST``, the edges with both corners
  in front of the camera) and the name (a text).

Frames: ``world`` is the SLAM map (z up), ``camera`` the color camera's optical frame. Image
annotation coordinates are Foxglove's (origin at the top-left *edge*: our pixels + 0.5).
Objects are kept as in the other exports (``--min-visibility``, in the image).
``FOXGLOVE_LAYOUT`` (docs/foxglove-layout.json) shows the image with its annotations and the 3D scene.
"""
from __future__ import annotations

import json
import os
import pathlib
from dataclasses import dataclass
from typing import Any

import foxglove
import foxglove.layouts as fl
import numpy as np
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformChannel,
    ImageAnnotationsChannel,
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
    Point2,
    PointsAnnotation,
    PointsAnnotationType,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextAnnotation,
    TextPrimitive,
    Timestamp,
    Vector3,
)

from labelbot.service.dataset.export.common import ExportOptions, ExportSummary, iter_views, kept_objects
from labelbot.service.dataset.session import Session, SessionView
from labelbot.wire.spatial import quat_from_matrix
from labelbot.wire.types import CameraIntrinsics

MCAP_NAME = "dataset.mcap"
TOPICS = {"image": "/camera/image", "calibration": "/camera/calibration", "tf": "/tf", "boxes": "/boxes",
          "annotations": "/camera/annotations"}
WORLD_FRAME, CAMERA_FRAME = "world", "camera"
# Edges of our corner order (docs/conventions.md).
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
_PALETTE = ((0.2, 0.8, 0.3), (0.25, 0.5, 1.0), (1.0, 0.6, 0.1), (0.9, 0.25, 0.6), (0.2, 0.8, 0.85), (0.9, 0.85, 0.2))


def foxglove_layout() -> dict[str, Any]:
    """The Foxglove layout shipped as docs/foxglove-layout.json: image + annotations, 3D scene."""

    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=fl.ImagePanel(title="labelled view", config=fl.ImageConfig(
            image_mode=fl.ImageModeConfig(
                image_topic=TOPICS["image"], calibration_topic=TOPICS["calibration"],
                annotations={TOPICS["annotations"]: fl.ImageAnnotationSettings(visible=True)})))),
        fl.SplitItem(proportion=1, content=fl.ThreeDeePanel(title="boxes in the map", config=fl.ThreeDeeConfig(
            follow_tf=WORLD_FRAME, fixed_frame=WORLD_FRAME,
            topics={TOPICS["boxes"]: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                    TOPICS["image"]: fl.BaseRendererCameraTopicSettings(visible=True)}))),
    ]))
    doc: dict[str, Any] = json.loads(layout.to_json())
    return doc


def _color(index: int, alpha: float) -> Color:

    r, g, b = _PALETTE[index % len(_PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


def _translation_rotation(T: np.ndarray) -> tuple[Vector3, Quaternion]:
    """Foxglove Vector3 and Quaternion of a rigid transform."""

    q = quat_from_matrix(np.asarray(T, float)[:3, :3])
    t = np.asarray(T, float)[:3, 3]
    return (Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
            Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def _pose(T: np.ndarray) -> Pose:

    position, orientation = _translation_rotation(T)
    return Pose(position=position, orientation=orientation)


@dataclass(frozen=True)
class _Channels:
    """The export's topics, in its own Foxglove context."""

    image: CompressedImageChannel
    calibration: CameraCalibrationChannel
    tf: FrameTransformChannel
    boxes: SceneUpdateChannel
    annotations: ImageAnnotationsChannel

    @classmethod
    def open(cls, ctx: foxglove.Context) -> _Channels:
        return cls(CompressedImageChannel(TOPICS["image"], context=ctx),
                   CameraCalibrationChannel(TOPICS["calibration"], context=ctx),
                   FrameTransformChannel(TOPICS["tf"], context=ctx),
                   SceneUpdateChannel(TOPICS["boxes"], context=ctx),
                   ImageAnnotationsChannel(TOPICS["annotations"], context=ctx))


def export_mcap(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:

    order = {obj.id: i for i, obj in enumerate(session.objects)}
    summary = ExportSummary("mcap", out_dir)
    final = out_dir / MCAP_NAME
    tmp = out_dir / f".tmp-{MCAP_NAME}.{os.getpid()}"
    tmp.unlink(missing_ok=True)
    ctx = foxglove.Context()          # our own context: nothing else logged in this process lands here
    writer = foxglove.open_mcap(str(tmp), context=ctx)
    try:
        channels = _Channels.open(ctx)
        for view, data in iter_views(session, options, "mcap"):
            kept = kept_objects(data, options)
            _log_view(channels, session.camera, view, data, [(order.get(e["id"], len(order)), e) for e in kept])
            summary.images += 1
            summary.annotations += len(kept)
    except BaseException:
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    writer.close()
    os.replace(tmp, final)
    return summary


def _log_view(ch: _Channels, cam: CameraIntrinsics, view: SessionView, data: dict[str, Any],
              kept: list[tuple[int, dict[str, Any]]]) -> None:
    """One view's messages: its image, calibration and camera pose, the kept objects (``(colour index,
    labels.json entry)``) as boxes in the map and as annotations on the image."""

    K = np.asarray(cam.K, float)
    stamp_ns = int(data.get("stamp_ns", view.stamp_ns))
    ts = Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    T_wc = np.asarray(data.get("T_world_camera", view.T_world_camera), float)
    ch.image.log(CompressedImage(timestamp=ts, frame_id=CAMERA_FRAME, data=view.color_path.read_bytes(),
                                 format="png"), log_time=stamp_ns)
    ch.calibration.log(CameraCalibration(
        timestamp=ts, frame_id=CAMERA_FRAME, width=cam.width, height=cam.height,
        distortion_model="rational_polynomial", D=[float(v) for v in cam.distortion],
        K=K.ravel().tolist(), R=np.eye(3).ravel().tolist(),
        P=np.hstack([K, np.zeros((3, 1))]).ravel().tolist()), log_time=stamp_ns)
    translation, rotation = _translation_rotation(T_wc)
    ch.tf.log(FrameTransform(timestamp=ts, parent_frame_id=WORLD_FRAME, child_frame_id=CAMERA_FRAME,
                             translation=translation, rotation=rotation), log_time=stamp_ns)
    entities: list[SceneEntity] = []
    points: list[PointsAnnotation] = []
    texts: list[TextAnnotation] = []
    for k, entry in kept:
        entity, outline, text = _object_marks(entry, k, ts)
        entities.append(entity)
        points += outline
        texts.append(text)
    ch.boxes.log(SceneUpdate(entities=entities), log_time=stamp_ns)
    ch.annotations.log(ImageAnnotations(timestamp=ts, points=points, texts=texts), log_time=stamp_ns)


def _object_marks(entry: dict[str, Any], k: int,
                  ts: Timestamp) -> tuple[SceneEntity, list[PointsAnnotation], TextAnnotation]:
    """An object of a view (its labels.json entry, ``k`` its colour): the box with its name in the map,
    its 2D box and projected 3D edges on the image, and its name there."""

    T_wo = np.asarray(entry["T_world_object"], float)
    length, width, height = (float(v) for v in entry["dimensions_m"])
    label = f"{entry['name']}"
    above = T_wo.copy()
    above[:3, :3] = np.eye(3)
    above[:3, 3] = T_wo[:3, 3] + [0.0, 0.0, height / 2.0 + 0.05]
    meta = [KeyValuePair(key=key, value=str(entry.get(key, ""))) for key in
            ("name", "owner", "place", "visibility", "truncation")]
    entity = SceneEntity(
        timestamp=ts, frame_id=WORLD_FRAME, id=str(entry["id"]), metadata=meta,
        cubes=[CubePrimitive(pose=_pose(T_wo), size=Vector3(x=length, y=width, z=height),
                             color=_color(k, 0.45))],
        texts=[TextPrimitive(pose=_pose(above), billboard=True, font_size=14.0, scale_invariant=True,
                             color=_color(k, 1.0), text=label)])
    x0, y0, x1, y1 = (float(v) + 0.5 for v in entry["box_2d_px"])
    points = [PointsAnnotation(
        timestamp=ts, type=PointsAnnotationType.LineLoop, thickness=2.0, outline_color=_color(k, 1.0),
        points=[Point2(x=x0, y=y0), Point2(x=x1, y=y0), Point2(x=x1, y=y1), Point2(x=x0, y=y1)])]
    px = entry.get("corners_px") or []
    segs = [Point2(x=float(px[i][0]) + 0.5, y=float(px[i][1]) + 0.5)
            for a, b in EDGES if px and px[a] is not None and px[b] is not None for i in (a, b)]
    if segs:
        points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineList, thickness=1.0,
                                       outline_color=_color(k, 0.8), points=segs))
    text = TextAnnotation(timestamp=ts, position=Point2(x=x0, y=max(0.0, y0 - 2.0)), text=label,
                          font_size=12.0, text_color=_color(k, 1.0))
    return entity, points, text
