"""The scan's planning room (service/planning/): grids and boxes in, stops out.

The floor grid (inflation, paths over free cells, a published map merged in), what a camera pose sees of a box's
faces (field of view, incidence, occlusion by another box and by the grid at its height) and the next-best-view
plan: every stop free, reachable, facing its target with the whole box in view, and none when nothing is safe.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from labelbot.service.planning import nbv
from labelbot.service.planning.faces import (
    Box,
    CameraModel,
    depth_verdicts,
    face_samples,
    footprint_cells,
    seen_in_depth,
    visible,
)
from labelbot.service.planning.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    FloorGrid,
    clearance_m,
    merge_published,
    path_lengths,
    traversable,
)
from labelbot.service.planning.nbv import CoverageSettings, plan_coverage
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL

RES = 0.05


def T(x: float, y: float, z: float, yaw: float = 0.0) -> np.ndarray:
    M = np.eye(4)
    c, s = math.cos(yaw), math.sin(yaw)
    M[:2, :2] = [[c, -s], [s, c]]
    M[:3, 3] = [x, y, z]
    return M


def box(name: str, x: float, y: float, size: tuple[float, float, float], yaw: float = 0.0) -> Box:
    return Box(name, np.array(size, float), T(x, y, size[2] / 2.0, yaw))


def room(w: float, h: float, wall_top: float = 2.5) -> FloorGrid:
    """A room of free floor with walls one cell thick around it."""
    g = FloorGrid.empty((0.0, 0.0), (w, h), RES)
    g.state[:] = FREE
    for edge in (np.s_[0, :], np.s_[-1, :], np.s_[:, 0], np.s_[:, -1]):
        g.state[edge] = OCCUPIED
        g.top_m[edge] = wall_top
    return g


def camera_at(x: float, y: float, yaw: float, height: float = 0.9, tilt_deg: float = 25.0) -> CameraModel:
    """The simulator's Kinect at half resolution (640 x 360), ``height`` above the floor, pitched down."""
    p = math.radians(tilt_deg)
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Twc = T(x, y, height, yaw)
    Twc[:3, :3] = Twc[:3, :3] @ Ry @ R_CAMERABASE_OPTICAL
    K = np.array([[302.95, 0, 319.5], [0, 302.8, 181.9], [0, 0, 1]])
    return CameraModel.from_pose(Twc, K, 640, 360, 0.5, 3.86)


# --- the grid -------------------------------------------------------------------------------------------

def test_paths_go_around_obstacles_and_never_cut_a_corner():
    passable = np.ones((5, 5), bool)
    passable[1:4, 2] = False
    d = path_lengths(passable, (2, 0), 1.0)
    assert d[2, 4] == pytest.approx(4 + 2 * math.sqrt(2), abs=1e-9)     # over the wall's end, both ways round
    assert np.isinf(d[2, 2])
    passable[:, 2] = False
    assert np.isinf(path_lengths(passable, (2, 0), 1.0)[2, 4])            # cut off: not reachable


def test_inflation_keeps_the_robots_radius_from_every_obstacle():
    g = room(2.0, 2.0)
    trav = traversable(g, 0.25)
    xy = g.centres(*np.nonzero(trav))
    assert len(xy) > 0
    assert xy.min() >= 0.05 + 0.25 - 1e-9 and xy.max() <= 2.0 - 0.05 - 0.25 + 1e-9
    assert np.all(clearance_m(g)[trav] >= 0.25)


def test_a_published_map_is_merged_cell_by_cell():
    g = FloorGrid.empty((0.0, 0.0), (1.0, 1.0), RES)
    g.state[0:4, 0:4] = FREE          # the camera saw free floor here ...
    g.state[10, 10] = OCCUPIED        # ... and an obstacle here (the map says free: it stays an obstacle)
    g.top_m[10, 10] = 0.4
    cells = np.zeros((10, 10), np.int8)          # a coarser map, 0.1 m cells, all free ...
    cells[0, 0] = 100                            # ... but an obstacle in the corner the camera saw free
    cells[9, :] = -1                             # ... and unknown along the top
    m = merge_published(g, OccupancyGrid(0, 0.1, (0.0, 0.0, 0.0), cells))
    assert m.state[0, 0] == OCCUPIED and np.isinf(m.top_m[0, 0])         # the map's obstacle, height unknown
    assert m.state[10, 10] == OCCUPIED and m.top_m[10, 10] == pytest.approx(0.4)
    assert m.state[5, 5] == FREE and m.state[19, 5] == UNKNOWN


