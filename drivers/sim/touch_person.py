"""How the simulated person teaches by one touch: where the touch lands and how they answer the box shown.

A person asked to "touch the <name>" puts a fingertip on it once, somewhere that is easy to reach and
clearly on it: mostly on the face towards the robot, sometimes on the top, sometimes near an edge, and
now and then (when another object touches it) on that neighbour by mistake. Shown the robot's box, they
look at it as a person would: a thumb up when it is the object (its 2D box on the screen overlaps the
object's by at least ``touch_accept_iou``), else a fist (show the corners instead).

Frames: world (REP-103, metres); the robot's camera for what is shown; pixels (u right, v down).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from labelbot.drivers.sim.geometry import inv_T, project_points, transform_points
from labelbot.drivers.sim.scene import ObjectTruth, PersonSpec
from labelbot.wire.types import CameraIntrinsics

UP = np.array([0.0, 0.0, 1.0])
EDGE_BAND_M = (0.02, 0.03)    # a touch "near an edge" lies this far inside it


@dataclass(frozen=True)
class Touch:
    """Where the fingertip touches (world), how the finger comes ("top": from above, "side": along the
    face), and the object it touches (the target, or a neighbour by mistake), and where on it."""

    contact_world: np.ndarray
    style: str
    object_name: str
    where: str                   # "face", "top", "edge", "neighbour"


def touching_neighbours(target: ObjectTruth, objects: list[ObjectTruth], gap_m: float = 0.02) -> list[ObjectTruth]:
    """The objects whose boxes come within ``gap_m`` of the target's (a neighbour against it, its support,
    a thing standing on it)."""
    lo, hi = _bounds(target)
    out = []
    for o in objects:
        if o.name == target.name:
            continue
        olo, ohi = _bounds(o)
        if np.all(olo <= hi + gap_m) and np.all(ohi >= lo - gap_m):
            out.append(o)
    return out


def _bounds(o: ObjectTruth) -> tuple[np.ndarray, np.ndarray]:
    c = o.corners_world()
    return c.min(axis=0), c.max(axis=0)


def _facing(o: ObjectTruth, camera_world: np.ndarray) -> tuple[int, float]:
    """(axis, sign) of the object's side face most towards the camera (object frame x or y)."""
    T_ow = inv_T(o.T_world_object)
    cam = transform_points(T_ow, np.asarray(camera_world, float)[None])[0]
    half = o.dimensions_m / 2.0
    axis = int(np.argmax(np.abs(cam[:2]) / half[:2]))
    return axis, float(np.sign(cam[axis]) or 1.0)


def _on_face(o: ObjectTruth, camera_world: np.ndarray, rng: np.random.Generator, edge: bool) -> np.ndarray:
    """A point on the face towards the camera (a cylinder's surface towards it), in its central part or
    near one of its edges (left, right or top)."""
    half = o.dimensions_m / 2.0
    axis, sign = _facing(o, camera_world)
    other = 1 - axis
    p = np.zeros(3)
    a = rng.uniform(-0.7, 0.7) * half[other]
    h = rng.uniform(-0.5, 0.7) * half[2]
    if edge:
        inset = rng.uniform(*EDGE_BAND_M)
        side = int(rng.integers(3))
        if side < 2:
            a = (1 if side else -1) * max(half[other] - inset, 0.0)
        else:
            h = max(half[2] - inset, -half[2])
    p[axis], p[other], p[2] = sign * half[axis], a, h
    if o.shape == "cylinder":                     # on the round surface, towards the camera
        r = half[0]
        ang = np.arctan2(p[1], p[0]) if np.hypot(p[0], p[1]) > 1e-9 else 0.0
        cam = transform_points(inv_T(o.T_world_object), np.asarray(camera_world, float)[None])[0]
        base = np.arctan2(cam[1], cam[0])
        ang = base + rng.uniform(-0.6, 0.6) if not edge else base + rng.choice([-1.0, 1.0]) * 1.1
        p[0], p[1] = r * np.cos(ang), r * np.sin(ang)
    return transform_points(o.T_world_object, p[None])[0]


