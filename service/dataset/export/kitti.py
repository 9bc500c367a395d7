"""KITTI object layout: ``image_2/``, ``label_2/`` and ``calib/`` per frame ``000000``, ``000001``, ...

``type`` is the object's class name (one per distinct name, as in YOLO/COCO) with spaces as ``_``.
Label line (object devkit): ``type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y``.

KITTI's 3D boxes live in the *rectified* camera frame, whose y axis points along gravity: the
devkit builds the corners from (h, w, l, x, y, z, rotation_y) with a yaw about y only, and
projects them with P2 alone (R0_rect applies to velodyne points, not to labels). Our camera is
usually tilted, so each frame gets its own gravity-levelled frame L (x right, y down along
gravity, z the camera's forward axis made horizontal; origin at the camera), taken from the
view's ``T_world_camera`` (world z up), and the tilt goes into the projection:
``P2 = K · [R_camera_L | 0]`` (P0, P1, P3 the same). The boxes are expressed in L: KITTI's box
frame has x = length, y = down (height, origin at the *bottom* face centre), z = width, so with
``T_L_object = [R_camera_Lᵀ | 0] · T_camera_object``: ``location = T_L_object · (0, 0, −h/2)``,
``rotation_y = atan2(−a_z, a_x)`` with ``a`` the object's x axis in L, and
``alpha = rotation_y − atan2(x, z)`` (both wrapped to [−π, π]). This is exact for every box whose
up axis is the world's (the boxes we fit); a box tilted against gravity keeps only its yaw.
A level camera gets R_camera_L = I and P2 = [K | 0], the classic calibration.

``occluded`` comes from our visibility: ≥ 0.75 → 0, ≥ 0.35 → 1, else 2. ``truncated`` is our
truncation (0..1). Boxes use pixel centres (like P2) and are clipped to the image. Calib:
R0_rect = I, Tr_velo_to_cam = Tr_imu_to_velo = [I | 0] (so "velodyne" = the levelled frame L).
If the camera has lens distortion the images are undistorted (same K) and the 2D boxes
re-projected. ``frames.txt`` maps each KITTI frame to our view id; ``ImageSets/<split>.txt`` lists the
frames of each split (``train``, ``val``, ``test``), as the 3D detection toolkits read them.
"""
from __future__ import annotations

import math
import pathlib
from collections.abc import Iterable, Sequence

import cv2
import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.atomic import DatasetError, atomic_write_bytes, atomic_write_text
from labelbot.service.dataset.export.common import (
    ExportOptions,
    ExportSummary,
    class_index,
    class_names,
    iter_views,
    kept_objects,
    place_image,
)
from labelbot.service.dataset.session import Session
from labelbot.service.geometry.projection import project_box
from labelbot.wire.images import try_read_image
from labelbot.wire.types import CameraIntrinsics


def _wrap(a_rad: float) -> float:
    return float((a_rad + math.pi) % (2.0 * math.pi) - math.pi)


def kitti_type(name: str) -> str:
    """A one-token type: whitespace becomes ``_``, control characters go."""
    clean = "".join(c for c in str(name) if c.isprintable())
    return "_".join(clean.split()) or "object"


def occlusion_level(visibility: float) -> int:
    return 0 if visibility >= 0.75 else 1 if visibility >= 0.35 else 2


def levelled_rotation(T_world_camera: np.ndarray) -> np.ndarray:
    """``R_camera_L``: the gravity-levelled frame L of a camera (x right, y down along gravity,
    z = the camera's forward axis made horizontal) as columns in the camera frame."""
    R_wc = np.asarray(T_world_camera, dtype=np.float64)[:3, :3]
    down = R_wc.T @ np.array([0.0, 0.0, -1.0])          # gravity in the camera frame
    down /= np.linalg.norm(down)
    forward = np.array([0.0, 0.0, 1.0])
    if abs(float(forward @ down)) > 0.999:               # looking straight up or down: use image up
        forward = np.array([0.0, -1.0, 0.0]) * np.sign(float(down[2]))
    forward = forward - (forward @ down) * down
    forward /= np.linalg.norm(forward)
    right = np.cross(down, forward)
    return np.column_stack([right, down, forward])


def kitti_box_3d(T_camera_object: np.ndarray, dimensions_m: Iterable[float],
                 R_camera_L: np.ndarray | None = None) -> tuple[list[float], list[float], float]:
    """(h w l, bottom-centre location (levelled frame L, m), rotation_y) of one box; without
    ``R_camera_L`` the camera frame itself is taken as L."""
    T = np.asarray(T_camera_object, dtype=np.float64)
    if R_camera_L is not None:
        T_L = np.eye(4)
        T_L[:3, :3] = np.asarray(R_camera_L, dtype=np.float64).T
        T = T_L @ T
    length, width, height = (float(v) for v in dimensions_m)
    location = T[:3, :3] @ np.array([0.0, 0.0, -height / 2.0]) + T[:3, 3]
    a = T[:3, 0] / np.linalg.norm(T[:3, 0])
    return [height, width, length], location.tolist(), _wrap(math.atan2(-a[2], a[0]))