# --- what a view sees --------------------------------------------------------------------------------------

def test_a_face_is_seen_head_on_and_not_from_behind_or_at_a_grazing_angle():
    b = box("b", 0.0, 0.0, (0.4, 0.3, 0.3))
    s = face_samples([b])
    cam = camera_at(-1.5, 0.0, 0.0)           # in front of the -x face, looking along +x
    seen = visible(cam, cam.poses(np.array([[-1.5, 0.0, 0.0]])), s)[0]
    f = s.fractions(seen)["b"]
    assert f["-x"] == 1.0 and f["+x"] == 0.0 and f["+y"] == 0.0 and f["-y"] == 0.0
    cam2 = camera_at(-1.5, 0.0, 0.0)
    far_side = visible(cam2, cam2.poses(np.array([[1.5, 1.5, -3 * math.pi / 4]])), s)[0]
    g = s.fractions(far_side)["b"]
    assert g["+x"] == 1.0 and g["+y"] == 1.0 and g["-x"] == 0.0


def test_another_box_hides_what_is_behind_it():
    target = box("t", 0.0, 0.0, (0.4, 0.3, 0.3))
    wall = box("w", -0.8, 0.0, (0.1, 1.0, 1.0))
    s = face_samples([target])
    cam = camera_at(-2.0, 0.0, 0.0)
    pose = cam.poses(np.array([[-2.0, 0.0, 0.0]]))
    assert s.fractions(visible(cam, pose, s)[0])["t"]["-x"] == 1.0
    assert s.fractions(visible(cam, pose, s, occluders=[target, wall])[0])["t"]["-x"] == 0.0


def test_the_grid_hides_below_an_obstacles_top_and_not_above_it():
    """A low bench between the camera and a tall cabinet hides the cabinet's bottom, not its top."""
    cabinet = box("c", 0.0, 0.0, (0.42, 0.6, 0.8))
    g = FloorGrid.empty((-3.0, -1.0), (1.0, 1.0), RES)
    g.state[:] = FREE
    rows, cols = np.nonzero(footprint_cells(g, [box("bench", -0.9, 0.0, (0.2, 0.8, 0.45))], 0.0))
    g.state[rows, cols] = OCCUPIED
    g.top_m[rows, cols] = 0.45
    s = face_samples([cabinet])
    cam = camera_at(-2.2, 0.0, 0.0)
    seen = visible(cam, cam.poses(np.array([[-2.2, 0.0, 0.0]])), s, grid=g)[0]
    face = (s.face == 1)                     # -x, towards the camera
    z = s.points[face, 2]
    assert seen[face][z > 0.6].all() and not seen[face][z < 0.2].any()


def test_a_saved_views_depth_decides_what_it_saw():
    b = box("b", 0.0, 0.0, (0.4, 0.3, 0.3))
    s = face_samples([b])
    cam = camera_at(-1.5, 0.0, 0.0)
    Twc = cam.poses(np.array([[-1.5, 0.0, 0.0]]))[0]
    u, v, z = cam.project(Twc, s.points)
    depth = np.zeros((cam.height, cam.width))
    for uu, vv, zz in zip(u[0], v[0], z[0]):        # the depth image shows the face ...
        depth[int(round(vv)) - 3:int(round(vv)) + 4, int(round(uu)) - 3:int(round(uu)) + 4] = zz
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    assert s.fractions(seen_in_depth(s, depth, K, Twc))["b"]["-x"] == 1.0
    assert s.fractions(seen_in_depth(s, depth * 0.7, K, Twc))["b"]["-x"] == 0.0     # ... or something before it


# --- the plan ------------------------------------------------------------------------------------------------

def _check_stops(plan, grid: FloorGrid, boxes: list[Box], robot_xy: tuple[float, float], radius: float) -> None:
    clear = clearance_m(grid)
    for stop in plan.stops:
        r, c = (int(v[0]) for v in grid.cells_of(np.array([[stop.x_m, stop.y_m]])))
        assert grid.state[r, c] == FREE and clear[r, c] >= radius, f"stop {stop} is not in free space"
        for b in boxes:
            d = np.abs(np.array([stop.x_m, stop.y_m]) - b.centre[:2])
            assert not (d[0] <= b.dimensions_m[0] / 2 + radius and d[1] <= b.dimensions_m[1] / 2 + radius)
        target = next(b for b in boxes if b.id == stop.object_id)
        bearing = math.atan2(target.centre[1] - stop.y_m, target.centre[0] - stop.x_m)
        assert abs(math.remainder(bearing - stop.yaw_rad, 2 * math.pi)) < 1e-6, "a stop faces its target"


