"""The floor grid from depth (service/planning/depth_grid.py, service/core/floor_map.py), on real frames.

tests/data/rgbd_slambook2: three real RGB-D frames of a dining room with their camera poses (SOURCE.md); the
camera moves 1.5 m between the first and the last. Its world frame is not z-up: the floor plane is fitted once
(RANSAC on the carpet of frame 1) and the poses are put on it, as a SLAM map with gravity would have them.
Then the carpet must be free floor, the dining table an obstacle as high as a table, and the frames must agree
where they see the same cells. The core's FloorMap is checked on the simulator's frames for its timing: a
frame waits for its SLAM pose (which comes after it), a published map is merged, and a stale one is said.
"""
from __future__ import annotations

import logging
import pathlib

import cv2
import numpy as np
import open3d as o3d
import pytest

from labelbot.drivers.slam import SlamTracker
from labelbot.service.config.sections import MapConfig
from labelbot.service.core.floor_map import FloorMap
from labelbot.service.planning.depth_grid import DepthGrid, DepthGridSettings
from labelbot.service.planning.grid import FREE, OCCUPIED, UNKNOWN
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.spatial import matrix_from_quat
from labelbot.wire.types import CameraIntrinsics, RGBDFrame, SlamPose

DATA = pathlib.Path(__file__).parent / "data" / "rgbd_slambook2"
INTR = CameraIntrinsics.from_pinhole(640, 480, 518.0, 519.0, 325.5, 253.5)
FRAMES = (1, 2, 5)


def poses() -> list[np.ndarray]:
    out = []
    for line in (DATA / "pose.txt").read_text().splitlines():
        if line.strip():
            tx, ty, tz, qx, qy, qz, qw = map(float, line.split())
            T = np.eye(4)
            T[:3, :3] = matrix_from_quat([qx, qy, qz, qw])
            T[:3, 3] = [tx, ty, tz]
            out.append(T)
    return out


def depth(i: int) -> np.ndarray:
    return cv2.imread(str(DATA / "depth" / f"{i}.pgm"), cv2.IMREAD_UNCHANGED)


def points(i: int, rows: slice, cols: slice, T: np.ndarray) -> np.ndarray:
    z = depth(i)[rows, cols].astype(float) / 1000.0
    v, u = np.mgrid[rows, cols]
    ok = z > 0
    pc = np.column_stack([(u[ok] - INTR.cx) * z[ok] / INTR.fx, (v[ok] - INTR.cy) * z[ok] / INTR.fy, z[ok]])
    return pc @ T[:3, :3].T + T[:3, 3]


CARPET = (slice(330, 470, 4), slice(20, 200, 4))      # frame 1: the carpet, lower left
TABLE = (slice(300, 400, 4), slice(450, 600, 4))      # frame 1: the dining table's top, right


@pytest.fixture(scope="module")
def gravity() -> np.ndarray:
    """T_up_world: the slambook world put on its floor (z up, the floor at z = 0)."""
    carpet = points(1, slice(320, 470), slice(20, 200), poses()[0])
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(carpet))
    o3d.utility.random.seed(3)
    (a, b, c, d), inliers = cloud.segment_plane(0.02, 3, 500)
    assert len(inliers) > 0.7 * len(carpet)
    z = -np.array([a, b, c])                     # the camera is above the floor: up is against the normal
    x = np.cross(z, np.cross([1.0, 0.0, 0.0], z))
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z])
    T[2, 3] = -d
    return T


def grid_of(frames: tuple[int, ...], T_up: np.ndarray) -> DepthGrid:
    g = DepthGrid((0.0, 0.0), DepthGridSettings(size_m=12.0, max_range_m=5.0))
    P = poses()
    for i in frames:
        g.integrate(depth(i), INTR, T_up @ P[i - 1], stride=4)
    return g


def states_at(g: DepthGrid, pts: np.ndarray) -> np.ndarray:
    rows, cols, ok = g._cells(pts[:, :2])
    return g.state_codes()[rows[ok], cols[ok]]


def test_real_frames_give_free_carpet_and_a_table_as_high_as_a_table(gravity):
    g = grid_of(FRAMES, gravity)
    P = poses()
    carpet = points(1, *CARPET, gravity @ P[0])
    assert abs(np.median(carpet[:, 2])) < 0.02
    assert (states_at(g, carpet) == FREE).mean() > 0.8
    table = points(1, *TABLE, gravity @ P[0])
    assert (states_at(g, table) == OCCUPIED).mean() > 0.95
    rows, cols, ok = g._cells(table[:, :2])
    top = np.median(g.top_m[rows[ok], cols[ok]])
    assert 0.65 < top < 0.9, f"the table's top at {top:.2f} m"