def devkit_corners(hwl: Sequence[float], location: npt.ArrayLike, rotation_y: float) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of a KITTI box in the camera frame, as the object devkit builds them."""
    h, w, l = hwl  # noqa: E741 - KITTI's own name for the length
    x = np.array([l, l, -l, -l, l, l, -l, -l]) / 2.0
    y = np.array([0, 0, 0, 0, -h, -h, -h, -h], dtype=np.float64)
    z = np.array([w, -w, -w, w, w, -w, -w, w]) / 2.0
    c, s = math.cos(rotation_y), math.sin(rotation_y)
    R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return (R @ np.vstack([x, y, z])).T + np.asarray(location, dtype=np.float64)


def calib_text(K: np.ndarray, R_camera_L: np.ndarray | None = None) -> str:
    """A KITTI calib file: ``P0..P3 = K · [R_camera_L | 0]``, R0_rect = I, the rest [I | 0]."""
    R = np.eye(3) if R_camera_L is None else np.asarray(R_camera_L, dtype=np.float64)
    P = np.asarray(K, dtype=np.float64) @ np.hstack([R, np.zeros((3, 1))])
    I34 = np.hstack([np.eye(3), np.zeros((3, 1))])

    def row(name: str, M: npt.ArrayLike) -> str:
        return name + ": " + " ".join(f"{v:.12e}" for v in np.asarray(M).ravel())

    lines = [row(f"P{i}", P) for i in range(4)] + [row("R0_rect", np.eye(3)), row("Tr_velo_to_cam", I34),
                                                     row("Tr_imu_to_velo", I34)]
    return "\n".join(lines) + "\n"


def export_kitti(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:

    for sub in ("image_2", "label_2", "calib"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
    cam = session.camera
    distorted = bool(np.any(cam.distortion))
    pinhole = CameraIntrinsics(cam.width, cam.height, cam.K)
    names = class_names(session, options)
    summary = ExportSummary("kitti", out_dir)
    frames = []
    sets: dict[str, list[str]] = {s: [] for s in options.split_names()}
    for k, (view, data) in enumerate(iter_views(session, options, "kitti")):
        frame = f"{k:06d}"
        frames.append(f"{frame} {view.id}")
        sets[options.split_of(view.id)].append(frame)
        if distorted:
            bgr = try_read_image(view.color_path)
            if bgr is None:
                raise DatasetError(f"view {view.id}: cannot read {view.color_path}")
            ok, buf = cv2.imencode(".png", cv2.undistort(bgr, cam.K, cam.distortion))
            atomic_write_bytes(out_dir / "image_2" / f"{frame}.png", buf.tobytes())
        else:
            place_image(view.color_path, out_dir / "image_2" / f"{frame}.png", options.link)
        R_camera_L = levelled_rotation(np.asarray(data.get("T_world_camera", view.T_world_camera), float))
        lines = []
        for entry in kept_objects(data, options):
            T_co = np.asarray(entry["T_camera_object"], dtype=np.float64)
            if T_co[2, 3] <= 0:
                continue
            box = entry["box_2d_px"]
            if distorted:
                box = project_box(np.asarray(entry["corners_camera_m"], float), pinhole).box_2d_px
                if box is None:
                    continue
            x1, y1 = max(0.0, box[0]), max(0.0, box[1])
            x2, y2 = min(cam.width - 1.0, box[2]), min(cam.height - 1.0, box[3])
            hwl, loc, ry = kitti_box_3d(T_co, entry["dimensions_m"], R_camera_L)
            alpha = _wrap(ry - math.atan2(loc[0], loc[2]))
            values = [float(entry.get("truncation", 0.0)), occlusion_level(float(entry.get("visibility", 0.0))),
                      alpha, x1, y1, x2, y2, *hwl, *loc, ry]
            typ = kitti_type(names[class_index(names, entry["name"])])
            lines.append(typ + " " + f"{values[0]:.4f} {values[1]:d} " +
                         " ".join(f"{v:.4f}" for v in values[2:]))
        atomic_write_text(out_dir / "label_2" / f"{frame}.txt", "".join(line + "\n" for line in lines))
        atomic_write_text(out_dir / "calib" / f"{frame}.txt", calib_text(cam.K, R_camera_L))
        summary.images += 1
        summary.annotations += len(lines)
    atomic_write_text(out_dir / "frames.txt", "".join(f + "\n" for f in frames))
    (out_dir / "ImageSets").mkdir(exist_ok=True)
    for split, listed in sets.items():
        atomic_write_text(out_dir / "ImageSets" / f"{split}.txt", "".join(f + "\n" for f in listed))
    return summary
