"""Scene files for the simulated world (TOML, read with tomllib). Format: docs/scene-format.md.

World frame: REP-103 (x forward, y left, z up), origin at the room's corner on the floor; the room
spans ``0 <= x <= size_m[0]``, ``0 <= y <= size_m[1]``. Object poses use docs/conventions.md.
"""
from __future__ import annotations

import copy
import pathlib
import tomllib
from dataclasses import dataclass, field
from typing import Any, NoReturn, Protocol, TypeVar

import numpy as np
import numpy.typing as npt

from labelbot.drivers.sim.geometry import make_T, rot_z
from labelbot.wire.types import POINT_NAMES, CameraIntrinsics

SCENES_DIR = pathlib.Path(__file__).parent / "scenes"
SHAPES = ("box", "cylinder", "box_with_handle")
FEATURE_NAMES = POINT_NAMES  # the names of docs/dialog.md, from their one home
# A representative Azure Kinect color calibration at 1280×720 (rational model, OpenCV order).
KINECT_720P_SIZE = {"width": 1280, "height": 720}
KINECT_720P_PINHOLE = {"fx": 605.9, "fy": 605.6, "cx": 638.4, "cy": 364.2}
KINECT_720P_DISTORTION = [0.45, -2.55, 0.0006, -0.0003, 1.45, 0.33, -2.38, 1.37]
# a scene file's table, as tomllib decoded it
Table = dict[str, Any]
_V = TypeVar("_V")


class SceneError(ValueError):
    """A scene file is wrong; the message names the file and the key."""


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    shape: str
    size_m: tuple[float, float, float]      # bounding cuboid: length, width, height
    position_m: tuple[float, float, float]  # centre of the bottom face (world), before `on`
    yaw_deg: float
    color_rgb: tuple[float, float, float]   # 0..1
    on: str | None = None
    handle_height_m: float = 0.0            # box_with_handle: part of the height taken by the handle


@dataclass(frozen=True)
class ObjectTruth:
    """Ground truth of one object: object frame at the box centre (x length, y width, z up)."""

    index: int
    name: str
    shape: str
    T_world_object: np.ndarray
    dimensions_m: np.ndarray
    color_rgb: tuple[float, float, float]
    handle_height_m: float = 0.0

    def corners_world(self) -> np.ndarray:
        """The 8 corners (order of docs/conventions.md) in world coordinates, (8, 3)."""
        signs = np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                          [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=np.float64)
        p_obj = signs * (self.dimensions_m / 2.0)
        return p_obj @ self.T_world_object[:3, :3].T + self.T_world_object[:3, 3]


CLASH_ANSWERS = ("keep", "replace")   # [person] on_clash: the right hand open (keep both) or a fist (replace)


@dataclass(frozen=True)
class PersonSpec:
    target: str
    utterance: str = "start box end"
    pointing_noise_m: float = 0.008
    across_edge_noise_ratio: float = 0.35   # noise across the P1→P2 edge, relative to pointing_noise_m
    hand_size_m: float = 0.18
    move_s: float = 1.5
    hold_s: float = 1.0
    settle_s: float = 0.8
    confirm_margin_s: float = 0.5
    retry_s: float = 6.0
    tremor_m: float = 0.0015
    mistake: str | None = None
    mistake_offset_m: float = 0.04
    position_m: tuple[float, float] | None = None   # None: beside the target, facing the robot
    targets: tuple[str, ...] = ()         # several objects taught one after another (target = targets[0])
    utterances: tuple[str, ...] = ()      # what is said for each of them, in the same order
    on_clash: str = "keep"                # the answer to "I already know that name": keep both | replace
    then_scan_known: bool = False         # after its targets: thumb up + left fist in idle (scan the known objects)
    teach: bool = True                    # false: teach nothing (the robot is given its objects); with
                                          # then_scan_known the person asks for the scan of them at once
    teach_from: tuple[tuple[float, float, float], ...] = ()   # targets[1:]: where the robot is brought to
                                          # before each is taught ([x, y, yaw_deg]; an operator's goal)
    # one touch per object (the dialog's [dialog] teach = "touch"): where the one touch lands, and the answer
    touch_accept_iou: float = 0.8         # thumb up when the shown box's 2D IoU with the object is at least this
    touch_top_probability: float = 0.3    # the touch on the top face (else on the face towards the robot)
    touch_edge_probability: float = 0.15  # ... within 2-3 cm of that face's edge
    touch_neighbour_probability: float = 0.1   # on the neighbour instead, when one touches the object