@pytest.mark.parametrize("a, b", [(1, 2), (2, 5)])
def test_real_frames_agree_where_they_see_the_same_floor(gravity, a, b):
    """Measured: frames 1 and 2 share 476 cells and agree on 94.5 % of them, 2 and 5 on 94 % of 197 (1 and 5,
    1.5 m apart, share only 158 cells, 83 %)."""
    first, last = grid_of((a,), gravity).state_codes(), grid_of((b,), gravity).state_codes()
    both = (first != UNKNOWN) & (last != UNKNOWN)
    assert both.sum() > 150
    assert (first[both] == last[both]).mean() > 0.9


def test_an_obstacle_that_leaves_is_cleared_by_the_floor_seen_there():
    g = DepthGrid((0.0, 0.0), DepthGridSettings(size_m=4.0))
    person = np.array([[1.0, 0.0, 0.9]] * 5 + [[1.0, 0.0, 0.5]] * 5)
    floor = np.array([[1.01, 0.01, 0.0]] * 10)
    g._update(person, np.zeros(len(person), bool), np.ones(len(person), bool))
    cell = g._cells(np.array([[1.0, 0.0]]))
    assert g.state_codes()[cell[0][0], cell[1][0]] == OCCUPIED
    for _ in range(4):
        g._update(floor, np.ones(len(floor), bool), np.zeros(len(floor), bool))
    assert g.state_codes()[cell[0][0], cell[1][0]] == FREE


# --- the core's FloorMap -------------------------------------------------------------------------------------

def sim_frame(stamp_ns: int) -> tuple[RGBDFrame, SlamPose]:
    """A frame of the simulator's tiny scene from its start, and the SLAM pose of its time."""
    from labelbot.drivers.sim.scene import Scene
    from labelbot.drivers.sim.world import SimWorld
    w = SimWorld(Scene.load("tiny", {"camera": {"resolution_scale": 0.25}, "noise": False}), 0)
    f = w.render(stamp_ns / 1e9)
    return f, SlamPose(stamp_ns, w.T_world_base_true(stamp_ns / 1e9) @ w.T_base_camerabase)


def test_floor_map_waits_for_the_pose_of_a_frame_merges_the_map_and_says_when_it_is_stale(caplog):
    now = [0]
    slam = SlamTracker(stale_after_s=1.0)
    T_cb_c = np.eye(4)
    T_cb_c[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    fm = FloorMap(MapConfig(stale_after_s=5.0), T_cb_c, slam, 0.05, lambda: now[0])
    frame, pose = sim_frame(1_000_000_000)
    fm.frame(frame)                        # its pose is not there yet (SLAM's latency): it waits
    assert fm.describe().startswith("nothing yet: no depth seen")
    slam.push(pose)
    later = RGBDFrame(frame.stamp_ns + 66_000_000, frame.color_rgb, frame.depth_mm, frame.intrinsics)
    fm.frame(later)
    assert "1 frames" in fm.describe() and fm.map_state() == "missing"
    g = fm.grid(np.array([0.0, 0.0]), np.array([4.0, 3.0]))
    assert (g.state == FREE).sum() > 50 and (g.state == OCCUPIED).sum() > 5
    cells = np.zeros((60, 80), np.int8)
    cells[:, 70:] = 100                    # the robot's map knows a wall the camera did not see
    fm.published(OccupancyGrid(0, 0.05, (0.0, 0.0, 0.0), cells))
    merged = fm.grid(np.array([0.0, 0.0]), np.array([4.0, 3.0]))
    assert fm.map_state() == "fresh" and merged.state_at(np.array([[3.8, 1.0]]))[0] == OCCUPIED
    now[0] = 6_000_000_000
    with caplog.at_level(logging.WARNING, logger="labelbot.service"):
        stale = fm.grid(np.array([0.0, 0.0]), np.array([4.0, 3.0]))
    assert fm.map_state() == "stale" and stale.state_at(np.array([[3.8, 1.0]]))[0] != OCCUPIED
    assert any("stale" in r.message for r in caplog.records)
    assert fm.publication() is not None and fm.publication() is None     # once per change
    fm.phase("P2")                         # a person teaches, beside the object: nothing goes into the grid
    frames = fm.describe()
    fm.frame(RGBDFrame(later.stamp_ns + 2_000_000_000, frame.color_rgb, frame.depth_mm, frame.intrinsics))
    assert fm.describe() == frames
