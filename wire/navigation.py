"""Nav2's messages as labelbot speaks them (docs/messages.md): the floor's occupancy grid and a goal's result.

* ``nav_msgs/msg/OccupancyGrid``: what a map server publishes on ``/map`` and Nav2's costmaps on
  ``/global_costmap/costmap`` (0 free .. 100 occupied, -1 unknown; a costmap's 99 is "inscribed", its 100
  "lethal"), and what labelbot publishes of its own grid. :class:`OccupancyGrid` holds one; ``cells[row, col]``
  is the message's ``data[col + row * width]``, so a row runs along the grid's x axis.
* ``action_msgs/msg/GoalStatusArray``: the status topic of Nav2's ``navigate_to_pose`` action
  (``/navigate_to_pose/_action/status``): the base's verdict on a goal (succeeded, canceled, aborted). A goal
  labelbot sent carries its goal id in the UUID (``b"labelbot"`` + the id as 8 big-endian bytes); a reason the
  message has no field for (why the simulated base aborted) travels in the zenoh attachment as JSON.

Every decoder checks what a hostile or broken publisher could send (sizes that disagree, a grid too large to
hold, non-finite numbers) and raises :class:`~labelbot.wire.messages.MessageError` with one line saying what.
"""
from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labelbot.wire.messages import MessageError, stamp_ns_of, typestore
from labelbot.wire.spatial import matrix_from_quat, quat_from_matrix

OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
GOAL_STATUS_ARRAY = "action_msgs/msg/GoalStatusArray"
MAX_GRID_CELLS = 4096 * 4096        # a larger grid is refused before it is allocated (a 200 m map at 5 cm)
GOAL_UUID_PREFIX = b"labelbot"

# action_msgs/msg/GoalStatus codes and the words labelbot uses for them
GOAL_STATUS_NAMES: dict[int, str] = {0: "unknown", 1: "accepted", 2: "executing", 3: "canceling", 4: "succeeded",
                                     5: "canceled", 6: "aborted"}
GOAL_STATUS_CODES: dict[str, int] = {v: k for k, v in GOAL_STATUS_NAMES.items()}
GOAL_ENDED = ("succeeded", "canceled", "aborted")


@dataclass(frozen=True)
class OccupancyGrid:
    """A grid of the floor in the map frame, as ``nav_msgs/msg/OccupancyGrid`` holds it.

    ``cells`` is ``(height, width)`` int8: -1 unknown, 0 free .. 100 occupied. ``origin_xy_yaw`` is the map
    pose of cell (0, 0)'s outer corner; cell ``(row, col)``'s centre lies ``((col + 0.5) * resolution_m,
    (row + 0.5) * resolution_m)`` from it along the grid's axes.
    """

    stamp_ns: int
    resolution_m: float
    origin_xy_yaw: tuple[float, float, float]
    cells: np.ndarray
    frame_id: str = "map"

    @property
    def width(self) -> int:
        return int(self.cells.shape[1])

    @property
    def height(self) -> int:
        return int(self.cells.shape[0])

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rows, cols)`` (int, may lie outside the grid) of map points ``xy`` (N, 2)."""
        x0, y0, yaw = self.origin_xy_yaw
        d = np.asarray(xy, float).reshape(-1, 2) - [x0, y0]
        c, s = math.cos(yaw), math.sin(yaw)
        gx, gy = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
        return (np.floor(gy / self.resolution_m).astype(np.int64), np.floor(gx / self.resolution_m).astype(np.int64))

    def values_at(self, xy: np.ndarray) -> np.ndarray:
        """The cell value (-1 outside the grid) at each map point ``xy`` (N, 2)."""
        rows, cols = self.cell_of(xy)
        inside = (rows >= 0) & (rows < self.height) & (cols >= 0) & (cols < self.width)
        out = np.full(rows.shape, -1, np.int16)
        out[inside] = self.cells[rows[inside], cols[inside]]
        return out


def _header(stamp_ns: int, frame_id: str) -> Any:
    t = typestore().types
    if stamp_ns < 0:
        raise MessageError(f"stamp_ns must be >= 0, got {stamp_ns}")
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id)


def grid_to_cdr(grid: OccupancyGrid) -> bytes:
    """An :class:`OccupancyGrid` as a CDR ``nav_msgs/msg/OccupancyGrid``."""
    store = typestore()
    t = store.types
    cells = np.asarray(grid.cells)
    if cells.ndim != 2 or cells.dtype != np.int8:
        raise MessageError(f"grid cells must be int8 (height, width), got {cells.dtype} {cells.shape}")
    x0, y0, yaw = grid.origin_xy_yaw
    if not all(math.isfinite(v) for v in (x0, y0, yaw, grid.resolution_m)) or grid.resolution_m <= 0:
        raise MessageError(f"grid origin {grid.origin_xy_yaw} / resolution {grid.resolution_m} is not usable")
    T = np.eye(4)
    T[:2, :2] = [[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]]
    qx, qy, qz, qw = quat_from_matrix(T[:3, :3])
    pose = t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=float(x0), y=float(y0), z=0.0),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw))
    info = t["nav_msgs/msg/MapMetaData"](map_load_time=t["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                         resolution=float(grid.resolution_m), width=cells.shape[1],
                                         height=cells.shape[0], origin=pose)
    m = t[OCCUPANCY_GRID](header=_header(grid.stamp_ns, grid.frame_id), info=info,
                          data=np.ascontiguousarray(cells).reshape(-1))
    return bytes(store.serialize_cdr(m, OCCUPANCY_GRID))


def grid_from_cdr(payload: bytes) -> OccupancyGrid:
    """A CDR ``nav_msgs/msg/OccupancyGrid`` (a map server's, a costmap's, labelbot's) -> :class:`OccupancyGrid`.

    Refused with one line: a grid of more than :data:`MAX_GRID_CELLS` cells, data that does not match
    width x height, a resolution that is not a positive finite number, an origin that is not finite or not
    flat on the floor (the grid must lie in the map's x-y plane)."""
    try:
        m: Any = typestore().deserialize_cdr(bytes(payload), OCCUPANCY_GRID)
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds; the reason is the one line
        raise MessageError(f"not a CDR-encoded {OCCUPANCY_GRID} ({len(payload)} bytes): {exc}") from None
    info = m.info
    w, h, res = int(info.width), int(info.height), float(info.resolution)
    if w <= 0 or h <= 0 or w * h > MAX_GRID_CELLS:
        raise MessageError(f"OccupancyGrid of {w} x {h} cells: must be 1 .. {MAX_GRID_CELLS} cells")
    if not math.isfinite(res) or not 0 < res <= 10.0:
        raise MessageError(f"OccupancyGrid resolution {res!r} m: must be a number in (0, 10]")
    data = np.asarray(m.data, np.int8)
    if data.size != w * h:
        raise MessageError(f"OccupancyGrid data holds {data.size} cells, its info says {w} x {h} = {w * h}")
    p, o = info.origin.position, info.origin.orientation
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z)):
        raise MessageError("OccupancyGrid origin is not finite")
    try:
        R = matrix_from_quat([o.x, o.y, o.z, o.w])
    except ValueError as exc:
        raise MessageError(f"OccupancyGrid origin orientation: {exc}") from None
    if R[2, 2] < math.cos(math.radians(1.0)):
        raise MessageError("OccupancyGrid is tilted out of the map's x-y plane (its origin turns about x or y)")
    cells = data.reshape(h, w).copy()
    cells[(cells < -1)] = -1        # values outside -1..100 are read as unknown / occupied
    cells[cells > 100] = 100
    return OccupancyGrid(stamp_ns_of(m.header), res, (float(p.x), float(p.y), math.atan2(R[1, 0], R[0, 0])), cells,
                         str(m.header.frame_id))