def test_coverage_sees_every_side_from_free_reachable_stops_each_with_the_whole_box_in_view():
    g = room(5.0, 5.0)
    b = box("b", 2.5, 2.5, (0.4, 0.3, 0.3))
    cam = camera_at(2.5, 1.2, math.pi / 2)
    plan = plan_coverage([b], [b], g, (2.5, 1.2, math.pi / 2), cam, CoverageSettings())
    assert plan.reason is None, plan.reason
    assert all(plan.coverage["b"][f] >= 0.9 for f in ("+x", "-x", "+y", "-y"))
    assert 2 <= len(plan.stops) <= 4
    _check_stops(plan, g, [b], (2.5, 1.2), 0.25)
    for stop in plan.stops:
        assert cam.fits(cam.poses(np.array([[stop.x_m, stop.y_m, stop.yaw_rad]])), b)[0]
    # the drive: each leg is the grid path from the stop before; together shorter than a circle of 8 around it
    assert plan.path_m < 0.75 * 2 * math.pi * 1.2


def test_furniture_in_the_way_is_driven_around_and_not_stood_in():
    g = room(5.0, 5.0)
    b = box("b", 2.5, 3.2, (0.4, 0.3, 0.3))
    sofa = box("sofa", 2.5, 2.3, (1.6, 0.5, 0.7))      # between the robot and the object, not a known box
    rows, cols = np.nonzero(footprint_cells(g, [sofa], 0.0))
    g.state[rows, cols] = OCCUPIED
    g.top_m[rows, cols] = 0.7
    cam = camera_at(2.5, 1.0, math.pi / 2)
    plan = plan_coverage([b], [b], g, (2.5, 1.0, math.pi / 2), cam, CoverageSettings())
    assert plan.stops, plan.reason
    _check_stops(plan, g, [b, sofa], (2.5, 1.0), 0.25)
    # the first leg cannot go through the sofa: longer than the straight line
    first = plan.stops[0]
    assert first.path_m >= math.hypot(first.x_m - 2.5, first.y_m - 1.0) - 1e-6


def test_no_stop_when_nothing_is_safe_and_the_reason_says_why():
    g = room(1.0, 1.0)              # a closet: no cell is 0.25 m from the walls and the box
    b = box("b", 0.5, 0.5, (0.3, 0.3, 0.3))
    cam = camera_at(0.5, 0.2, math.pi / 2)
    plan = plan_coverage([b], [b], g, (0.5, 0.2, math.pi / 2), cam, CoverageSettings())
    assert plan.stops == () and "no free floor" in (plan.reason or ""), plan.reason
    empty = FloorGrid.empty((0, 0), (4, 4), RES)
    plan = plan_coverage([b], [b], empty, (0.5, 0.2, 0.0), cam, CoverageSettings())
    assert plan.stops == () and "the floor grid is empty" in (plan.reason or "")


def test_a_face_against_the_wall_is_reported_and_does_not_eat_the_budget():
    g = room(3.0, 3.0)
    b = box("b", 1.5, 2.75, (0.6, 0.4, 0.5))       # its +y face 0.05 m from the wall
    cam = camera_at(1.5, 0.8, math.pi / 2)
    plan = plan_coverage([b], [b], g, (1.5, 0.8, math.pi / 2), cam, CoverageSettings())
    assert plan.best["b"]["+y"] == 0.0 and "b +y" in (plan.reason or "")
    assert len(plan.stops) < CoverageSettings().views_max


def test_several_objects_at_once_and_the_places_to_avoid():
    g = room(6.0, 4.0)
    a, b = box("a", 1.5, 2.0, (0.4, 0.3, 0.3)), box("b", 4.5, 2.0, (0.5, 0.4, 0.6))
    cam = camera_at(3.0, 0.5, math.pi / 2)
    plan = plan_coverage([a, b], [a, b], g, (3.0, 0.5, math.pi / 2), cam, CoverageSettings(views_max=16))
    assert {s.object_id for s in plan.stops} == {"a", "b"}
    assert all(plan.coverage[o][f] >= 0.9 for o in ("a", "b") for f in ("+x", "-x", "+y", "-y"))
    _check_stops(plan, g, [a, b], (3.0, 0.5), 0.25)
    avoid = [(s.x_m, s.y_m) for s in plan.stops[:1]]
    again = plan_coverage([a, b], [a, b], g, (3.0, 0.5, math.pi / 2), cam, CoverageSettings(views_max=16),
                          avoid_xy=avoid, avoid_m=0.3)
    assert all(math.dist((s.x_m, s.y_m), avoid[0]) > 0.3 for s in again.stops)


