"""Labels of one view: every taught object's box re-placed into the current camera frame.

For each object the world pose of its box (``T_world_object``) and the current camera pose
(``T_world_camera``) give ``T_camera_object = inv(T_world_camera) @ T_world_object``; from that
come the 8 corners (world, camera frame, pixels), the 2D box, truncation, visibility against
the depth image and the crop of the scene cloud inside the box. Frames and corner order
follow docs/conventions.md.
"""
from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from labelbot.service.geometry.cloud import crop_mask, rgbd_to_cloud
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.projection import Segment2D, project_box, visibility
from labelbot.wire.spatial import apply_T, invert_T
from labelbot.wire.types import CameraIntrinsics, RGBDFrame


@dataclass
class LabeledObject:
    """An object the person taught: its box in the world and what was said about it.

    ``cuboid_world.T_frame_object`` is ``T_world_object`` (object frame: origin at the box
    centre, x length, y width, z up). ``feature_points_camera`` holds the confirmed feature
    points (P0..P3, Aux1, Aux2) as (3,) metres in the camera frame at labeling time, whose
    pose in the world was ``T_world_camera_at_label``. ``id`` becomes part of file names
    (the dataset writer sanitises it); ``name``/``owner``/``place`` are the original text.
    ``details`` is free JSON-able extra data (e.g. fingertip samples) for objects/<id>.json.
    ``key`` is this taught object's identity while the service holds it (a fresh UUID per object;
    ``dataclasses.replace`` keeps it), so a resumed scan finds it again; never Python's ``id()``.
    """

    id: str
    name: str
    owner: str
    place: str
    cuboid_world: Cuboid
    method: str
    feature_points_camera: dict[str, np.ndarray]
    T_world_camera_at_label: np.ndarray
    details: dict[str, Any] = field(default_factory=dict)
    key: str = field(default_factory=lambda: uuid.uuid4().hex, compare=False, repr=False)

    @property
    def T_world_object(self) -> np.ndarray:
        return np.asarray(self.cuboid_world.T_frame_object, dtype=np.float64)

    @property
    def dimensions_m(self) -> np.ndarray:
        return np.asarray(self.cuboid_world.dimensions_m, dtype=np.float64)


@dataclass
class ObjectViewLabel:
    """One object's labels in one view. Pixel arrays hold NaN for corners behind the near plane."""

    object: LabeledObject
    T_camera_object: np.ndarray          # (4,4)
    corners_world_m: np.ndarray          # (8,3) world frame
    corners_camera_m: np.ndarray         # (8,3) camera optical frame
    corners_px: np.ndarray               # (8,2) pixels, NaN behind the camera
    in_front: np.ndarray                 # (8,) bool
    box_2d_px: list[float] | None        # [x0, y0, x1, y1] clipped to the image, None if not seen
    truncation: float                    # 0 = fully inside the image, 1 = fully outside
    visibility: float                    # share of the box surface not hidden (depth test), 0..1
    edges_px: list[Segment2D]            # near-plane-clipped 2D edge segments for drawing
    crop_points_m: np.ndarray            # (M,3) float32 scene points inside the box, camera frame
    crop_colors: np.ndarray              # (M,3) uint8
    # share of the box's camera-facing surface *inside the image* that the depth image does not
    # hide (occlusion apart from truncation; 0 when the box is not in the image)
    visible_fraction: float = float("nan")

    @property
    def points_in_box(self) -> int:
        return int(self.crop_points_m.shape[0])


@dataclass
class ViewLabels:
    """Everything a saved view needs: the scene cloud (camera frame) and each object's labels."""

    stamp_ns: int
    T_world_camera: np.ndarray
    intrinsics: CameraIntrinsics
    scene_points_m: np.ndarray           # (N,3) float32, camera frame
    scene_colors: np.ndarray             # (N,3) uint8
    objects: list[ObjectViewLabel]
    cloud_stride: int = 1                # the scene cloud took every cloud_stride-th pixel


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite 4x4 transform, got shape {T.shape}")
    return T


