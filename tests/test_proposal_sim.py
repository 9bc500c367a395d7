"""One touch in the simulated rooms: the simulator's RGB-D (its Kinect noise, dropouts and flying
pixels at edges, the person standing beside the object) against its truth, for what real rooms
have: a wall behind, a neighbour touching, a thing on top, a table top without depth, a small
far object, a round one, a touch on the floor or a wall."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.drivers.sim.scene import Scene
from labelbot.drivers.sim.world import SimWorld
from labelbot.service.geometry.evaluation import iou_2d, iou_3d
from labelbot.service.geometry.lens import project_points
from labelbot.service.geometry.projection import project_box
from labelbot.service.geometry.proposal import propose_box
from labelbot.wire.spatial import apply_T, invert_T

T_S = 0.5


def room(objects: list[dict], target: str, scale: float = 0.5, robot: dict | None = None) -> dict:
    return {"name": "touch_test", "room": {"size_m": [3.0, 3.0], "height_m": 2.5}, "objects": objects,
            "person": {"target": target, "utterance": "start thing end"},
            "robot": robot or {"camera_height_m": 0.95, "camera_tilt_deg": 22.0, "start": [0.4, 1.5, 0.0]},
            "camera": {"resolution_scale": scale}}


def box(name: str, size: list[float], x: float, y: float, color: list[int], yaw: float = 0.0,
        on: str | None = None, shape: str = "box") -> dict:
    d = {"name": name, "shape": shape, "size_m": size, "position_m": [x, y, 0.0], "yaw_deg": yaw, "color": color}
    if on:
        d["on"] = on
    return d


def world(spec: dict | str, target: str | None = None, seed: int = 0) -> tuple[SimWorld, object]:
    if isinstance(spec, str):
        sc = Scene.load(spec, {"person": {"target": target, "utterance": "start thing end"}} if target else None)
    else:
        sc = Scene.from_dict(spec)
    w = SimWorld(sc, seed)
    w.set_dialog_state("idle", 0.0)
    return w, w.render(T_S)


def camera_of(w: SimWorld) -> np.ndarray:
    return invert_T(w.T_world_camera_true(T_S))


def up(w: SimWorld) -> np.ndarray:
    return camera_of(w)[:3, :3] @ np.array([0.0, 0.0, 1.0])


def touch_on(w: SimWorld, name: str, where: str = "front", height: float = 0.6, across: float = 0.0) -> np.ndarray:
    """A point on the named object's face nearest the camera (or its top), camera frame."""
    obj = next(o for o in w.objects if o.name == name)
    T = camera_of(w) @ obj.T_world_object
    h = obj.dimensions_m / 2.0
    cam = invert_T(T)[:3, 3]
    p = np.zeros(3)
    if where == "top":
        p[2] = h[2]
    else:
        ax = int(np.argmax(np.abs(cam[:2]) / h[:2]))
        p[ax] = np.sign(cam[ax]) * h[ax]
        p[1 - ax] = across * h[1 - ax]
        p[2] = (2 * height - 1) * h[2]
    return apply_T(T, p[None])[0]


def truth(w: SimWorld, name: str, intr) -> tuple[np.ndarray, list[float]]:
    obj = next(o for o in w.objects if o.name == name)
    corners = apply_T(camera_of(w), obj.corners_world())
    return corners, project_box(corners, intr).box_2d_px


def proposed(w: SimWorld, frame, p: np.ndarray):
    return propose_box(frame.color_rgb, frame.depth_mm, frame.intrinsics, p, up=up(w))


def assert_matches(w, frame, name, res, iou2: float = 0.85, iou3: float = 0.6) -> None:
    assert res.ok, res.reason
    corners, box2 = truth(w, name, frame.intrinsics)
    assert iou_2d(res.box_2d_px, box2) >= iou2, (iou_2d(res.box_2d_px, box2), res.cuboid.dimensions_m)
    assert iou_3d(res.cuboid.corners(), corners) >= iou3, (iou_3d(res.cuboid.corners(), corners),
                                                           res.cuboid.dimensions_m)


