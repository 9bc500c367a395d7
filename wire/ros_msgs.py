"""labelbot's own ROS 2 topics as CDR (docs/ros2.md): the dialog state, the 3D boxes.

* state: ``std_msgs/msg/String`` whose ``data`` is the JSON of ``labelbot/dialog_state/v1``;
* the corrected trajectory: ``nav_msgs/msg/Path`` of ``PoseStamped`` (RTAB-Map's optimized path, as a
  bridge delivers it), each pose stamped with its own time;
* boxes: ``visualization_msgs/msg/MarkerArray`` (one CUBE and one TEXT marker per object, ids 2k and
  2k+1, namespace ``labelbot``) or ``vision_msgs/msg/Detection3DArray`` (class_id = the spoken name,
  id = the object id), both in the map frame.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from labelbot.wire.rmw_zenoh import typestore
from labelbot.wire.spatial import matrix_from_quat, quat_from_matrix

STRING = "std_msgs/msg/String"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
DETECTION3D_ARRAY = "vision_msgs/msg/Detection3DArray"
BOX_TYPES = (MARKER_ARRAY, DETECTION3D_ARRAY)
PATH = "nav_msgs/msg/Path"


@dataclass(frozen=True)
class Box:
    """One known object: its id, spoken name, size (x, y, z) and pose in the map."""

    id: str
    name: str
    dimensions_m: tuple[float, float, float]
    T_world_object: np.ndarray


def string_to_cdr(text: str) -> bytes:
    store = typestore()
    return bytes(store.serialize_cdr(store.types[STRING](data=str(text)), STRING))


def string_from_cdr(payload: bytes) -> str:
    m: Any = typestore().deserialize_cdr(bytes(payload), STRING)
    return str(m.data)


def _header(stamp_ns: int, frame_id: str) -> Any:
    t = typestore().types
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id)


def _pose(T: np.ndarray) -> Any:
    t = typestore().types
    T = np.asarray(T, float)
    x, y, z, w = quat_from_matrix(T[:3, :3])
    return t["geometry_msgs/msg/Pose"](position=t["geometry_msgs/msg/Point"](x=float(T[0, 3]), y=float(T[1, 3]),
                                                                             z=float(T[2, 3])),
                                       orientation=t["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y),
                                                                                     z=float(z), w=float(w)))


ARROW, CUBE, LINE_STRIP, TEXT = 0, 1, 4, 9          # visualization_msgs/Marker types
ADD, DELETEALL = 0, 3


def _marker(header: Any, ns: str, mid: int, kind: int, T: np.ndarray, scale: tuple[float, float, float],
            rgba: tuple[float, float, float, float], text: str = "", points: Sequence[Sequence[float]] = (),
            action: int = ADD) -> Any:
    """One visualization_msgs/Marker (every field set, as a Jazzy peer expects)."""
    t = typestore().types
    vec, pt = t["geometry_msgs/msg/Vector3"], t["geometry_msgs/msg/Point"]
    return t["visualization_msgs/msg/Marker"](
        header=header, ns=ns, id=int(mid), type=int(kind), action=int(action), pose=_pose(T),
        scale=vec(x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
        color=t["std_msgs/msg/ColorRGBA"](r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3])),
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False,
        points=[pt(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in points], colors=[],
        texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](header=header, format="", data=np.zeros(0, np.uint8)),
        uv_coordinates=[], text=text, mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False)


def _yaw_T(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    T[:3, 3] = [x, y, z]
    return T


# a face's outward normal in the object frame, for the plan's face markers (the names of labelbot's scan.json)
FACE_AXES = {"+x": (0, 1.0), "-x": (0, -1.0), "+y": (1, 1.0), "-y": (1, -1.0), "+z": (2, 1.0)}


def stop_rgba(k: int, next_stop: int, refused: set[int]) -> tuple[float, float, float, float]:
    """A plan's stop colour: red refused by the base, grey visited, yellow the next, cyan ahead."""
    if k in refused:
        return (0.9, 0.1, 0.1, 1.0)
    if k < next_stop:
        return (0.6, 0.6, 0.6, 0.8)
    return (1.0, 0.85, 0.1, 1.0) if k == next_stop else (0.1, 0.8, 0.9, 1.0)


