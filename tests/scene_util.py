"""A tiny ray-cast RGB-D renderer for dataset/export tests: a floor (world z = 0) and boxes on it.

World REP-103 (z up), camera optical frame (x right, y down, z forward), pinhole without distortion.
"""
from __future__ import annotations

import numpy as np

from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.wire.spatial import apply_T, invert_T, make_T, rot_x, rot_z
from labelbot.wire.types import CameraIntrinsics, RGBDFrame

# Optical axes of a level camera looking along world +x: x_c = -y_w, y_c = -z_w, z_c = +x_w.
R_WORLD_LEVEL_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
FACE_COLORS = np.array([[200, 40, 40], [40, 160, 60], [60, 60, 210], [210, 180, 30], [150, 50, 170],
                        [30, 170, 170]], dtype=np.uint8)


def intrinsics(width: int = 320, height: int = 240, f_px: float = 260.0) -> CameraIntrinsics:
    return CameraIntrinsics.from_pinhole(width, height, f_px, f_px, (width - 1) / 2.0, (height - 1) / 2.0)


def camera_pose(x_m: float, y_m: float, height_m: float, yaw_rad: float, pitch_down_rad: float = 0.0) -> np.ndarray:
    """``T_world_camera`` of a camera at (x, y, height) looking along yaw, pitched down."""
    R = rot_z(yaw_rad) @ R_WORLD_LEVEL_CAMERA @ rot_x(-pitch_down_rad)
    return make_T(R, [x_m, y_m, height_m])


def box_on_floor(name: str, dims_m, x_m: float, y_m: float, yaw_rad: float, owner: str = "",
                 place: str = "", T_world_camera_at_label: np.ndarray | None = None) -> LabeledObject:
    """An upright box standing on the floor, with its feature points in the labeling camera frame."""
    dims = np.asarray(dims_m, dtype=np.float64)
    T_world_object = make_T(rot_z(yaw_rad), [x_m, y_m, dims[2] / 2.0])
    cub = Cuboid(dims, T_world_object, "default")
    T_wc = camera_pose(x_m - 1.5, y_m, 1.0, 0.0, 0.4) if T_world_camera_at_label is None else T_world_camera_at_label
    c = apply_T(invert_T(T_wc), cub.corners())
    points = {"P0": c[0], "P1": c[4], "P2": c[5], "P3": c[6],
              "Aux1": c[4] + 0.3 * (c[5] - c[4]), "Aux2": c[4] + 0.7 * (c[5] - c[4])}
    return LabeledObject(id=name, name=name, owner=owner, place=place, cuboid_world=cub, method="default",
                         feature_points_camera=points, T_world_camera_at_label=T_wc,
                         details={"samples": {"P1": [c[4].tolist()] * 2}})


def _ray_box(origin: np.ndarray, dirs: np.ndarray, T_world_object: np.ndarray, half: np.ndarray):
    """Distance along each ray to an oriented box (inf when missed) and the face hit (0..5)."""
    T_ow = invert_T(T_world_object)
    o = T_ow[:3, :3] @ origin + T_ow[:3, 3]
    d = dirs @ T_ow[:3, :3].T
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o) / d
        t2 = (half - o) / d
    t_near = np.nanmax(np.minimum(t1, t2), axis=1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=1)
    hit = (t_near <= t_far) & (t_near > 0)
    axis = np.argmax(np.nan_to_num(np.minimum(t1, t2), nan=-np.inf), axis=1)
    face = axis * 2 + (d[np.arange(len(d)), axis] < 0)
    return np.where(hit, t_near, np.inf), face


def render(objects: list[LabeledObject], T_world_camera: np.ndarray, intr: CameraIntrinsics,
           stamp_ns: int = 0) -> RGBDFrame:
    """Color and depth (uint16 mm along the optical axis) of the floor and the objects' boxes."""
    v, u = np.mgrid[0:intr.height, 0:intr.width]
    rays_c = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u, float)], -1).reshape(-1, 3)
    R, origin = T_world_camera[:3, :3], T_world_camera[:3, 3]
    dirs = rays_c @ R.T                              # world directions, scaled so camera z = 1
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(dirs[:, 2] < 0, -origin[2] / dirs[:, 2], np.inf)
    best = t_floor
    with np.errstate(invalid="ignore"):
        floor_xy = np.nan_to_num((origin + t_floor[:, None] * dirs)[:, :2], nan=0.0, posinf=0.0, neginf=0.0)
    checker = (np.floor(floor_xy * 4).sum(1) % 2) == 0
    color = np.where(checker[:, None], np.array([120, 120, 120], np.uint8), np.array([90, 90, 90], np.uint8))
    color = np.where(np.isfinite(t_floor)[:, None], color, np.array([10, 10, 30], np.uint8)).astype(np.uint8)
    for k, obj in enumerate(objects):
        t_box, face = _ray_box(origin, dirs, obj.T_world_object, obj.dimensions_m / 2.0)
        nearer = t_box < best
        best = np.where(nearer, t_box, best)
        color[nearer] = FACE_COLORS[(face[nearer] + k) % len(FACE_COLORS)]
    depth_mm = np.where(np.isfinite(best) & (best < 10.0), np.round(best * 1000.0), 0).astype(np.uint16)
    return RGBDFrame(stamp_ns, color.reshape(intr.height, intr.width, 3),
                     depth_mm.reshape(intr.height, intr.width), intr)
