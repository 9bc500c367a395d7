"""The scan's floor grid and plan as Foxglove draws them (the live server's ``/labelbot/floor_grid`` and
``/labelbot/scan_plan``, docs/foxglove.md): the grid as a ``foxglove.Grid`` with a colour per cell (occupied
dark, free light and faint, unknown clear), the plan as a ``foxglove.SceneUpdate`` with an arrow per stop
(grey visited, yellow next, cyan ahead, red refused by the base), its number, and each target face as a plate
from red (unseen) to green (covered), as ``ros_msgs.plan_to_cdr`` draws them for RViz.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    Grid,
    PackedElementField,
    PackedElementFieldNumericType,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    TextPrimitive,
    Vector2,
    Vector3,
)

from labelbot.service.dataset.export.mcap import _pose
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.ros_msgs import FACE_AXES, coverage_rgba, stop_rgba

WORLD_FRAME = "world"           # the live server's map frame (foxglove_live.WORLD_FRAME)


def grid_message(grid: OccupancyGrid, timestamp: Any) -> Any:
    """A foxglove.Grid of an occupancy grid, RGBA per cell."""

    rgba = np.zeros((*grid.cells.shape, 4), np.uint8)
    rgba[grid.cells >= 65] = (30, 30, 30, 230)
    free = (grid.cells >= 0) & (grid.cells < 65)
    rgba[free] = (200, 230, 255, 70)
    x0, y0, yaw = grid.origin_xy_yaw
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:2, 3] = [x0, y0]
    u8 = PackedElementFieldNumericType.Uint8
    fields = [PackedElementField(name=n, offset=i, type=u8) for i, n in enumerate(("red", "green", "blue", "alpha"))]
    return Grid(timestamp=timestamp, frame_id=WORLD_FRAME, pose=_pose(T), column_count=grid.width,
                cell_size=Vector2(x=grid.resolution_m, y=grid.resolution_m), row_stride=grid.width * 4, cell_stride=4,
                fields=fields, data=rgba.tobytes())


def plan_scene(plan: dict, timestamp: Any) -> Any:
    """A foxglove.SceneUpdate of the scan_plan key's JSON (docs/messages.md); a finished scan deletes it."""

    if not plan.get("active"):
        return SceneUpdate(deletions=[SceneEntityDeletion(timestamp=timestamp, type=SceneEntityDeletionType.All,
                                                          id="")])
    nxt, refused = int(plan.get("next_stop") or 0), set(plan.get("refused") or [])
    arrows, texts = [], []
    for s in plan.get("stops") or []:
        k = int(s["stop"])
        T = np.eye(4)
        c, sn = np.cos(s["yaw_rad"]), np.sin(s["yaw_rad"])
        T[:2, :2] = [[c, -sn], [sn, c]]
        T[:3, 3] = [s["x_m"], s["y_m"], 0.05]
        r, g, b, a = stop_rgba(k, nxt, refused)
        arrows.append(ArrowPrimitive(pose=_pose(T), shaft_length=0.25, shaft_diameter=0.05, head_length=0.1,
                                     head_diameter=0.1, color=Color(r=r, g=g, b=b, a=a)))
        T[:3, 3] = [s["x_m"], s["y_m"], 0.3]
        texts.append(TextPrimitive(pose=_pose(T), billboard=True, font_size=14.0, scale_invariant=True,
                                   color=Color(r=1.0, g=1.0, b=1.0, a=1.0), text=str(k)))
    cubes = []
    target = float(plan.get("coverage_target", 0.9))
    for obj in plan.get("targets") or []:
        T0, dims = np.asarray(obj["T_world_object"], float), np.asarray(obj["dimensions_m"], float)
        faces = ((plan.get("coverage") or {}).get(obj["id"]) or {}).get("faces") or {}
        for name, (axis, sign) in FACE_AXES.items():
            Tf = T0.copy()
            off = np.zeros(3)
            off[axis] = sign * dims[axis] / 2.0
            Tf[:3, 3] = T0[:3, :3] @ off + T0[:3, 3]
            size = dims.copy()
            size[axis] = 0.01
            r, g, b, a = coverage_rgba(float(faces.get(name, 0.0)), target)
            cubes.append(CubePrimitive(pose=_pose(Tf), size=Vector3(x=size[0], y=size[1], z=size[2]),
                                       color=Color(r=r, g=g, b=b, a=a)))
    entity = SceneEntity(timestamp=timestamp, frame_id=WORLD_FRAME, id="scan_plan", arrows=arrows, texts=texts,
                         cubes=cubes)
    return SceneUpdate(entities=[entity])