def label_object(obj: LabeledObject, T_world_camera: np.ndarray, depth_mm: np.ndarray,
                 intr: CameraIntrinsics, scene_points_m: np.ndarray, scene_colors: np.ndarray,
                 margin_m: npt.ArrayLike = (0.03, 0.03, 0.02)) -> ObjectViewLabel:
    """Labels of one object for a camera at ``T_world_camera`` (see :func:`label_view`)."""
    T_world_camera = _check_pose("T_world_camera", T_world_camera)
    T_world_object = _check_pose(f"T_world_object of '{obj.name}'", obj.T_world_object)
    T_camera_object = invert_T(T_world_camera) @ T_world_object
    corners_world = obj.cuboid_world.corners()
    corners_camera = apply_T(invert_T(T_world_camera), corners_world)
    proj = project_box(corners_camera, intr)
    in_box = crop_mask(scene_points_m, T_camera_object, obj.dimensions_m, margin_m)
    cuboid_camera = Cuboid(obj.dimensions_m, T_camera_object, obj.method)
    return ObjectViewLabel(
        object=obj,
        T_camera_object=T_camera_object,
        corners_world_m=corners_world,
        corners_camera_m=corners_camera,
        corners_px=np.asarray(proj.corners_px, dtype=np.float64),
        in_front=np.asarray(proj.in_front, dtype=bool),
        box_2d_px=None if proj.box_2d_px is None else [float(v) for v in proj.box_2d_px],
        truncation=float(proj.truncation),
        visibility=float(visibility(cuboid_camera, depth_mm, intr)),
        edges_px=list(proj.edges_px),
        crop_points_m=scene_points_m[in_box],
        crop_colors=scene_colors[in_box],
        visible_fraction=float(visibility(cuboid_camera, depth_mm, intr, in_image_only=True)),
    )


def label_view(objects: list[LabeledObject], frame: RGBDFrame, T_world_camera: np.ndarray,
               margin_m: npt.ArrayLike = (0.03, 0.03, 0.02), cloud_stride: int = 1) -> ViewLabels:
    """Label every object in one RGB-D frame taken with the camera at ``T_world_camera``.

    The scene cloud is built once (camera frame, metres) and each object's crop is the
    points inside its box grown by ``margin_m`` (length, width, height; metres).
    """
    T_world_camera = _check_pose("T_world_camera", T_world_camera)
    intr = frame.intrinsics
    depth = np.asarray(frame.depth_mm)
    color = np.asarray(frame.color_rgb)
    if depth.shape != (intr.height, intr.width) or depth.dtype != np.uint16:
        raise ValueError(f"depth must be uint16 ({intr.height}, {intr.width}), got {depth.dtype} {depth.shape}")
    if color.shape != (intr.height, intr.width, 3) or color.dtype != np.uint8:
        raise ValueError(f"color must be uint8 ({intr.height}, {intr.width}, 3), got {color.dtype} {color.shape}")
    points, colors = rgbd_to_cloud(color, depth, intr, stride=cloud_stride)
    labels = [label_object(o, T_world_camera, depth, intr, points, colors, margin_m) for o in objects]
    return ViewLabels(int(frame.stamp_ns), T_world_camera, intr, points, colors, labels, cloud_stride)


HIDDEN_BELOW = 0.05   # a known object less visible than this (in the image) is not labeled in a view


def label_known(taught: list[LabeledObject], known: list[LabeledObject], frame: RGBDFrame,
                T_world_camera: np.ndarray, margin_m: npt.ArrayLike = (0.03, 0.03, 0.02),
                hidden_below: float = HIDDEN_BELOW) -> ViewLabels:
    """Labels of a view for the objects being taught (labeled unless their box is wholly out of the
    image) and every other known object that is in the image and not hidden: a known object whose box
    is out of the image, or whose in-image surface the depth image hides (``visible_fraction`` below
    ``hidden_below``: behind a wall or another object), is left out of the view."""
    labels = label_view([*taught, *known], frame, T_world_camera, margin_m=margin_m)
    n = len(taught)
    keep = [lb for lb in labels.objects[:n] if lb.box_2d_px is not None] + [
        lb for lb in labels.objects[n:] if lb.box_2d_px is not None and lb.visible_fraction >= hidden_below]
    labels.objects = keep
    return labels
