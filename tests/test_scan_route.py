"""One scan's route (service/core/scan_route.py): planned on the service's floor grid from its SLAM pose, planned
again before each drive without the places already seen from or refused, and what scan.json and the person get."""
from __future__ import annotations

import math

import numpy as np

from labelbot.drivers.slam import SlamTracker
from labelbot.service.config.sections import MapConfig
from labelbot.service.core.floor_map import FloorMap
from labelbot.service.core.scan_route import CoveragePlanner, PlannerInputs, ScanRoute
from labelbot.service.planning.faces import Box
from labelbot.service.planning.nbv import CoverageSettings
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL
from labelbot.wire.types import BaseGoal, CameraIntrinsics, RGBDFrame, SlamPose

INTR = CameraIntrinsics.from_pinhole(640, 360, 302.95, 302.8, 319.5, 181.9)


def _room(w_m: float, h_m: float) -> OccupancyGrid:
    n, m = int(h_m / 0.05), int(w_m / 0.05)
    cells = np.zeros((n, m), np.int8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = 100
    return OccupancyGrid(0, 0.05, (0.0, 0.0, 0.0), cells)


def _pose(x: float, y: float, yaw: float, stamp_ns: int = 1) -> SlamPose:
    """The camera base at 0.9 m, pitched down 25 deg, looking along yaw."""
    p = math.radians(25.0)
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rz @ Ry, [x, y, 0.9]
    return SlamPose(stamp_ns, T)


def _route(slam: SlamTracker, floor: FloorMap, box: Box, published: list[dict]) -> ScanRoute:
    T_cb_c = np.eye(4)
    T_cb_c[:3, :3] = R_CAMERABASE_OPTICAL
    inputs = PlannerInputs(floor, slam, T_cb_c, lambda: INTR, CoverageSettings())
    return ScanRoute("coverage", [box], (), CoveragePlanner(inputs, [box], [box]), CoverageSettings(),
                     published.append, floor.describe)


def test_a_coverage_route_plans_on_the_published_map_and_plans_again_around_what_was_refused():
    slam = SlamTracker()
    slam.push(_pose(2.5, 1.0, math.pi / 2))
    floor = FloorMap(MapConfig(), np.eye(4), slam, 0.05, lambda: 1)
    floor.published(_room(5.0, 5.0))
    T = np.eye(4)
    T[:3, 3] = [2.5, 2.6, 0.15]
    box = Box("case", np.array([0.4, 0.3, 0.3]), T)
    published: list[dict] = []
    route = _route(slam, floor, box, published)
    route.plan_ahead(1)
    first = list(route.stops)
    assert 2 <= len(first) <= 4 and route.note is None
    route.publish(1)
    assert published[-1]["active"] and len(published[-1]["stops"]) == len(first)
    assert "the robot's map" in published[-1]["floor_grid"]
    route.refuse(first[0], "aborted", "the goal lies in an obstacle")
    route.plan_ahead(1)                      # from where the robot still stands, without the refused place
    assert all(math.dist((g.x_m, g.y_m), (first[0].x_m, first[0].y_m)) > 0.3 for g in route.stops)
    summary = route.summary()
    assert summary["plan"] == "coverage" and summary["goals_refused"][0]["reason"].startswith("aborted: the goal")
    assert set(summary["coverage"]["objects"]["case"]["faces"]) == {"+x", "-x", "+y", "-y", "+z"}
    assert "base refused 1 of" in (route.finish_note() or "")
    route.publish(None)
    assert published[-1]["active"] is False


def test_no_stop_when_nothing_is_safe_and_the_route_says_so():
    slam = SlamTracker()
    slam.push(_pose(0.5, 0.3, math.pi / 2))
    floor = FloorMap(MapConfig(), np.eye(4), slam, 0.05, lambda: 1)
    floor.published(_room(0.9, 1.0))                 # a closet
    T = np.eye(4)
    T[:3, 3] = [0.45, 0.6, 0.15]
    route = _route(slam, floor, Box("case", np.array([0.3, 0.3, 0.3]), T), [])
    route.plan_ahead(1)
    assert route.stops == [] and (route.finish_note() or "").startswith("no stop is safe to drive to: no free floor")


def test_a_fixed_route_keeps_its_stops_and_still_scores_nothing_without_views():
    T = np.eye(4)
    route = ScanRoute("circle", [Box("b", np.array([0.3, 0.3, 0.3]), T)], [BaseGoal(1, 1.0, 0.0, 0.0)])
    route.plan_ahead(1)
    assert [g.goal_id for g in route.stops] == [1] and route.finish_note() is None
    assert route.face_coverage()["b"]["sides_covered"] == 0


def test_a_face_the_depth_reads_past_counts_of_what_is_there_and_is_not_planned_again():
    """The box was taught 7 cm longer than the object: the halt's depth reads the wall behind the box's last
    column of -x samples. Those are not there: the face's coverage is of the rest (covered), and a plan made
    after the view aims at no more of it."""
    box = Box("b", np.array([0.3, 0.3, 0.3]), np.eye(4))
    box.T_world_object[:3, 3] = [2.0, 2.0, 0.15]
    route = ScanRoute("circle", [box], [BaseGoal(1, 0.5, 2.0, 0.0)])
    pose = _pose(0.7, 2.0, 0.0)
    T_cb_c = np.eye(4)
    T_cb_c[:3, :3] = R_CAMERABASE_OPTICAL
    Twc = pose.T_world_camerabase @ T_cb_c
    s = route.samples
    pts_c = (np.linalg.inv(Twc) @ np.c_[s.points, np.ones(len(s.points))].T).T[:, :3]
    K = INTR.K
    depth = np.full((INTR.height, INTR.width), 4000, np.uint16)          # the wall behind, 4 m
    face = s.face == 1
    missing = face & (s.points[:, 1] > 2.0 + 0.15 - 0.07)
    for n in np.flatnonzero(face & ~missing):
        u, v = K[0, 0] * pts_c[n, 0] / pts_c[n, 2] + K[0, 2], K[1, 1] * pts_c[n, 1] / pts_c[n, 2] + K[1, 2]
        depth[int(round(v)) - 3:int(round(v)) + 4, int(round(u)) - 3:int(round(u)) + 4] = int(pts_c[n, 2] * 1000)
    assert missing.any()
    frame = RGBDFrame(1, np.zeros((INTR.height, INTR.width, 3), np.uint8), depth, INTR)
    route.view_taken(0, frame, Twc)
    assert route.gone()[missing].all() and not route.gone()[face & ~missing].any()
    assert route.face_coverage()["b"]["faces"]["-x"] == 1.0
    assert route.views[0]["added"]["b -x"] == 1.0
    assert (route.seen | route.gone())[face].all()           # what the next plan is given as done
