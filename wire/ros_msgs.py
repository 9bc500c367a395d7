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
from labelbot.wire.spatial import quat_from_matrix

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


def boxes_to_cdr(boxes: Sequence[Box], stamp_ns: int, msgtype: str = MARKER_ARRAY, frame_id: str = "map") -> bytes:
    """The boxes as one MarkerArray or Detection3DArray."""
    store = typestore()
    t = store.types
    header = _header(stamp_ns, frame_id)
    vec = t["geometry_msgs/msg/Vector3"]
    if msgtype == MARKER_ARRAY:
        color = t["std_msgs/msg/ColorRGBA"]
        dur = t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
        Marker = t["visualization_msgs/msg/Marker"]
        markers = []
        for k, b in enumerate(boxes):
            common = dict(header=header, ns="labelbot", action=0, pose=_pose(b.T_world_object), lifetime=dur,
                          frame_locked=False, points=[], colors=[], texture_resource="",
                          texture=t["sensor_msgs/msg/CompressedImage"](header=header, format="", data=np.zeros(0, np.uint8)),
                          uv_coordinates=[], mesh_resource="",
                          mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
                          mesh_use_embedded_materials=False)
            dx, dy, dz = (float(v) for v in b.dimensions_m)
            markers.append(Marker(id=2 * k, type=1, scale=vec(x=dx, y=dy, z=dz),
                                  color=color(r=0.1, g=0.8, b=0.3, a=0.5), text=b.id, **common))
            markers.append(Marker(id=2 * k + 1, type=9, scale=vec(x=0.0, y=0.0, z=0.06),
                                  color=color(r=1.0, g=1.0, b=1.0, a=1.0), text=b.name, **common))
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
    from labelbot.wire.spatial import matrix_from_quat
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