@dataclass(frozen=True)
class RobotSpec:
    camera_height_m: float = 0.95
    camera_tilt_deg: float = 20.0
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)       # x, y, yaw_deg
    stops: tuple[tuple[float, float, float], ...] = ()
    linear_mps: float = 0.22
    angular_degps: float = 60.0
    linear_accel_mps2: float = 0.5
    angular_accel_degps2: float = 120.0
    settle_s: float = 1.0
    radius_m: float = 0.25            # the base's footprint: its navigation refuses goals nearer an obstacle


@dataclass(frozen=True)
class SlamSpec:
    sigma_xy_m: tuple[float, float] = (0.040, 0.047)  # per-stop std on camera x, camera z (ground plane)
    sigma_yaw_deg: float = 0.80
    drift_m_per_sqrt_m: float = 0.006                 # random-walk std after 1 m travelled
    drift_yaw_deg_per_sqrt_m: float = 0.08
    jump_probability: float = 0.03                    # per goal
    jump_m: float = 0.05
    jitter_m: float = 0.001                           # frame-to-frame noise of each report
    jitter_deg: float = 0.03
    rate_hz: float = 10.0
    latency_s: float = 0.1
    lost_between: tuple[float, float] | None = None
    # the corrected (optimized) trajectory the simulated SLAM publishes after each scan: the true
    # trajectory with this residual error (one draw per goal, blended while driving, like sigma_xy_m)
    corrected: bool = True
    corrected_sigma_m: float = 0.005
    corrected_sigma_yaw_deg: float = 0.1


@dataclass(frozen=True)
class DepthNoiseSpec:
    bias_mm: float = 1.0              # systematic offset at 0 m
    bias_mm_per_m: float = 1.5        # systematic offset growth with distance
    sigma_mm: float = 1.5             # random std at 0 m
    sigma_mm_per_m2: float = 1.5      # random std growth with z²
    edge_threshold_mm: float = 40.0   # neighbour jump that counts as a depth discontinuity
    edge_invalid_probability: float = 0.5
    flying_probability: float = 0.3
    grazing_deg: float = 80.0         # angle between ray and normal beyond which there is no reading


@dataclass(frozen=True)
class CameraSpec:
    intrinsics: CameraIntrinsics
    depth_min_m: float = 0.5
    depth_max_m: float = 3.86
    depth_fov_deg: tuple[float, float] = (75.0, 65.0)
    fps: float = 15.0
    depth_noise: DepthNoiseSpec = field(default_factory=DepthNoiseSpec)
    color_noise: float = 2.0          # std of the sensor noise in 0..255 levels
    exposure_s: float = 0.02          # color exposure: frames rendered while the base moves are blurred over it