def test_box_against_the_wall():
    spec = room([box("crate", [0.40, 0.30, 0.35], 2.85, 1.5, [170, 90, 40], yaw=90.0)], "crate")
    w, f = world(spec)
    assert_matches(w, f, "crate", proposed(w, f, touch_on(w, "crate")))


def test_neighbours_touching_side_by_side():
    spec = room([box("left", [0.30, 0.30, 0.30], 1.9, 1.66, [200, 60, 40]),
                 box("right", [0.30, 0.30, 0.30], 1.9, 1.36, [40, 90, 200])], "left")
    w, f = world(spec)
    for name in ("left", "right"):
        res = proposed(w, f, touch_on(w, name))
        assert_matches(w, f, name, res)
        assert res.cuboid.dimensions_m.max() < 0.4          # not both


def test_a_thing_on_top_is_left_out_of_the_night_stand_and_is_its_own_object():
    spec = room([box("night_stand", [0.45, 0.40, 0.50], 1.8, 1.5, [150, 110, 70]),
                 box("lamp", [0.14, 0.14, 0.30], 1.8, 1.5, [235, 235, 220], on="night_stand")], "night_stand")
    w, f = world(spec)
    stand = proposed(w, f, touch_on(w, "night_stand", height=0.5))
    assert_matches(w, f, "night_stand", stand)
    assert stand.cuboid.dimensions_m[2] < 0.56
    lamp = proposed(w, f, touch_on(w, "lamp", height=0.5))
    assert_matches(w, f, "lamp", lamp, iou3=0.5)


def test_a_round_object_gets_the_square_around_it():
    spec = room([box("drum", [0.30, 0.30, 0.45], 1.8, 1.5, [200, 170, 40], shape="cylinder")], "drum")
    w, f = world(spec)
    res = proposed(w, f, touch_on(w, "drum", height=0.5))
    assert_matches(w, f, "drum", res)
    assert res.details["shape"] == "round"
    np.testing.assert_allclose(res.cuboid.dimensions_m, [0.30, 0.30, 0.45], atol=0.03)


def test_the_small_far_tea_pack_and_the_table_without_a_top():
    w, f = world("paper_objects", "tea_pack")
    res = proposed(w, f, touch_on(w, "tea_pack", "top"))
    assert_matches(w, f, "tea_pack", res, iou2=0.85, iou3=0.3)
    # the table top returns no depth at this grazing angle: its depth comes from its colour in the image
    table = proposed(w, f, touch_on(w, "study_table", "top"))
    assert_matches(w, f, "study_table", table)
    assert table.cuboid.dimensions_m[1] > 0.5


@pytest.mark.parametrize("where", ["floor", "wall"])
def test_a_touch_on_the_floor_or_a_wall_is_refused(where):
    spec = room([box("crate", [0.40, 0.30, 0.35], 1.8, 1.5, [170, 90, 40])], "crate")
    w, f = world(spec)
    T_cw = camera_of(w)
    p_world = np.array([1.4, 1.2, 0.0]) if where == "floor" else np.array([3.0, 1.0, 1.3])
    p = apply_T(T_cw, p_world[None])[0]
    uv = project_points(p[None], f.intrinsics)[0]
    assert 0 <= uv[0] < f.intrinsics.width and 0 <= uv[1] < f.intrinsics.height
    res = proposed(w, f, p)
    assert not res.ok
    assert ("floor" in res.reason) if where == "floor" else ("wall" in res.reason)


def test_a_touch_in_the_air_has_no_depth_and_says_so():
    spec = room([box("crate", [0.40, 0.30, 0.35], 1.8, 1.5, [170, 90, 40])], "crate")
    w, f = world(spec)
    res = proposed(w, f, np.array([0.0, 0.0, 0.35]))       # 35 cm in front of the lens: nothing there
    assert not res.ok and "depth" in res.reason