def coverage_rgba(share: float, target: float) -> tuple[float, float, float, float]:
    """A face's colour by the share of it seen: red (none) through orange, green once covered."""
    if share >= target:
        return (0.1, 0.85, 0.2, 0.8)
    return (0.9, 0.2 + 0.6 * share / max(target, 1e-6), 0.1, 0.8)


def _face_markers(header: Any, plan: dict, start_id: int) -> list[Any]:
    """A thin plate on each target face, red (unseen) through orange to green (covered)."""
    out: list[Any] = []
    cov = plan.get("coverage") or {}
    target = float(plan.get("coverage_target", 0.9))
    for obj in plan.get("targets") or []:
        T = np.asarray(obj["T_world_object"], float)
        dims = np.asarray(obj["dimensions_m"], float)
        faces = (cov.get(obj["id"]) or {}).get("faces") or {}
        for name, (axis, sign) in FACE_AXES.items():
            offset = np.zeros(3)
            offset[axis] = sign * dims[axis] / 2.0
            Tf = T.copy()
            Tf[:3, 3] = T[:3, :3] @ offset + T[:3, 3]
            size = dims.copy()
            size[axis] = 0.01
            out.append(_marker(header, "labelbot_plan_faces", start_id + len(out), CUBE, Tf, tuple(size),
                               coverage_rgba(float(faces.get(name, 0.0)), target), text=f"{obj['id']} {name}"))
    return out


def plan_to_cdr(plan: dict, stamp_ns: int, frame_id: str = "map") -> bytes:
    """The scan's plan (the scan_plan key's JSON, docs/messages.md) as a MarkerArray: first a DELETEALL, then an
    ARROW per stop (grey: visited, yellow: the next, cyan: ahead, red: refused by the base) with its number as
    TEXT, a LINE_STRIP from the next stop through the ones ahead, and each target face as a plate coloured by
    its coverage. A finished scan: the DELETEALL only."""
    store = typestore()
    header = _header(stamp_ns, frame_id)
    markers = [_marker(header, "labelbot_plan", 0, ARROW, np.eye(4), (0.0, 0.0, 0.0), (0, 0, 0, 0), action=DELETEALL)]
    if plan.get("active"):
        nxt = plan.get("next_stop") or 0
        refused = set(plan.get("refused") or [])
        ahead = []
        for s in plan.get("stops") or []:
            k = int(s["stop"])
            rgba = stop_rgba(k, nxt, refused)
            T = _yaw_T(s["x_m"], s["y_m"], 0.05, s["yaw_rad"])
            markers.append(_marker(header, "labelbot_plan", 2 * k, ARROW, T, (0.35, 0.06, 0.06), rgba))
            markers.append(_marker(header, "labelbot_plan", 2 * k + 1, TEXT, _yaw_T(s["x_m"], s["y_m"], 0.3, 0.0),
                                   (0.0, 0.0, 0.12), (1, 1, 1, 1), text=str(k)))
            if k >= nxt and k not in refused:
                ahead.append((s["x_m"], s["y_m"], 0.05))
        if len(ahead) > 1:
            markers.append(_marker(header, "labelbot_plan", 1, LINE_STRIP, np.eye(4), (0.03, 0.0, 0.0),
                                   (0.1, 0.8, 0.9, 0.8), points=ahead))
        markers += _face_markers(header, plan, 10_000)
    t = store.types
    return bytes(store.serialize_cdr(t[MARKER_ARRAY](markers=markers), MARKER_ARRAY))