@dataclass(frozen=True)
class Scene:
    name: str
    room_size_m: tuple[float, float]
    room_height_m: float
    objects: tuple[ObjectSpec, ...]
    person: PersonSpec
    robot: RobotSpec
    slam: SlamSpec
    camera: CameraSpec
    noise: bool = True

    # --- loading ---------------------------------------------------------------
    @classmethod
    def load(cls, path_or_name: str | pathlib.Path, overrides: Table | None = None) -> "Scene":
        """A scene from a TOML file path or a built-in name (see :func:`list_scenes`).

        ``overrides`` is merged over the file's tables, e.g. ``{"camera": {"resolution_scale": 0.25}}``.
        """
        path = _resolve(path_or_name)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"{path}: not valid TOML: {exc}") from exc
        if overrides:
            data = _merge(data, _renamed_utterance(data, overrides))
        return cls.from_dict(data, source=str(path), default_name=path.stem)

    @classmethod
    def from_dict(cls, data: Table, source: str = "<dict>", default_name: str = "scene") -> "Scene":
        r = _Reader(source)
        r.only(data, "", {"name", "noise", "room", "objects", "person", "robot", "slam", "camera"})
        room = r.table(data, "room", required=True)
        r.only(room, "room", {"size_m", "height_m"})
        size = r.floats(room, "room.size_m", 2, positive=True)
        height = r.number(room, "room.height_m", 2.6, positive=True)
        objects = tuple(_read_object(r, o, i) for i, o in enumerate(r.array(data, "objects")))
        names = [o.name for o in objects]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            r.fail("objects", f"duplicate object names {sorted(dup)}")
        for o in objects:
            if o.on is not None and o.on not in names:
                r.fail(f"objects[{o.name}].on", f"no object named {o.on!r}")
        scene = cls(
            name=r.string(data, "name", default_name),
            room_size_m=(size[0], size[1]),
            room_height_m=height,
            objects=objects,
            person=_read_person(r, r.table(data, "person", required=True), names),
            robot=_read_robot(r, r.table(data, "robot", required=True)),
            slam=_read_slam(r, r.table(data, "slam")),
            camera=_read_camera(r, r.table(data, "camera")),
            noise=r.boolean(data, "noise", True),
        )
        scene._check_inside_room()  # also resolves `on` chains, fails on cycles
        return scene

    def _check_inside_room(self) -> None:
        """Every object stands inside the room, under its ceiling; every stop is inside the room."""
        lx, ly = self.room_size_m
        for truth in self.object_truths():
            half = truth.dimensions_m / 2.0
            corners = np.array([[sx * half[0], sy * half[1], sz * half[2]]
                                for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
            world = corners @ truth.T_world_object[:3, :3].T + truth.T_world_object[:3, 3]
            lo, hi = world.min(axis=0), world.max(axis=0)
            if lo[0] < -1e-6 or lo[1] < -1e-6 or hi[0] > lx + 1e-6 or hi[1] > ly + 1e-6:
                raise SceneError(f"scene {self.name}: objects[{truth.name}] reaches outside the "
                                 f"{lx:g} x {ly:g} m room (x {lo[0]:.2f}..{hi[0]:.2f}, y {lo[1]:.2f}..{hi[1]:.2f} m)")
            if lo[2] < -1e-6 or hi[2] > self.room_height_m + 1e-6:
                raise SceneError(f"scene {self.name}: objects[{truth.name}] is not between the floor and the "
                                 f"{self.room_height_m:g} m ceiling (z {lo[2]:.2f}..{hi[2]:.2f} m)")
        for k, (x, y, _) in enumerate((self.robot.start, *self.robot.stops)):
            if not (0.0 <= x <= lx and 0.0 <= y <= ly):
                where = "robot.start" if k == 0 else f"robot.stops[{k - 1}]"
                raise SceneError(f"scene {self.name}: {where} ({x:g}, {y:g}) is outside the {lx:g} x {ly:g} m room")

    # --- ground truth ----------------------------------------------------------
    def object_truths(self) -> list[ObjectTruth]:
        """Every object's world pose and bounding cuboid, in file order."""
        by_name = {o.name: o for o in self.objects}
        bottom_z: dict[str, float] = {}

        def resolve(name: str, chain: tuple[str, ...]) -> float:
            if name in chain:
                raise SceneError(f"scene {self.name}: objects[{name}].on forms a cycle: {' -> '.join(chain + (name,))}")
            if name not in bottom_z:
                o = by_name[name]
                base = 0.0 if o.on is None else resolve(o.on, chain + (name,)) + by_name[o.on].size_m[2]
                bottom_z[name] = base + o.position_m[2]
            return bottom_z[name]

        truths = []
        for i, o in enumerate(self.objects):
            z0 = resolve(o.name, ())
            centre = np.array([o.position_m[0], o.position_m[1], z0 + o.size_m[2] / 2.0])
            truths.append(ObjectTruth(i, o.name, o.shape, make_T(rot_z(np.radians(o.yaw_deg)), centre),
                                      np.array(o.size_m, dtype=np.float64), o.color_rgb, o.handle_height_m))
        return truths

    def object_index(self, name: str) -> int:
        for i, o in enumerate(self.objects):
            if o.name == name:
                return i
        raise SceneError(f"scene {self.name}: no object named {name!r}")


def list_scenes() -> list[str]:
    """Names of the built-in scenes (files in drivers/sim/scenes/)."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def feature_points_world(obj: ObjectTruth, camera_position_world: npt.ArrayLike) -> dict[str, np.ndarray]:
    """The six feature points of docs/conventions.md for an object seen from a camera position.

    P1→P2 is the top edge whose outward normal faces the camera most (P1 left, P2 right as seen
    from the camera), P3 follows P2 along the width edge, P0 is below P1, Aux1/Aux2 at 1/3 and 2/3.
    """
    c = obj.corners_world()
    to_cam = np.asarray(camera_position_world, dtype=np.float64)[:2] - obj.T_world_object[:2, 3]
    # top edges (a, b) listed counter-clockwise seen from above, so the outward side is to the right of a→b
    edges = [(4, 5), (5, 6), (6, 7), (7, 4)]
    best, best_score = edges[0], -np.inf
    for a, b in edges:
        d = c[b, :2] - c[a, :2]
        outward = np.array([d[1], -d[0]]) / max(np.linalg.norm(d), 1e-12)
        score = float(outward @ to_cam)
        if score > best_score:
            best, best_score = (a, b), score
    a, b = best
    # seen from the camera (outside), a counter-clockwise edge a→b runs left to right: P1 = a, P2 = b
    p1, p2 = c[a], c[b]
    p3 = c[{4: 5, 5: 6, 6: 7, 7: 4}[b]]   # next top corner after P2, away from the camera
    p0 = c[a - 4]
    return {"P0": p0, "P1": p1, "P2": p2, "P3": p3,
            "Aux1": p1 + (p2 - p1) / 3.0, "Aux2": p1 + 2.0 * (p2 - p1) / 3.0}


# --- parsing helpers -------------------------------------------------------------

def _resolve(path_or_name: str | pathlib.Path) -> pathlib.Path:
    p = pathlib.Path(path_or_name)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise SceneError(f"scene file {p} does not exist")
        return p
    builtin = SCENES_DIR / f"{p.name}.toml"
    if not builtin.is_file():
        raise SceneError(f"no scene file or built-in scene named {str(path_or_name)!r}; built-ins: {list_scenes()}")
    return builtin


def _renamed_utterance(data: Table, overrides: Table) -> Table:
    """A new ``person.target`` without a new utterance: the person says the new object's name.

    "start humidifier space park ..." with target ``tea_pack`` becomes "start tea pack space park ...".
    """
    person_over = overrides.get("person") or {}
    person = data.get("person") or {}
    old, new = person.get("target"), person_over.get("target")
    said = person.get("utterance")
    if not (isinstance(old, str) and isinstance(new, str) and isinstance(said, str)) or "utterance" in person_over:
        return overrides
    head = f"start {old.replace('_', ' ')} "
    if not said.startswith(head):
        return overrides
    renamed = f"start {new.replace('_', ' ')} " + said[len(head):]
    return {**overrides, "person": {**person_over, "utterance": renamed}}


def _merge(base: Table, over: Table) -> Table:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


class _Reader:
    """Typed access to TOML values; every error names the source and the full key.

    A getter without a default fails on a missing key ("missing required key"); ``maybe_*`` give None.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, msg: str) -> NoReturn:
        raise SceneError(f"{self.source}: {key}: {msg}")

    def _default(self, key: str, default: _V | None) -> _V:
        """A missing key's value: its default, or the "missing required key" error if it has none."""
        if default is None:
            self.fail(key, "missing required key")
        return default

    def only(self, table: Table, prefix: str, allowed: set[str]) -> None:
        unknown = sorted(set(table) - allowed)
        if unknown:
            where = f"{prefix}." if prefix else ""
            self.fail(where + unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")

    def _get(self, table: Table, key: str, required: bool) -> Any:
        """The TOML value at the key's last part (None if absent and not required)."""
        leaf = key.rsplit(".", 1)[-1]
        if leaf not in table:
            if required:
                self.fail(key, "missing required key")
            return None
        return table[leaf]

    def table(self, data: Table, key: str, required: bool = False) -> Table:
        v = self._get(data, key, required)
        if v is None:
            return {}
        if not isinstance(v, dict):
            self.fail(key, f"must be a table, got {type(v).__name__}")
        return v

    def array(self, data: Table, key: str) -> list[Any]:
        """A required, non-empty array."""
        v = self._get(data, key, True)
        if not isinstance(v, list) or not v:
            self.fail(key, "must be a non-empty array of tables ([[objects]])")
        return v

    def number(self, table: Table, key: str, default: float | None = None,
               positive: bool = False, nonneg: bool = False, maximum: float | None = None) -> float:
        v = self._get(table, key, False)
        if v is None:
            return self._default(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            self.fail(key, f"must be a number, got {v!r}")
        if positive and v <= 0:
            self.fail(key, f"must be > 0, got {v}")
        if nonneg and v < 0:
            self.fail(key, f"must be >= 0, got {v}")
        if maximum is not None and v > maximum:
            self.fail(key, f"must be <= {maximum}, got {v}")
        return float(v)

    def floats(self, table: Table, key: str, n: int, default: tuple[float, ...] | None = None,
               positive: bool = False) -> tuple[float, ...]:
        v = self.maybe_floats(table, key, n, positive)
        return self._default(key, default) if v is None else v

    def pair(self, table: Table, key: str, default: tuple[float, float] | None = None,
             positive: bool = False) -> tuple[float, float]:
        a, b = self.floats(table, key, 2, default, positive)
        return a, b

    def maybe_pair(self, table: Table, key: str) -> tuple[float, float] | None:
        v = self.maybe_floats(table, key, 2)
        return None if v is None else (v[0], v[1])

    def triple(self, table: Table, key: str, default: tuple[float, float, float] | None = None,
               positive: bool = False) -> tuple[float, float, float]:
        a, b, c = self.floats(table, key, 3, default, positive)
        return a, b, c

    def maybe_floats(self, table: Table, key: str, n: int, positive: bool = False) -> tuple[float, ...] | None:
        v = self._get(table, key, False)
        if v is None:
            return None
        if not isinstance(v, list) or len(v) != n or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v):
            self.fail(key, f"must be an array of {n} numbers, got {v!r}")
        if positive and any(x <= 0 for x in v):
            self.fail(key, f"all values must be > 0, got {v!r}")
        return tuple(float(x) for x in v)

    def string(self, table: Table, key: str, default: str | None = None,
               choices: tuple[str, ...] | None = None) -> str:
        v = self.maybe_string(table, key, choices)
        return self._default(key, default) if v is None else v

    def maybe_string(self, table: Table, key: str, choices: tuple[str, ...] | None = None) -> str | None:
        v = self._get(table, key, False)
        if v is None:
            return None
        if not isinstance(v, str) or not v.strip():
            self.fail(key, f"must be a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            self.fail(key, f"must be one of {', '.join(choices)}, got {v!r}")
        return v

    def boolean(self, table: Table, key: str, default: bool) -> bool:
        v = self._get(table, key, False)
        if v is None:
            return default
        if not isinstance(v, bool):
            self.fail(key, f"must be true or false, got {v!r}")
        return v


def _read_color(r: _Reader, obj: Table, key: str) -> tuple[float, float, float]:
    c = r.triple(obj, key, default=(0.6, 0.6, 0.6))
    if any(x < 0 for x in c) or max(c) > 255:
        r.fail(key, f"color components must be 0..1 or 0..255, got {list(c)}")
    if max(c) > 1.0:
        c = (c[0] / 255.0, c[1] / 255.0, c[2] / 255.0)
    return c


def _read_object(r: _Reader, o: Any, i: int) -> ObjectSpec:
    if not isinstance(o, dict):
        r.fail(f"objects[{i}]", "must be a table")
    name = r.string(o, f"objects[{i}].name")
    key = f"objects[{name}]"
    r.only(o, key, {"name", "shape", "size_m", "position_m", "yaw_deg", "color", "on", "handle_height_m"})
    shape = r.string(o, f"{key}.shape", "box", choices=SHAPES)
    size = r.triple(o, f"{key}.size_m", positive=True)
    if shape == "cylinder" and abs(size[0] - size[1]) > 1e-9:
        r.fail(f"{key}.size_m", f"a cylinder needs size_m = [diameter, diameter, height], got {list(size)}")
    handle = 0.0
    if shape == "box_with_handle":
        handle = r.number(o, f"{key}.handle_height_m", 0.3 * size[2], positive=True)
        if handle >= size[2]:
            r.fail(f"{key}.handle_height_m", f"must be below the total height {size[2]}, got {handle}")
    pos = r.triple(o, f"{key}.position_m")
    return ObjectSpec(name=name, shape=shape, size_m=size, position_m=pos,
                      yaw_deg=r.number(o, f"{key}.yaw_deg", 0.0),
                      color_rgb=_read_color(r, o, f"{key}.color"),
                      on=r.maybe_string(o, f"{key}.on"), handle_height_m=handle)


def _read_person(r: _Reader, p: Table, names: list[str]) -> PersonSpec:
    d = PersonSpec(target="")
    r.only(p, "person", set(PersonSpec.__dataclass_fields__))
    raw_teach_from = p.get("teach_from", [])
    if "targets" in p:
        targets = p["targets"]
        if not isinstance(targets, list) or not targets or not all(isinstance(t, str) for t in targets):
            r.fail("person.targets", f"must be a non-empty array of object names, got {targets!r}")
        said = p.get("utterances", [])
        if not isinstance(said, list) or len(said) != len(targets) or not all(isinstance(u, str) for u in said):
            r.fail("person.utterances", f"must be one utterance per target ({len(targets)}), got {said!r}")
        if "target" in p or "utterance" in p:
            r.fail("person.targets", "give either target/utterance or targets/utterances, not both")
        for t in targets:
            if t not in names:
                r.fail("person.targets", f"no object named {t!r} (objects: {', '.join(names)})")
        p = {k: v for k, v in p.items() if k not in ("targets", "utterances", "teach_from")}
        p["target"], p["utterance"] = targets[0], said[0]
        many: tuple[tuple[str, ...], tuple[str, ...]] = (tuple(targets), tuple(said))
    else:
        many = ((), ())
    teach_from = _teach_from(r, raw_teach_from, len(many[0]))
    target = r.string(p, "person.target")
    if target not in names:
        r.fail("person.target", f"no object named {target!r} (objects: {', '.join(names)})")
    mistake = r.maybe_string(p, "person.mistake", choices=FEATURE_NAMES)
    pos = r.maybe_pair(p, "person.position_m")
    on_clash = r.string(p, "person.on_clash", d.on_clash, choices=CLASH_ANSWERS)
    if p.get("teach") is False and p.get("then_scan_known") is not True:
        r.fail("person.teach", "a person who teaches nothing needs then_scan_known = true (else nothing happens)")
    num = _defaults_from(r, p, "person", d)
    return PersonSpec(target=target, utterance=r.string(p, "person.utterance", d.utterance),
                      pointing_noise_m=num("pointing_noise_m", nonneg=True, maximum=0.2),
                      across_edge_noise_ratio=num("across_edge_noise_ratio", nonneg=True, maximum=1.0),
                      hand_size_m=num("hand_size_m", positive=True, maximum=0.4),
                      move_s=num("move_s", positive=True), hold_s=num("hold_s", positive=True),
                      settle_s=num("settle_s", nonneg=True), confirm_margin_s=num("confirm_margin_s", nonneg=True),
                      retry_s=num("retry_s", positive=True), tremor_m=num("tremor_m", nonneg=True, maximum=0.05),
                      mistake=mistake, mistake_offset_m=num("mistake_offset_m", positive=True, maximum=1.0),
                      position_m=pos, targets=many[0] or (target,),
                      utterances=many[1] or (r.string(p, "person.utterance", d.utterance),),
                      on_clash=on_clash, then_scan_known=_flag(r, p, "then_scan_known", d.then_scan_known),
                      teach=_flag(r, p, "teach", d.teach),
                      touch_accept_iou=num("touch_accept_iou", nonneg=True, maximum=1.0),
                      touch_top_probability=num("touch_top_probability", nonneg=True, maximum=1.0),
                      touch_edge_probability=num("touch_edge_probability", nonneg=True, maximum=1.0),
                      touch_neighbour_probability=num("touch_neighbour_probability", nonneg=True, maximum=1.0),
                      teach_from=teach_from)


def _teach_from(r: _Reader, raw: object, n_targets: int) -> tuple[tuple[float, float, float], ...]:
    if not isinstance(raw, list) or (raw and len(raw) != max(n_targets - 1, 0)):
        r.fail("person.teach_from", f"must be one [x, y, yaw_deg] per target after the first ({max(n_targets - 1, 0)}), "
                                    f"got {raw!r}")
    out = []
    for i, v in enumerate(raw):
        x, y, yaw = r.floats({f"teach_from[{i}]": v}, f"person.teach_from[{i}]", 3)
        out.append((x, y, yaw))
    return tuple(out)


class _Number(Protocol):
    def __call__(self, name: str, positive: bool = False, nonneg: bool = False,
                 maximum: float | None = None) -> float: ...


def _defaults_from(r: _Reader, t: Table, section: str, defaults: object) -> _Number:
    """``num(field, **checks)``: the number at ``section.field``, its default the dataclass's own."""
    def num(name: str, positive: bool = False, nonneg: bool = False, maximum: float | None = None) -> float:
        return r.number(t, f"{section}.{name}", getattr(defaults, name), positive=positive, nonneg=nonneg,
                        maximum=maximum)
    return num


def _flag(r: _Reader, p: Table, key: str, default: bool) -> bool:
    value = p.get(key, default)
    if not isinstance(value, bool):
        r.fail(f"person.{key}", f"must be true or false, got {value!r}")
    return value


def _read_robot(r: _Reader, t: Table) -> RobotSpec:
    d = RobotSpec()
    r.only(t, "robot", set(RobotSpec.__dataclass_fields__))
    start = r.triple(t, "robot.start")
    raw_stops = t.get("stops", [])
    if not isinstance(raw_stops, list):
        r.fail("robot.stops", "must be an array of [x, y, yaw_deg]")
    stops = tuple(r.triple({f"stops[{i}]": s}, f"robot.stops[{i}]") for i, s in enumerate(raw_stops))
    num = _defaults_from(r, t, "robot", d)
    return RobotSpec(camera_height_m=num("camera_height_m", positive=True, maximum=3.0),
                     camera_tilt_deg=num("camera_tilt_deg", maximum=89.0),
                     start=start, stops=stops, linear_mps=num("linear_mps", positive=True),
                     angular_degps=num("angular_degps", positive=True),
                     linear_accel_mps2=num("linear_accel_mps2", positive=True),
                     angular_accel_degps2=num("angular_accel_degps2", positive=True),
                     settle_s=num("settle_s", nonneg=True), radius_m=num("radius_m", positive=True, maximum=2.0))


def _read_slam(r: _Reader, t: Table) -> SlamSpec:
    d = SlamSpec()
    r.only(t, "slam", set(SlamSpec.__dataclass_fields__))
    sxy = t.get("sigma_xy_m", d.sigma_xy_m)
    if isinstance(sxy, (int, float)) and not isinstance(sxy, bool):
        sxy = [sxy, sxy]
    sxy = r.pair({"sigma_xy_m": list(sxy) if isinstance(sxy, (list, tuple)) else sxy}, "slam.sigma_xy_m")
    if min(sxy) < 0:
        r.fail("slam.sigma_xy_m", f"must be >= 0, got {list(sxy)}")
    lost = r.maybe_pair(t, "slam.lost_between")
    if lost is not None and lost[1] <= lost[0]:
        r.fail("slam.lost_between", f"must be [start_s, end_s] with end after start, got {list(lost)}")
    num = _defaults_from(r, t, "slam", d)
    return SlamSpec(sigma_xy_m=sxy, sigma_yaw_deg=num("sigma_yaw_deg", nonneg=True),
                    drift_m_per_sqrt_m=num("drift_m_per_sqrt_m", nonneg=True),
                    drift_yaw_deg_per_sqrt_m=num("drift_yaw_deg_per_sqrt_m", nonneg=True),
                    jump_probability=num("jump_probability", nonneg=True, maximum=1.0),
                    jump_m=num("jump_m", nonneg=True), jitter_m=num("jitter_m", nonneg=True),
                    jitter_deg=num("jitter_deg", nonneg=True), rate_hz=num("rate_hz", positive=True),
                    latency_s=num("latency_s", nonneg=True), lost_between=lost,
                    corrected=r.boolean(t, "slam.corrected", d.corrected),
                    corrected_sigma_m=num("corrected_sigma_m", nonneg=True),
                    corrected_sigma_yaw_deg=num("corrected_sigma_yaw_deg", nonneg=True))


def _fps(r: _Reader, t: Table) -> float:
    fps = r.number(t, "camera.fps", 15.0, positive=True, maximum=120.0)
    if fps < 1.0:     # the simulated clock steps 1/fps: 1e-9 fps would be one frame per 30 years
        r.fail("camera.fps", f"must be from 1 to 120 frames per second, got {fps}")
    return fps


def _read_camera(r: _Reader, t: Table) -> CameraSpec:
    d = DepthNoiseSpec()
    r.only(t, "camera", {"width", "height", "fx", "fy", "cx", "cy", "distortion", "resolution_scale",
                         "depth_min_m", "depth_max_m", "depth_fov_deg", "fps", "depth_noise", "color_noise",
                         "exposure_s"})
    size = dict(KINECT_720P_SIZE)
    for key in ("width", "height"):
        if key in t:
            v = r.number(t, f"camera.{key}", positive=True, maximum=4096)
            if v != int(v) or v < 64:
                r.fail(f"camera.{key}", f"must be a whole number of pixels from 64 to 4096, got {t[key]!r}")
            size[key] = int(v)
    k = {key: r.number(t, f"camera.{key}", value, positive=True) for key, value in KINECT_720P_PINHOLE.items()}
    dist = t.get("distortion", KINECT_720P_DISTORTION)
    if not isinstance(dist, list) or len(dist) > 8 or not all(isinstance(x, (int, float)) for x in dist):
        r.fail("camera.distortion", f"must be up to 8 numbers k1 k2 p1 p2 k3 k4 k5 k6, got {dist!r}")
    scale = r.number(t, "camera.resolution_scale", 1.0, positive=True, maximum=4.0)
    w, h = max(1, round(size["width"] * scale)), max(1, round(size["height"] * scale))
    # pixel centres at integer coordinates: scale about the image corner (-0.5, -0.5)
    intr = CameraIntrinsics.from_pinhole(w, h, k["fx"] * scale, k["fy"] * scale,
                                         (k["cx"] + 0.5) * scale - 0.5, (k["cy"] + 0.5) * scale - 0.5,
                                         np.asarray(dist, dtype=np.float64))
    dn = r.table(t, "camera.depth_noise")
    r.only(dn, "camera.depth_noise", set(DepthNoiseSpec.__dataclass_fields__))
    num = _defaults_from(r, dn, "camera.depth_noise", d)
    noise = DepthNoiseSpec(**{f: num(f, nonneg=True) for f in DepthNoiseSpec.__dataclass_fields__})
    if noise.edge_invalid_probability + noise.flying_probability > 1.0:
        r.fail("camera.depth_noise", "edge_invalid_probability + flying_probability must be <= 1")
    dmin = r.number(t, "camera.depth_min_m", 0.5, positive=True)
    dmax = r.number(t, "camera.depth_max_m", 3.86, positive=True)
    if dmax <= dmin:
        r.fail("camera.depth_max_m", f"must be above depth_min_m ({dmin}), got {dmax}")
    fov = r.pair(t, "camera.depth_fov_deg", (75.0, 65.0), positive=True)
    return CameraSpec(intrinsics=intr, depth_min_m=dmin, depth_max_m=dmax, depth_fov_deg=fov,
                      fps=_fps(r, t), depth_noise=noise,
                      color_noise=r.number(t, "camera.color_noise", 2.0, nonneg=True),
                      exposure_s=r.number(t, "camera.exposure_s", 0.02, nonneg=True, maximum=0.2))