def test_the_cameras_view_of_a_wall_a_few_centimetres_off_is_the_maps_wall():
    """SLAM error smears the wall the camera sees into the room; the published map's wall stands for it there,
    and an obstacle of the camera's away from the map's obstacles stays."""
    g = FloorGrid.empty((0.0, 0.0), (2.0, 2.0), RES)
    g.state[:] = FREE
    g.state[:, 2:4] = OCCUPIED           # the camera's wall, 10-20 cm into the room
    g.state[20, 20] = OCCUPIED           # something the map does not know
    cells = np.zeros((40, 40), np.int8)
    cells[:, 0:2] = 100                  # the map's wall: the first 10 cm
    m = merge_published(g, OccupancyGrid(0, RES, (0.0, 0.0, 0.0), cells))
    assert (m.state[:, 0:2] == OCCUPIED).all() and (m.state[:, 3] == FREE).all()
    assert m.state[20, 20] == OCCUPIED


@pytest.mark.parametrize("where", ["in the open", "behind a sofa"])
def test_the_stops_and_their_order_are_chosen_together(monkeypatch, where):
    """The set of stops and its tour chosen as one (every set of up to 3 stops of a pool spread around the
    object, each in its best order) drives less than the greedy stop-by-stop choice, for the same faces."""
    g = room(5.0, 5.0)
    if where == "in the open":
        b, robot = box("b", 2.5, 2.5, (0.4, 0.3, 0.3)), (2.5, 1.3, math.pi / 2)
    else:
        b, robot = box("b", 2.5, 3.2, (0.4, 0.3, 0.3)), (2.5, 1.0, math.pi / 2)
        sofa = box("sofa", 2.5, 2.3, (1.6, 0.5, 0.7))
        rows, cols = np.nonzero(footprint_cells(g, [sofa], 0.0))
        g.state[rows, cols] = OCCUPIED
        g.top_m[rows, cols] = 0.7
    cam = camera_at(*robot)
    samples = face_samples([b])
    seen = visible(cam, cam.poses(np.array([robot])), samples, [b]).any(axis=0)     # the labeling spot's view
    s = CoverageSettings()

    def cost(plan) -> float:
        return plan.path_m + s.stop_cost_m * len(plan.stops)
    joint = plan_coverage([b], [b], g, robot, cam, s, seen=seen, samples=samples)
    monkeypatch.setattr(nbv, "JOINT_STOPS", 0)          # the greedy choice, shortened and ordered, alone
    greedy = plan_coverage([b], [b], g, robot, cam, s, seen=seen, samples=samples)
    assert joint.reason is None and greedy.reason is None
    assert all(joint.coverage["b"][f] >= 0.9 for f in ("+x", "-x", "+y", "-y")), joint.coverage
    assert cost(joint) <= cost(greedy) - 0.05, (cost(joint), cost(greedy))
    _check_stops(joint, g, [b], robot[:2], 0.25)


def test_the_drive_has_a_lower_bound_that_no_plan_beats():
    """drive_bounds: no plan covers the open faces with less than its lower bound (the plan's own drive
    included), the shortest drive it finds lies between the two, and nothing open needs no drive."""
    g = room(5.0, 5.0)
    b, robot = box("b", 2.5, 2.5, (0.4, 0.3, 0.3)), (2.5, 1.3, math.pi / 2)
    cam = camera_at(*robot)
    samples = face_samples([b])
    seen = visible(cam, cam.poses(np.array([robot])), samples, [b]).any(axis=0)
    s = CoverageSettings()
    bounds = nbv.drive_bounds([b], [b], g, robot, cam, s, seen=seen, samples=samples)
    plan = plan_coverage([b], [b], g, robot, cam, s, seen=seen, samples=samples)
    assert bounds.open_faces == 3                     # the labeling spot sees -y only
    # the far side: around the box to a stop that sees +y, at least the straight line there and back up
    assert 1.5 < bounds.lower_m <= bounds.best_m <= plan.path_m + 1e-9, (bounds, plan.path_m)
    assert bounds.best_stops >= 2                     # no stop sees three sides within 60 deg
    everything = np.ones_like(seen)
    done = nbv.drive_bounds([b], [b], g, robot, cam, s, seen=everything, samples=samples)
    assert (done.lower_m, done.best_m, done.open_faces) == (0.0, 0.0, 0)