# --- a goal's result ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GoalStatus:
    """One goal of a ``GoalStatusArray``: its labelbot goal id (None: a goal labelbot did not number, e.g. one
    Nav2's bt_navigator made from ``/goal_pose``), its UUID, status word and the stamp it was accepted."""

    goal_id: int | None
    uuid: bytes
    status: str
    accepted_ns: int
    reason: str | None = None


def goal_uuid(goal_id: int) -> bytes:
    """The 16-byte UUID labelbot gives its goal ``goal_id``."""
    return GOAL_UUID_PREFIX + int(goal_id).to_bytes(8, "big", signed=True)


def goal_status_to_cdr(statuses: Sequence[GoalStatus]) -> tuple[bytes, bytes | None]:
    """``(GoalStatusArray CDR, attachment JSON {"reasons": {goal_id: reason}} or None)``."""
    store = typestore()
    t = store.types
    out = []
    for s in statuses:
        if s.status not in GOAL_STATUS_CODES:
            raise MessageError(f"goal status {s.status!r} is not one of {', '.join(GOAL_STATUS_CODES)}")
        uuid = s.uuid if s.goal_id is None else goal_uuid(s.goal_id)
        sec, nsec = divmod(int(s.accepted_ns), 1_000_000_000)
        info = t["action_msgs/msg/GoalInfo"](goal_id=t["unique_identifier_msgs/msg/UUID"](
            uuid=np.frombuffer(uuid.ljust(16, b"\0")[:16], np.uint8).copy()),
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))
        out.append(t["action_msgs/msg/GoalStatus"](goal_info=info, status=GOAL_STATUS_CODES[s.status]))
    payload = bytes(store.serialize_cdr(t[GOAL_STATUS_ARRAY](status_list=out), GOAL_STATUS_ARRAY))
    reasons = {str(s.goal_id): s.reason for s in statuses if s.reason and s.goal_id is not None}
    return payload, (json.dumps({"reasons": reasons}).encode() if reasons else None)


def goal_status_from_cdr(payload: bytes, attachment: bytes | None = None) -> list[GoalStatus]:
    """A CDR ``action_msgs/msg/GoalStatusArray`` (+ labelbot's attachment of reasons) -> its goals."""
    try:
        m: Any = typestore().deserialize_cdr(bytes(payload), GOAL_STATUS_ARRAY)
    except Exception as exc:  # noqa: BLE001 - rosbags raises many kinds; the reason is the one line
        raise MessageError(f"not a CDR-encoded {GOAL_STATUS_ARRAY} ({len(payload)} bytes): {exc}") from None
    reasons: dict = {}
    if attachment:
        try:
            body = json.loads(bytes(attachment).decode("utf-8"))
            reasons = body.get("reasons") or {} if isinstance(body, dict) else {}
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise MessageError("goal status attachment is not JSON") from None
        if not isinstance(reasons, dict):
            raise MessageError("goal status attachment: reasons must be an object")
    out = []
    for s in m.status_list:
        uuid = bytes(np.asarray(s.goal_info.goal_id.uuid, np.uint8))
        gid = int.from_bytes(uuid[8:16], "big", signed=True) if uuid[:8] == GOAL_UUID_PREFIX else None
        status = GOAL_STATUS_NAMES.get(int(s.status))
        if status is None:
            raise MessageError(f"goal status code {int(s.status)} is not one of action_msgs' 0..6")
        reason = reasons.get(str(gid)) if gid is not None else None
        out.append(GoalStatus(gid, uuid, status, stamp_ns_of(s.goal_info), str(reason)[:200] if reason else None))
    return out