def _on_top(o: ObjectTruth, rng: np.random.Generator, edge: bool) -> np.ndarray:
    half = o.dimensions_m / 2.0
    top_h = half[2] - (o.handle_height_m if o.shape == "box_with_handle" else 0.0)
    x, y = rng.uniform(-0.6, 0.6) * half[0], rng.uniform(-0.6, 0.6) * half[1]
    if edge:
        inset = rng.uniform(*EDGE_BAND_M)
        if rng.random() < 0.5:
            x = np.sign(x or 1.0) * max(half[0] - inset, 0.0)
        else:
            y = np.sign(y or 1.0) * max(half[1] - inset, 0.0)
    if o.shape == "cylinder":
        r = half[0] * np.sqrt(rng.uniform(0.0, 0.5))
        ang = rng.uniform(0.0, 2 * np.pi)
        x, y = r * np.cos(ang), r * np.sin(ang)
    return transform_points(o.T_world_object, np.array([[x, y, top_h]]))[0]


def choose_touch(target: ObjectTruth, neighbours: list[ObjectTruth], camera_world: np.ndarray,
                 spec: PersonSpec, rng: np.random.Generator, top_visible: bool) -> Touch:
    """One touch of the target as a person makes it (see the module's text)."""
    u = rng.random()
    edge = rng.random() < spec.touch_edge_probability
    if neighbours and u < spec.touch_neighbour_probability:
        other = neighbours[int(rng.integers(len(neighbours)))]
        return Touch(_on_face(other, camera_world, rng, False), "side", other.name, "neighbour")
    if top_visible and u < spec.touch_neighbour_probability + spec.touch_top_probability:
        return Touch(_on_top(target, rng, edge), "top", target.name, "edge" if edge else "top")
    return Touch(_on_face(target, camera_world, rng, edge), "side", target.name, "edge" if edge else "face")


def box_2d(corners_world: np.ndarray, T_world_camera: np.ndarray, intr: CameraIntrinsics) -> list[float] | None:
    """The 2D box of a box's corners in the camera's image (clipped to it), or None when not in front."""
    p = transform_points(inv_T(T_world_camera), corners_world)
    if np.any(p[:, 2] <= 0.1):
        return None
    uv, _ = project_points(p, intr)
    x0, y0 = np.clip(uv.min(axis=0), 0, [intr.width - 1, intr.height - 1])
    x1, y1 = np.clip(uv.max(axis=0), 0, [intr.width - 1, intr.height - 1])
    return [float(x0), float(y0), float(x1), float(y1)]


def iou(a: list[float] | None, b: list[float] | None) -> float:
    if a is None or b is None:
        return 0.0
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def answer(shown_box_2d_px: list[float] | None, target: ObjectTruth, T_world_camera: np.ndarray,
           intr: CameraIntrinsics, spec: PersonSpec) -> tuple[bool, float]:
    """(is it the object?, the 2D IoU of the shown box with the target's): thumb up when at least
    ``touch_accept_iou``."""
    overlap = iou(shown_box_2d_px, box_2d(target.corners_world(), T_world_camera, intr))
    return overlap >= spec.touch_accept_iou, overlap


def next_touch(spec: PersonSpec, target: ObjectTruth, neighbours: list[ObjectTruth], camera_world: np.ndarray,
               seed: int, attempt: int, noise: bool) -> Touch:
    """The person's touch of ``target`` on its ``attempt``-th time (seeded per attempt); without noise
    always on the face in view, never near an edge or on a neighbour."""
    rng = np.random.default_rng([seed, 41, attempt] if noise else [0, 41, 0])
    top = float(target.corners_world()[:, 2].max())
    if not noise:
        spec = dataclasses.replace(spec, touch_neighbour_probability=0.0, touch_edge_probability=0.0)
    return choose_touch(target, neighbours, camera_world, spec, rng, top_visible=float(camera_world[2]) > top + 0.05)