def test_where_the_depth_reads_past_a_face_that_part_is_not_there():
    """A box taught 10 cm longer than the object: the view's depth reads the wall behind where the box's
    last column of samples lies; those samples are absent (not unseen), the face's share is of the rest, and
    the plan does not go back for them. Something nearer (an occluder) or no reading is never absent."""
    b = box("b", 0.0, 0.0, (0.4, 0.3, 0.3))
    s = face_samples([b])
    cam = camera_at(-1.5, 0.0, 0.0)
    Twc = cam.poses(np.array([[-1.5, 0.0, 0.0]]))[0]
    u, v, z = cam.project(Twc, s.points)
    K = np.array([[cam.fx, 0, cam.cx], [0, cam.fy, cam.cy], [0, 0, 1]])
    face = s.face == 1                                     # -x: its normal faces the camera
    short = face & (s.points[:, 1] > 0.1)                  # the object ends 5 cm before the box's +y edge
    depth = np.full((cam.height, cam.width), 3.0)          # the wall behind
    for n in np.flatnonzero(face & ~short):
        vv, uu = int(round(v[0, n])), int(round(u[0, n]))
        depth[vv - 3:vv + 4, uu - 3:uu + 4] = z[0, n]
    seen, absent = depth_verdicts(s, depth, K, Twc)
    assert not seen[short].any() and absent[short].all() and not absent[face & ~short].any()
    gone = s.not_there(absent, seen)
    assert s.fractions(seen)["b"]["-x"] < 0.9 <= s.fractions(seen, gone)["b"]["-x"] == 1.0
    assert not depth_verdicts(s, depth * 0.5, K, Twc)[1].any()              # nearer: hidden, not absent
    assert not depth_verdicts(s, np.zeros_like(depth), K, Twc)[1].any()     # no reading: nothing known
    # more than half of a face gone: the box is off by more than a few centimetres, nothing is taken away
    assert not s.not_there(face, np.zeros_like(face)).any()


def test_a_side_face_seen_only_where_the_whole_box_does_not_fit_is_taken_in_parts(monkeypatch):
    # a 1.2 m table in a small room: its back and ends are seen well only from close by, where the whole
    # table does not fit the image; the plan takes them in parts (and says so) rather than leaving them unseen
    g = room(3.0, 3.4)
    table = box("table", 1.5, 2.2, (1.2, 0.6, 0.73))
    cam = camera_at(1.5, 0.6, math.pi / 2)
    s = CoverageSettings()
    plan = plan_coverage([table], [table], g, (1.5, 0.6, math.pi / 2), cam, s)
    poses = cam.poses(np.array([[st.x_m, st.y_m, st.yaw_rad] for st in plan.stops]))
    assert not cam.fits(poses, table).all(), "some stop sees the table only in parts"
    assert "seen only from stops where the whole box does not fit the image" in (plan.reason or ""), plan.reason
    _check_stops(plan, g, [table], (1.5, 0.6), 0.25)
    monkeypatch.setattr(nbv, "PARTS_GAIN", 10.0)            # whole-box views only
    whole = plan_coverage([table], [table], g, (1.5, 0.6, math.pi / 2), cam, s)
    assert plan.coverage["table"]["+y"] >= 0.8 > 0.5 > whole.coverage["table"]["+y"]   # the back
    assert sum(plan.coverage["table"][f] for f in ("+x", "-x", "+y")) > \
        sum(whole.coverage["table"][f] for f in ("+x", "-x", "+y")) + 0.5
    # a box that fits from where its faces are seen keeps whole-box views only
    monkeypatch.setattr(nbv, "PARTS_GAIN", 0.25)
    b = box("b", 1.5, 2.2, (0.4, 0.3, 0.3))
    plan = plan_coverage([b], [b], g, (1.5, 0.6, math.pi / 2), cam, s)
    poses = cam.poses(np.array([[st.x_m, st.y_m, st.yaw_rad] for st in plan.stops]))
    assert cam.fits(poses, b).all() and "in parts" not in (plan.reason or "")
