"""The dataset on disk: one folder per labeling session (layout in docs/dataset.md).

``SessionWriter`` saves views crash-safely: each view is written into a hidden temp folder,
renamed into place when complete, and only then listed in ``dataset.json`` (itself replaced
atomically). A killed writer therefore leaves a loadable session; the next writer removes
leftovers and continues the view numbering. ``load_session`` reads a session and refuses
any path in the index that would lead outside the session folder.
"""
from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import datetime as _dt
import fcntl
import json
import math
import os
import pathlib
import re
import secrets
import shutil
import time
import unicodedata
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from labelbot.service.dataset.atomic import TEMP_PREFIX, DatasetError, atomic_write_bytes, atomic_write_json, fsync_dir
from labelbot.service.dataset.instances import INSTANCES_FILE, encode_instances, mask_entry, view_instances
from labelbot.service.dataset.labeling import LabeledObject, ObjectViewLabel, ViewLabels, label_view
from labelbot.service.dataset.ply import pack_vertices, ply_header, read_ply, write_ply
from labelbot.service.dataset.preview import draw_preview
from labelbot.service.geometry.cloud import rgbd_to_cloud
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.wire.images import try_read_image
from labelbot.wire.types import CameraIntrinsics, RGBDFrame, label_text_problem

__all__ = ["DatasetError", "Session", "SessionView", "SessionWriter", "load_session", "sanitize_name",
           "FORMAT", "VERSION"]

FORMAT = "labelbot-dataset"
VERSION = 1
INDEX = "dataset.json"
VIEW_FILES = ("color.png", "depth.png", "preview.jpg", "labels.json")
# the whole scene's cloud is depth + color + intrinsics: written per view only with scene_cloud = "ply"
# (as sessions before 2026-12-15 always did); otherwise rebuilt on demand (SessionView.scene_cloud,
# `labelbot export --format ply`), point for point the same
SCENE_CLOUD_MODES = ("on_demand", "ply")
# Names that must not become object ids: Windows device names, and files of a view folder.
RESERVED_NAMES = frozenset(
    {"con", "prn", "aux", "nul", "clock"} | {f"com{i}" for i in range(10)} | {f"lpt{i}" for i in range(10)}
    | {"scene", "labels", "color", "depth", "preview", "dataset"})
_SAFE_ID = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_-]{0,127}$")


# ---------------------------------------------------------------- repair

@dataclass(frozen=True)
class Repair:
    """What opening a session fixed: temp files/folders removed (relative path, bytes) and
    complete view folders adopted into the index (ids)."""

    removed: tuple[tuple[str, int], ...] = ()
    adopted: tuple[str, ...] = ()
    damaged: tuple[tuple[str, str], ...] = ()    # (view id, why): complete on disk but unreadable, not adopted
    rolled_back: int | None = None               # a relabel stopped half way: its revision, undone

    @property
    def changed(self) -> bool:
        return bool(self.removed or self.adopted or self.rolled_back)

    def to_json(self) -> dict:
        return {"removed": [{"path": p, "bytes": b} for p, b in self.removed], "adopted": list(self.adopted),
                "damaged": [{"view": v, "reason": r} for v, r in self.damaged], "rolled_back": self.rolled_back}


def _size_of(path: pathlib.Path) -> int:
    if path.is_symlink() or not path.is_dir():
        try:
            return path.lstat().st_size
        except OSError:
            return 0
    total = 0
    for p in path.rglob("*"):
        try:
            total += p.lstat().st_size
        except OSError:
            pass
    return total