def boxes_to_cdr(boxes: Sequence[Box], stamp_ns: int, msgtype: str = MARKER_ARRAY, frame_id: str = "map") -> bytes:
    """The boxes as one MarkerArray or Detection3DArray."""
    store = typestore()
    t = store.types
    header = _header(stamp_ns, frame_id)
    vec = t["geometry_msgs/msg/Vector3"]
    if msgtype == MARKER_ARRAY:
        markers = []
        for k, b in enumerate(boxes):
            dx, dy, dz = (float(v) for v in b.dimensions_m)
            markers.append(_marker(header, "labelbot", 2 * k, CUBE, b.T_world_object, (dx, dy, dz),
                                   (0.1, 0.8, 0.3, 0.5), text=b.id))
            markers.append(_marker(header, "labelbot", 2 * k + 1, TEXT, b.T_world_object, (0.0, 0.0, 0.06),
                                   (1.0, 1.0, 1.0, 1.0), text=b.name))
        return bytes(store.serialize_cdr(t[MARKER_ARRAY](markers=markers), MARKER_ARRAY))
    if msgtype == DETECTION3D_ARRAY:
        pwc = t["geometry_msgs/msg/PoseWithCovariance"]
        dets = []
        for b in boxes:
            pose = _pose(b.T_world_object)
            hyp = t["vision_msgs/msg/ObjectHypothesisWithPose"](
                hypothesis=t["vision_msgs/msg/ObjectHypothesis"](class_id=b.name, score=1.0),
                pose=pwc(pose=pose, covariance=np.zeros(36)))
            dx, dy, dz = (float(v) for v in b.dimensions_m)
            bbox = t["vision_msgs/msg/BoundingBox3D"](center=pose, size=vec(x=dx, y=dy, z=dz))
            dets.append(t["vision_msgs/msg/Detection3D"](header=header, results=[hyp], bbox=bbox, id=b.id))
        return bytes(store.serialize_cdr(t[DETECTION3D_ARRAY](header=header, detections=dets), DETECTION3D_ARRAY))
    raise ValueError(f"boxes are one of {', '.join(BOX_TYPES)}, not {msgtype!r}")


def path_to_cdr(stamps_ns: Sequence[int], poses: Sequence[np.ndarray], stamp_ns: int, frame_id: str = "map") -> bytes:
    """A trajectory (one 4x4 pose per stamp) as a ``nav_msgs/msg/Path`` of ``PoseStamped``."""
    store = typestore()
    t = store.types
    if len(stamps_ns) != len(poses):
        raise ValueError(f"{len(stamps_ns)} stamps for {len(poses)} poses")
    stamped = [t["geometry_msgs/msg/PoseStamped"](header=_header(int(s), frame_id), pose=_pose(T))
               for s, T in zip(stamps_ns, poses)]
    return bytes(store.serialize_cdr(t[PATH](header=_header(stamp_ns, frame_id), poses=stamped), PATH))


def path_from_cdr(payload: bytes) -> tuple[int, str, list[int], list[np.ndarray]]:
    """``(stamp_ns, frame_id, stamps_ns, poses)`` of a ``nav_msgs/msg/Path``; ValueError when a pose
    has no rotation (a zero quaternion) or is not finite."""
    m: Any = typestore().deserialize_cdr(bytes(payload), PATH)
    stamps, poses = [], []
    for k, ps in enumerate(m.poses):
        p, o = ps.pose.position, ps.pose.orientation
        T = np.eye(4)
        try:
            T[:3, :3] = matrix_from_quat([o.x, o.y, o.z, o.w])
        except ValueError as exc:
            raise ValueError(f"path pose {k}: {exc}") from None
        T[:3, 3] = [p.x, p.y, p.z]
        if not np.all(np.isfinite(T)):
            raise ValueError(f"path pose {k} is not finite")
        stamps.append(int(ps.header.stamp.sec) * 1_000_000_000 + int(ps.header.stamp.nanosec))
        poses.append(T)
    return (int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec), str(m.header.frame_id),
            stamps, poses)