def repair_session(session_dir: str | os.PathLike) -> Repair:
    """Repairs a session a crash left behind, as opening it for writing would: removes temp
    leftovers and adopts complete views that are not indexed yet. Raises DatasetError when the
    folder is no session or another writer (a running service) has it open."""
    path = pathlib.Path(session_dir)
    index_path = path / INDEX
    if not index_path.is_file():
        raise DatasetError(f"{path} is not a labelbot session (no {INDEX})")
    index = _read_json(index_path)
    check_index(index, str(index_path))
    try:
        camera = CameraIntrinsics.from_dict(index["camera"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{index_path}: unreadable camera ({exc})") from None
    with SessionWriter(path.parent, camera, [], session_id=path.name) as writer:
        return writer.repaired


# ---------------------------------------------------------------- names

def sanitize_name(text: str, max_len: int = 48, taken: set[str] | frozenset[str] = frozenset()) -> str:
    """A file-name-safe id made from spoken/typed label text.

    NFKC-normalised, accents dropped, lower-cased and reduced to ``[a-z0-9_-]`` (other runs
    become ``_``); no leading dots/dashes/underscores, at most ``max_len`` characters, never
    empty (fallback ``object``), never a reserved name (``con``, ``nul``, ``scene``, ...), and
    not in ``taken`` (then ``-2``, ``-3``, ... is appended). The original text is kept elsewhere.
    """
    if max_len < 8:
        raise ValueError(f"max_len must be at least 8, got {max_len}")
    s = unicodedata.normalize("NFKC", str(text))
    s = "".join(c for c in unicodedata.normalize("NFKD", s) if not unicodedata.combining(c))
    s = s.lower()
    s = re.sub(r"[^a-z0-9_-]+", "_", s)
    s = re.sub(r"_{2,}", "_", s)
    s = re.sub(r"-{2,}", "-", s)
    s = s.lstrip("_-")[:max_len].rstrip("_-")
    if not s:
        s = "object"
    if s in RESERVED_NAMES:
        s = (s + "_obj")[:max_len]
    base, n = s, 1
    while s in taken:
        n += 1
        suffix = f"-{n}"
        s = base[: max_len - len(suffix)].rstrip("_-") + suffix
    return s


MAX_STAMP_NS = 2**63 - 1          # stamps are int64 nanoseconds (ROS time), never negative


def check_stamp(value: object, what: str) -> int:
    """A stamp from a file: a whole number of nanoseconds in 0..2^63-1 (an integral float is taken);
    DatasetError naming ``what`` otherwise (text, a list, null, a bool, 1e400, a negative number)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DatasetError(f"{what} must be a whole number of nanoseconds, got {type(value).__name__}")
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        raise DatasetError(f"{what} must be a whole number of nanoseconds, got {value!r}")
    if not 0 <= value <= MAX_STAMP_NS:
        raise DatasetError(f"{what} must be in 0..2^63-1 ns, got {value:.6g}")
    return int(value)


def check_index(index: dict, where: str) -> None:
    """The shape of a dataset.json that readers and writers rely on: ``views`` a list of objects each
    with a safe ``id`` (unique), a ``T_world_camera`` and a valid ``stamp_ns``; ``objects`` a list of
    objects; ``camera`` an object. DatasetError naming the field."""
    views, objects = index.get("views", []), index.get("objects", [])
    if not isinstance(views, list):
        raise DatasetError(f"{where}: 'views' must be a list")
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise DatasetError(f"{where}: 'objects' must be a list of objects")
    if not isinstance(index.get("camera"), dict):
        raise DatasetError(f"{where}: 'camera' must be an object")
    seen: set[str] = set()
    for i, v in enumerate(views):
        what = f"{where} views[{i}]"
        if not isinstance(v, dict) or not is_safe_id(v.get("id")):
            raise DatasetError(f"{what} must be an object with a safe id ([A-Za-z0-9_-])")
        if v["id"] in seen:
            raise DatasetError(f"{what}: view id {v['id']} is listed twice")
        seen.add(v["id"])
        if "T_world_camera" not in v:
            raise DatasetError(f"{what} lacks T_world_camera")
        check_stamp(v.get("stamp_ns", 0), f"{what}.stamp_ns")


def is_safe_id(value: object) -> bool:
    """Is ``value`` a file-safe id (object, view and session ids: ``[A-Za-z0-9_-]``, no leading dash)?"""
    return isinstance(value, str) and bool(_SAFE_ID.match(value))


def _label_texts(entry: Mapping[str, Any], what: str) -> None:
    """The object entry's name, owner and place follow the label rules (DatasetError naming the field)."""
    for key in ("name", "owner", "place"):
        if key in entry:
            problem = label_text_problem(entry[key], key)
            if problem is not None:
                raise DatasetError(f"{what}.{key}: {problem}")


def _check_id(kind: str, value: str) -> str:
    if not isinstance(value, str) or not _SAFE_ID.match(value):
        raise DatasetError(f"{kind} {value!r} is not a safe name ([A-Za-z0-9_-], no leading dash)")
    return value


def new_session_id(first_object_name: str, now: _dt.datetime | None = None) -> str:
    """``20261214T031500Z-<sanitised name>`` in UTC."""
    now = now or _dt.datetime.now(_dt.UTC)
    return now.astimezone(_dt.UTC).strftime("%Y%m%dT%H%M%SZ") + "-" + sanitize_name(first_object_name, 32)


# ---------------------------------------------------------------- JSON helpers

def _jsonable(value: Any) -> Any:
    """numpy → plain lists/floats; NaN/inf → None (JSON has no such numbers). Anything else is returned as is."""
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if np.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


jsonable = _jsonable   # for the other writers of session files (relabel)


def _matrix(value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{what} is not numeric") from exc
    if arr.shape != shape or not np.all(np.isfinite(arr)):
        raise DatasetError(f"{what} must be finite with shape {shape}, got {arr.shape}")
    return arr


def _object_entry(obj: LabeledObject) -> dict[str, Any]:
    return {
        "id": obj.id, "name": obj.name, "owner": obj.owner, "place": obj.place,
        "dimensions_m": _jsonable(obj.dimensions_m),
        "T_world_object": _jsonable(obj.T_world_object),
        "feature_points": {k: _jsonable(np.asarray(v, float).reshape(3)) for k, v in obj.feature_points_camera.items()},
        "T_world_camera_at_label": _jsonable(np.asarray(obj.T_world_camera_at_label, float)),
        "method": obj.method,
        "details": f"objects/{obj.id}.json",
    }


def _object_label_entry(label: ObjectViewLabel, T_world_camera: np.ndarray) -> dict[str, Any]:
    obj = label.object
    return {
        "id": obj.id, "name": obj.name, "owner": obj.owner, "place": obj.place, "method": obj.method,
        "dimensions_m": _jsonable(obj.dimensions_m),
        "T_world_object": _jsonable(obj.T_world_object),
        "T_camera_object": _jsonable(label.T_camera_object),
        "T_world_camera": _jsonable(T_world_camera),
        "corners_world_m": _jsonable(label.corners_world_m),
        "corners_camera_m": _jsonable(label.corners_camera_m),
        "corners_px": [None if not np.all(np.isfinite(c)) else _jsonable(c) for c in label.corners_px],
        "in_front": _jsonable(np.asarray(label.in_front, bool)),
        "box_2d_px": _jsonable(label.box_2d_px),
        "truncation": float(label.truncation),
        "visibility": float(label.visibility),
        "visible_fraction": None if not math.isfinite(label.visible_fraction) else float(label.visible_fraction),
        "points_in_box": int(label.points_in_box),
        "cloud": f"{obj.id}.ply",
    }


def view_labels_json(view_id: str, stamp_ns: int, T_world_camera: np.ndarray, view_labels: ViewLabels,
                     camera: CameraIntrinsics, scene_ply: bool, instances: np.ndarray | None = None,
                     mask_method: str | None = None, capture: Mapping[str, Any] | None = None) -> dict:
    """The ``labels.json`` of one view (docs/dataset.md); ``scene_ply``: the view has a scene.ply;
    ``instances``: its instance image (``instances.png``, made with ``mask_method``), whose masks go
    into the objects' entries; ``capture``: how a view taken while the base moved was taken (None: at
    a halt)."""
    labels = {
        "view_id": view_id, "stamp_ns": int(stamp_ns), "T_world_camera": _jsonable(T_world_camera),
        "image": "color.png", "depth": "depth.png", "depth_unit": "mm", "preview": "preview.jpg",
        "cloud": "scene.ply" if scene_ply else None, "cloud_frame": "camera",
        "cloud_stride": int(view_labels.cloud_stride),
        "width": camera.width, "height": camera.height,
        "objects": [_object_label_entry(lb, T_world_camera) for lb in view_labels.objects],
    }
    if capture is not None:
        labels["capture"] = dict(capture)
    if instances is not None:
        labels["instances"] = INSTANCES_FILE
        labels["mask_method"] = mask_method
        for k, entry in enumerate(labels["objects"]):
            entry.update(mask_entry(instances, k))
    return labels


class SessionBusy(DatasetError):
    """Another writer (a running service, a relabel) holds the session's ``.lock``."""


def lock_session(path: pathlib.Path) -> int:
    """Takes the session's ``.lock`` (flock, not blocking) and returns its descriptor; a
    DatasetError when another writer holds it. :func:`unlock_session` releases it."""
    fd = os.open(path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        os.close(fd)
        raise SessionBusy(f"session {path} is open in another writer") from exc
    return fd


def session_busy(path: pathlib.Path) -> bool:
    """Does another writer hold the session's ``.lock`` now? (The file is left as it is.)"""
    try:
        fd = os.open(path / ".lock", os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)                 # closing releases a lock this process took
    return False


def unlock_session(path: pathlib.Path, fd: int) -> None:
    """Releases a lock of :func:`lock_session` (a closed session has no lock file)."""
    with contextlib.suppress(OSError):
        (path / ".lock").unlink()  # while still holding it
    with contextlib.suppress(OSError):
        os.close(fd)


# ---------------------------------------------------------------- reading

@dataclass
class SessionView:
    """One saved view; every path is checked to lie inside the session folder."""

    id: str
    T_world_camera: np.ndarray
    stamp_ns: int
    folder: pathlib.Path
    labels_path: pathlib.Path
    session_path: pathlib.Path

    def file(self, name: str) -> pathlib.Path:
        """A file of this view by its name in labels.json (``color.png``, ``<object_id>.ply``)."""
        return _inside(self.session_path, self.folder / name, f"view {self.id} file {name!r}")

    @property
    def color_path(self) -> pathlib.Path:
        return self.file("color.png")

    @property
    def depth_path(self) -> pathlib.Path:
        return self.file("depth.png")

    @property
    def preview_path(self) -> pathlib.Path:
        return self.file("preview.jpg")

    @property
    def scene_path(self) -> pathlib.Path:
        """The scene cloud's file (present only in views written with scene_cloud = "ply")."""
        return self.file("scene.ply")

    def scene_cloud(self, intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
        """The whole scene's points (N, 3) float32, camera frame, metres, and colors (N, 3) uint8:
        read from scene.ply when the view has one, else rebuilt from depth.png + color.png exactly as
        the labeling built it (``cloud_stride`` of labels.json)."""
        if self.scene_path.is_file():
            points, colors = read_ply(self.scene_path)
            if colors is None:
                colors = np.zeros(points.shape, np.uint8)
            return points, colors

        bgr = try_read_image(self.color_path)
        depth = try_read_image(self.depth_path, flags=cv2.IMREAD_UNCHANGED)
        if bgr is None or depth is None:
            raise DatasetError(f"view {self.id}: cannot read its color or depth image")
        stride = int(self.labels().get("cloud_stride", 1))
        points, colors = rgbd_to_cloud(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth, intrinsics, stride=stride)
        return points, colors

    def instances(self) -> np.ndarray | None:
        """The view's instance image (0 background, k + 1 the k-th object of labels.json), None for a
        view written without masks."""
        name = self.labels().get("instances")
        if not name:
            return None
        ids = try_read_image(self.file(str(name)), flags=cv2.IMREAD_UNCHANGED)
        if ids is None or ids.ndim != 2:
            raise DatasetError(f"view {self.id}: cannot read its instance image {name!r}")
        return ids

    def labels(self) -> dict:
        """The parsed labels.json of this view, its objects checked (DatasetError names the field)."""
        data = _read_json(self.labels_path)
        check_view_labels(data, str(self.labels_path))
        return data


def _numbers(value: object, shape: tuple[int, ...], what: str) -> None:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DatasetError(f"{what} must be numbers of shape {shape}, got {str(value)[:60]!r}") from None
    if arr.shape != shape:
        raise DatasetError(f"{what} must have shape {shape}, got {arr.shape}")


def check_view_labels(data: object, where: str = "labels.json") -> None:
    """The fields the readers and exporters rely on have the right types (a hand-edited or damaged
    labels.json gives one DatasetError naming the field, not a traceback in an exporter)."""
    if not isinstance(data, dict):
        raise DatasetError(f"{where}: must be a JSON object")
    if "stamp_ns" in data:
        check_stamp(data["stamp_ns"], f"{where}: stamp_ns")
    objects = data.get("objects", [])
    if not isinstance(objects, list):
        raise DatasetError(f"{where}: 'objects' must be a list")
    for k, entry in enumerate(objects):
        what = f"{where}: objects[{k}]"
        if not isinstance(entry, dict):
            raise DatasetError(f"{what} must be an object")
        if not isinstance(entry.get("id"), str):
            raise DatasetError(f"{what}.id must be a string, got {str(entry.get('id'))[:40]!r}")
        if not isinstance(entry.get("name"), str):
            raise DatasetError(f"{what}.name must be a string")
        _label_texts(entry, what)
        for key in ("visibility", "truncation"):
            value = entry.get(key, 0.0)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise DatasetError(f"{what}.{key} must be a finite number, got {value!r}")
        if entry.get("box_2d_px") is not None:
            _numbers(entry["box_2d_px"], (4,), f"{what}.box_2d_px")
        for key, shape in (("T_camera_object", (4, 4)), ("dimensions_m", (3,)), ("corners_camera_m", (8, 3))):
            if key in entry:
                _numbers(entry[key], shape, f"{what}.{key}")
        mask = entry.get("mask")
        if mask is not None and not (isinstance(mask, dict) and isinstance(mask.get("counts"), list)
                                     and isinstance(mask.get("size"), list) and len(mask["size"]) == 2):
            raise DatasetError(f"{what}.mask must be an uncompressed RLE {{size: [H, W], counts: [...]}}")


@dataclass
class Session:
    """A loaded session: ``objects`` are LabeledObjects with ``T_world_object`` boxes."""

    path: pathlib.Path
    session_id: str
    created: str
    camera: CameraIntrinsics
    objects: list[LabeledObject]
    views: list[SessionView]
    index: dict

    @property
    def taught(self) -> LabeledObject | None:
        """The object this session teaches: the one ``taught`` names in dataset.json, None for a scan of
        known objects (``"taught": null``); sessions written before the field teach ``objects[0]``."""
        if "taught" not in self.index:
            return self.objects[0] if self.objects else None
        tid = self.index["taught"]
        return next((o for o in self.objects if o.id == tid), None) if tid else None


def _read_json(path: pathlib.Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            value = json.load(f)
    except FileNotFoundError as exc:
        raise DatasetError(f"{path} is missing") from exc
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path} is not valid JSON: {exc}") from exc
    if not isinstance(value, dict):
        raise DatasetError(f"{path} must hold a JSON object")
    return value


def _inside(root: pathlib.Path, candidate: pathlib.Path, what: str) -> pathlib.Path:
    """``candidate`` resolved (symlinks too); a DatasetError if it is outside ``root``."""
    root_r = root.resolve()
    resolved = candidate.resolve()
    if not resolved.is_relative_to(root_r):
        raise DatasetError(f"{what} points outside the session folder: {candidate}")
    return resolved


def _parse_objects(index: dict, path: pathlib.Path) -> list[LabeledObject]:

    objects = []
    for i, o in enumerate(index.get("objects", [])):
        where = f"{path / INDEX} objects[{i}]"
        if not isinstance(o, dict):
            raise DatasetError(f"{where} must be an object")
        _label_texts(o, where)
        try:
            oid = _check_id(f"{where} id", o["id"])
            dims = _matrix(o["dimensions_m"], (3,), f"{where} dimensions_m")
            T_wo = _matrix(o["T_world_object"], (4, 4), f"{where} T_world_object")
            T_wc = _matrix(o["T_world_camera_at_label"], (4, 4), f"{where} T_world_camera_at_label")
            fps = {str(k): _matrix(v, (3,), f"{where} feature_points[{k}]")
                   for k, v in (o.get("feature_points") or {}).items()}
            objects.append(LabeledObject(
                id=oid, name=str(o.get("name", "")), owner=str(o.get("owner", "")), place=str(o.get("place", "")),
                cuboid_world=Cuboid(dims, T_wo, str(o.get("method", ""))), method=str(o.get("method", "")),
                feature_points_camera=fps, T_world_camera_at_label=T_wc))
        except KeyError as exc:
            raise DatasetError(f"{where} lacks {exc}") from exc
    return objects


def load_session(path: str | os.PathLike) -> Session:
    """Read a session folder. Only views listed in dataset.json are returned, each checked."""
    path = pathlib.Path(path)
    index = _read_json(path / INDEX)
    if index.get("format") != FORMAT:
        raise DatasetError(f"{path / INDEX}: format is {index.get('format')!r}, expected {FORMAT!r}")
    if index.get("version") != VERSION:
        raise DatasetError(f"{path / INDEX}: version {index.get('version')!r} is not supported (expected {VERSION})")
    check_index(index, str(path / INDEX))
    try:
        camera = CameraIntrinsics.from_dict(index["camera"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path / INDEX}: bad camera entry ({exc})") from exc
    views = []
    for i, v in enumerate(index.get("views", [])):
        where = f"{path / INDEX} views[{i}]"
        vid = _check_id(f"{where} id", v["id"])
        labels_rel = v.get("labels", f"views/{vid}/labels.json")
        if not isinstance(labels_rel, str) or os.path.isabs(labels_rel):
            raise DatasetError(f"{where} labels must be a relative path, got {labels_rel!r}")
        labels_path = _inside(path, path / labels_rel, f"{where} labels")
        folder = _inside(path, path / "views" / vid, f"{where} folder")
        if not labels_path.is_file():
            raise DatasetError(f"{where}: {labels_path} is missing")
        views.append(SessionView(vid, _matrix(v["T_world_camera"], (4, 4), f"{where} T_world_camera"),
                                 check_stamp(v.get("stamp_ns", 0), f"{where}.stamp_ns"), folder, labels_path, path))
    return Session(path, str(index.get("session_id", path.name)), str(index.get("created", "")), camera,
                   _parse_objects(index, path), views, index)


# ---------------------------------------------------------------- writing

# PNG zlib level of color.png / depth.png: level 0 (stored, no deflate) is 2-3x faster than level 1
# and costs ~2.5 MB more per view, little next to the 13.8 MB scene PLY (docs/benchmarks.md).
PNG_COMPRESSION = 0
# depth.png at level 1: 1.85 -> 0.53 MB per 1280x720 view for ~15 ms more CPU of its encoding thread,
# while level 1 on color.png saves 0.83 MB for ~55 ms (benchmarks/save_view.py, docs/benchmarks.md)
DEPTH_PNG_COMPRESSION = 1
_ENCODER: concurrent.futures.ThreadPoolExecutor | None = None


def _encoder() -> concurrent.futures.ThreadPoolExecutor:
    """Two threads that encode and write the PNGs while the caller writes the PLYs (cv2 releases the GIL)."""
    global _ENCODER
    if _ENCODER is None:
        _ENCODER = concurrent.futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="view-png")
    return _ENCODER


def _timed(fn: Callable[..., object], *args: object) -> float:
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


OBJECT_PLY_COMMENT = "labelbot object {id}, camera optical frame, metres"   # in views/<id>/<object_id>.ply


def encode_preview(preview_rgb: np.ndarray) -> bytes:
    """``preview.jpg``'s bytes of a drawn preview (RGB)."""
    return _encode(".jpg", cv2.cvtColor(preview_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 90])


def object_ply_bytes(label: ObjectViewLabel) -> bytes:
    """``<object_id>.ply``'s bytes: the scene points inside the object's box (camera frame)."""
    vertices = pack_vertices(label.crop_points_m, label.crop_colors)
    return ply_header(vertices.shape[0], True, OBJECT_PLY_COMMENT.format(id=label.object.id)) + \
        vertices.view(np.uint8).tobytes()


def _encode(ext: str, image: np.ndarray, params: list[int] | None = None) -> bytes:

    ok, buf = cv2.imencode(ext, image, params or [])
    if not ok:
        raise DatasetError(f"could not encode the image as {ext}")
    return buf.tobytes()


def _lap(timings: dict[str, float], stage: str, t0: float) -> float:
    """Records the seconds since ``t0`` as ``stage``; returns now."""
    now = time.perf_counter()
    timings[stage] = now - t0
    return now


class SessionWriter:
    """Writes one labeling session; see docs/dataset.md for the layout.

    ``objects`` get file-safe unique ids (their text stays in the JSON). If the session
    folder exists it is resumed: leftover temp folders are removed, complete but unlisted
    views are listed, numbering continues and ``objects`` with the same id are updated.
    One writer per session at a time (a lock file enforces that).

    ``png_compression`` / ``depth_png_compression`` are the zlib levels of color.png / depth.png; ``parallel`` encodes the two
    PNGs on worker threads while the PLYs are written (same files, shorter wait).
    """

    png_compression: int = PNG_COMPRESSION
    depth_png_compression: int = DEPTH_PNG_COMPRESSION
    parallel: bool = True
    scene_cloud: str = "on_demand"       # one of SCENE_CLOUD_MODES
    masks: str = "grabcut"               # instance masks: one of geometry.masks.MASK_METHODS

    def __init__(self, root: str | os.PathLike, camera: CameraIntrinsics, objects: list[LabeledObject],
                 session_id: str | None = None, teaches: bool = True, robot: str | None = None,
                 map_id: str | None = None) -> None:
        self.root = pathlib.Path(root)
        self.camera = camera
        self._teaches = teaches        # False: a scan of known objects (dataset.json "taught": null)
        self._robot_map = (robot, map_id)   # whose SLAM map the boxes are in (dataset.json robot, map)
        if session_id is None:
            session_id = new_session_id(objects[0].name if objects and teaches else
                                        "known objects" if not teaches else "session")
            while (self.root / session_id).exists():
                session_id = sanitize_name(session_id, 80, taken={session_id})
        self.session_id = _check_id("session id", session_id)
        self.path = self.root / self.session_id
        self.last_timings: dict[str, float] = {}
        # the labeled preview of the last view written (RGB), for the robot's screen: drawn once
        self.last_preview: np.ndarray | None = None
        try:
            (self.path / "views").mkdir(parents=True, exist_ok=True)
            (self.path / "objects").mkdir(exist_ok=True)
        except OSError as exc:
            raise DatasetError(f"cannot create the session folder {self.path}: {exc.strerror or exc}") from exc
        self._lock_fd: int | None = self._lock()
        try:
            self._open_index(objects)
        except BaseException:
            self.close()
            raise

    # -- opening

    def _lock(self) -> int:
        return lock_session(self.path)

    def _open_index(self, objects: list[LabeledObject]) -> None:
        index_path = self.path / INDEX
        created = not index_path.exists()
        # a relabel stopped half way (kill -9, a full disk) is undone first: the labels are one set again
        # (imported here: revisions builds on this module)
        from labelbot.service.dataset.revisions import (
            roll_back_unapplied,  # lazy: import cycle (labelbot.service.dataset.revisions leads back to this module)
        )
        rolled = None if created else roll_back_unapplied(self.path)
        if index_path.exists():
            self._index = _read_json(index_path)
            if self._index.get("format") != FORMAT or self._index.get("version") != VERSION:
                raise DatasetError(f"{index_path} is not a {FORMAT} v{VERSION} index")
            check_index(self._index, str(index_path))
            old = self._index["camera"]
            if (old.get("width"), old.get("height")) != (self.camera.width, self.camera.height):
                raise DatasetError(f"{index_path}: camera {old.get('width')}x{old.get('height')} differs from "
                                   f"{self.camera.width}x{self.camera.height}; start a new session")
        else:
            self._index = {"format": FORMAT, "version": VERSION, "session_id": self.session_id,
                           "created": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                           "objects": [], "camera": _jsonable(self.camera.to_dict()), "views": []}
        removed = self._remove_leftovers()
        self._damaged_views: list[tuple[str, str]] = []
        adopted = self._adopt_complete_views()
        self.repaired = Repair(removed=tuple(removed), adopted=tuple(adopted), damaged=tuple(self._damaged_views),
                               rolled_back=None if rolled is None else rolled.number)
        self.objects: list[LabeledObject] = []
        claimed: set[str] = set()
        for obj in objects:
            self._add(obj, claimed)
        if created:   # a new session says what it teaches (older ones: objects[0], see Session.taught)
            self._index["taught"] = self.objects[0].id if self._teaches and self.objects else None
            robot, map_id = self._robot_map
            if robot is not None and map_id is not None:
                self._index["robot"], self._index["map"] = robot, map_id
        self._write_index()

    def _remove_leftovers(self) -> list[tuple[str, int]]:
        """Removes what a killed writer left half-written; returns (relative path, bytes) of each."""
        removed = []
        views = self.path / "views"
        folders = [self.path, views, self.path / "objects", self.path / "revisions", self.path / "revisions" / "objects"]
        folders += [p for p in views.iterdir() if p.is_dir() and not p.is_symlink() and not p.name.startswith(TEMP_PREFIX)]
        for folder in folders:
            if not folder.is_dir():
                continue
            for entry in folder.iterdir():
                if entry.name.startswith(TEMP_PREFIX):
                    size = _size_of(entry)
                    if entry.is_dir() and not entry.is_symlink():
                        shutil.rmtree(entry, ignore_errors=True)
                    else:
                        entry.unlink(missing_ok=True)
                    removed.append((str(entry.relative_to(self.path)), size))
        return removed

    def _adopt_complete_views(self) -> list[str]:
        """List view folders that were renamed into place but not yet indexed (killed in between);
        returns their ids."""
        adopted = []
        listed = {v["id"] for v in self._index["views"]}
        numbers = [int(v["id"]) for v in self._index["views"] if str(v["id"]).isdigit()]
        for entry in sorted((self.path / "views").iterdir()):
            if not entry.is_dir() or not (entry.name.isascii() and entry.name.isdigit()):
                continue
            numbers.append(int(entry.name))
            if entry.name in listed:
                continue
            if not all((entry / f).is_file() for f in VIEW_FILES):
                continue                  # not complete: never adopted
            try:
                labels = _read_json(entry / "labels.json")
                check_view_labels(labels, f"view {entry.name} labels.json")
                complete = all(isinstance(o.get("cloud"), str) and (entry / o["cloud"]).is_file()
                               for o in labels.get("objects", [])) and (
                    not labels.get("instances") or (entry / str(labels["instances"])).is_file())
                T = _matrix(labels.get("T_world_camera"), (4, 4), "T_world_camera")
                stamp = check_stamp(labels.get("stamp_ns", 0), "stamp_ns")
            except DatasetError as exc:   # complete but unreadable: left where it is, reported
                self._damaged_views.append((entry.name, str(exc)))
                continue
            if complete:
                self._index["views"].append({"id": entry.name, "T_world_camera": _jsonable(T),
                                             "stamp_ns": stamp, "labels": f"views/{entry.name}/labels.json"})
                adopted.append(entry.name)
        self._index["views"].sort(key=lambda v: v["id"])
        self._next_number = max(numbers, default=0) + 1
        return adopted

    def _add(self, obj: LabeledObject, claimed: set[str]) -> LabeledObject:
        _label_texts({"name": obj.name, "owner": obj.owner, "place": obj.place}, f"object {obj.id!r}")
        oid = sanitize_name(obj.id or obj.name, taken=claimed)
        claimed.add(oid)
        obj = dataclasses.replace(obj, id=oid)
        entry = _object_entry(obj)
        details = {"id": oid, "name": obj.name, "method": obj.method, "feature_points": entry["feature_points"],
                   "T_world_camera_at_label": entry["T_world_camera_at_label"], **_jsonable(obj.details)}
        atomic_write_json(self.path / "objects" / f"{oid}.json", details)
        self._index["objects"] = [o for o in self._index["objects"] if o["id"] != oid] + [entry]
        self.objects = [o for o in self.objects if o.id != oid] + [obj]
        return obj

    def add_object(self, obj: LabeledObject) -> LabeledObject:
        """Add a new object during the session; returns it with its final (unique) id."""
        claimed = {o["id"] for o in self._index["objects"]}
        obj = self._add(obj, claimed)
        self._write_index()
        return obj

    def _write_index(self) -> None:
        atomic_write_json(self.path / INDEX, self._index)

    # -- views

    def _own_labels(self, view_labels: ViewLabels) -> ViewLabels:
        """Point every per-object label at our (id-sanitised) object."""
        mine = {id(o): o for o in self.objects}
        by_name: dict[str, list[LabeledObject]] = {}
        for o in self.objects:
            by_name.setdefault(o.name, []).append(o)
        for label in view_labels.objects:
            if id(label.object) in mine:
                continue
            match = [o for o in self.objects if o.id == label.object.id] or by_name.get(label.object.name, [])
            if len(match) != 1:
                raise DatasetError(f"view labels name object {label.object.id!r} that is not in this session")
            label.object = match[0]
        return view_labels

    def write_view(self, frame: RGBDFrame, T_world_camera: np.ndarray, view_labels: ViewLabels | None = None,
                   capture: dict[str, Any] | None = None) -> str:
        """Save one view; returns its id. ``last_timings`` gets the seconds per stage. ``capture``: a
        view taken while the base moved says how (``{"mode": "moving", ...}``, in labels.json and
        dataset.json); None is a view taken at a halt (no key, as in sessions before continuous capture).

        The view is listed in dataset.json only after all its files are on disk.
        """
        t_start = time.perf_counter()
        timings: dict[str, float] = {}
        intr = frame.intrinsics
        if (intr.width, intr.height) != (self.camera.width, self.camera.height):
            raise DatasetError(f"frame is {intr.width}x{intr.height}, session camera is "
                               f"{self.camera.width}x{self.camera.height}")
        T_world_camera = _matrix(T_world_camera, (4, 4), "T_world_camera")
        t = time.perf_counter()
        if view_labels is None:
            view_labels = label_view(self.objects, frame, T_world_camera)
        else:
            view_labels = self._own_labels(view_labels)
        t = _lap(timings, "labels", t)

        view_id = f"{self._next_number:06d}"
        views_dir = self.path / "views"
        final_dir = views_dir / view_id
        files = _ViewFiles(self, views_dir / f"{TEMP_PREFIX}{view_id}.{os.getpid()}.{secrets.token_hex(4)}", timings)
        try:
            t = files.write(view_id, frame, T_world_camera, view_labels, capture, t)
            fsync_dir(files.tmp_dir)
            os.rename(files.tmp_dir, final_dir)
            fsync_dir(views_dir)
        except BaseException as exc:
            files.wait_pngs()   # let the PNG writers finish before their folder goes
            shutil.rmtree(files.tmp_dir, ignore_errors=True)
            if isinstance(exc, OSError):
                raise DatasetError(f"could not save view {view_id} in {views_dir}: {exc.strerror or exc}") from exc
            raise
        self._list_view(view_id, frame.stamp_ns, T_world_camera, capture, final_dir)
        self._next_number += 1
        _lap(timings, "commit", t)
        timings["total"] = time.perf_counter() - t_start
        self.last_timings = timings
        return view_id

    def _list_view(self, view_id: str, stamp_ns: int, T_world_camera: np.ndarray, capture: dict[str, Any] | None,
                   final_dir: pathlib.Path) -> None:
        """Lists a view whose folder is in place in dataset.json; if that fails, the folder goes too."""
        entry: dict[str, Any] = {"id": view_id, "T_world_camera": _jsonable(T_world_camera), "stamp_ns": int(stamp_ns),
                                 "labels": f"views/{view_id}/labels.json"}
        if capture is not None:
            entry["capture"] = dict(capture)
        self._index["views"].append(entry)
        try:
            self._write_index()
        except BaseException:
            # Keep disk and memory in agreement: the view is not part of the session.
            self._index["views"].pop()
            with contextlib.suppress(OSError):
                doomed = final_dir.parent / f"{TEMP_PREFIX}{view_id}.undo.{secrets.token_hex(4)}"
                os.rename(final_dir, doomed)
                shutil.rmtree(doomed, ignore_errors=True)
            raise

    def record_refinement(self, object_id: str, view_id: str, record: dict,
                          T_world_camera: np.ndarray) -> None:
        """Adds one view's box refinement (``ViewRefinement.to_json()``) under ``refinement`` in
        ``objects/<id>.json`` (atomic), with the camera pose it was made at."""
        path = self.path / "objects" / f"{object_id}.json"
        details: dict = json.loads(path.read_text()) if path.exists() else {"id": object_id}
        entry = dict(record)
        entry["T_world_camera"] = np.round(np.asarray(T_world_camera, float), 6).tolist()
        details.setdefault("refinement", {})[view_id] = entry
        atomic_write_json(path, details)

    def close(self) -> None:
        """Release the session lock (the index is always up to date on disk)."""
        fd = getattr(self, "_lock_fd", None)
        if fd is not None:
            unlock_session(self.path, fd)   # a finished session has no lock file
            self._lock_fd = None

    def __enter__(self) -> "SessionWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _ViewFiles:
    """One view's files, written into a temp folder beside the views (the writer renames it into
    place): color.png and depth.png (encoded on worker threads while the rest is written when the
    writer is ``parallel``), the instance masks, preview.jpg, the PLYs and labels.json."""

    def __init__(self, writer: SessionWriter, tmp_dir: pathlib.Path, timings: dict[str, float]) -> None:
        self.w = writer
        self.tmp_dir = tmp_dir
        self.timings = timings
        self.pending: list[tuple[str, concurrent.futures.Future[float]]] = []

    def write(self, view_id: str, frame: RGBDFrame, T_world_camera: np.ndarray, view_labels: ViewLabels,
              capture: dict[str, Any] | None, t: float) -> float:
        """Writes every file of the view; returns the time its last stage ended."""

        w, tmp_dir, timings = self.w, self.tmp_dir, self.timings
        tmp_dir.mkdir()
        color = np.ascontiguousarray(frame.color_rgb)
        depth = np.asarray(frame.depth_mm)
        if depth.dtype != np.uint16:
            raise DatasetError(f"depth must be uint16 millimetres, got {depth.dtype}")
        t = self._pngs(color, depth, t)
        instances = None
        if w.masks != "off" and view_labels.objects:
            instances = view_instances(depth, color, view_labels, w.masks)
            atomic_write_bytes(tmp_dir / INSTANCES_FILE, encode_instances(instances))
            t = _lap(timings, "masks", t)
        preview = draw_preview(color, view_labels)
        w.last_preview = preview
        atomic_write_bytes(tmp_dir / "preview.jpg", encode_preview(preview))
        t = _lap(timings, "preview_jpg", t)
        if w.scene_cloud == "ply":
            write_ply(tmp_dir / "scene.ply", view_labels.scene_points_m, view_labels.scene_colors,
                      comment="labelbot scene, camera optical frame, metres")
            t = _lap(timings, "scene_ply", t)
        for label in view_labels.objects:
            write_ply(tmp_dir / f"{label.object.id}.ply", label.crop_points_m, label.crop_colors,
                      comment=OBJECT_PLY_COMMENT.format(id=label.object.id))
        t = _lap(timings, "object_ply", t)
        if self.pending:
            self.wait_pngs()
            for stage, future in self.pending:
                timings[stage] = future.result()   # re-raises a failed encode or write
            self.pending = []
            t = _lap(timings, "png_wait", t)
        labels = view_labels_json(view_id, frame.stamp_ns, T_world_camera, view_labels, w.camera,
                                  w.scene_cloud == "ply", instances, w.masks, capture)
        atomic_write_json(tmp_dir / "labels.json", labels)
        return _lap(timings, "labels_json", t)

    def _pngs(self, color: np.ndarray, depth: np.ndarray, t: float) -> float:
        """color.png and depth.png: started on the encoder's threads (parallel), or written now."""

        w, tmp_dir = self.w, self.tmp_dir
        png = [cv2.IMWRITE_PNG_COMPRESSION, int(w.png_compression)]

        def color_png() -> None:
            atomic_write_bytes(tmp_dir / "color.png", _encode(".png", cv2.cvtColor(color, cv2.COLOR_RGB2BGR), png))

        def depth_png() -> None:
            atomic_write_bytes(tmp_dir / "depth.png", _encode(".png", depth, [cv2.IMWRITE_PNG_COMPRESSION,
                                                                               int(w.depth_png_compression)]))

        if w.parallel:
            self.pending = [(stage, _encoder().submit(_timed, job)) for stage, job in
                            (("color_png", color_png), ("depth_png", depth_png))]
            return t
        self.timings["color_png"] = _timed(color_png)
        self.timings["depth_png"] = _timed(depth_png)
        return time.perf_counter()

    def wait_pngs(self) -> None:
        """Waits for the PNG writers still running (their futures keep their errors)."""
        if self.pending:
            concurrent.futures.wait([f for _, f in self.pending])
