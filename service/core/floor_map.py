"""The floor grid the service keeps: its camera's depth placed by SLAM poses, merged with the robot's own map.

:class:`FloorMap` takes camera frames (``integrate_hz`` of them a second, each with a SLAM pose within the
sync skew; the robot's footprint free where it stands; none while a person teaches, who stands beside the object)
into a :class:`~labelbot.service.planning.depth_grid.DepthGrid`,
and the map the robot publishes (a map server's ``/map``, Nav2's costmap: ``nav_msgs/OccupancyGrid`` on the
``map`` key) as it comes. :meth:`FloorMap.grid` is the two merged (``[map] use_published``; a published map
older than ``stale_after_s`` is left out and said so), :meth:`FloorMap.describe` says in words what the grid is
made of, for the log, the status and scan.json. ``[map]``: docs/scan-plan.md.

Threads: the worker thread only (frames, poses and published maps reach it through the inbox).
"""
from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from labelbot.dialogs.flow import POINT_NAMES
from labelbot.drivers.slam import SlamTracker
from labelbot.service.config.sections import MapConfig
from labelbot.service.planning.depth_grid import DepthGrid, DepthGridSettings
from labelbot.service.planning.grid import FloorGrid, merge_published
from labelbot.wire.navigation import OccupancyGrid
from labelbot.wire.types import RGBDFrame

log = logging.getLogger("labelbot.service")
NS = 1_000_000_000
# while a person teaches the robot an object they stand beside it, pointing: their body and arms would be obstacles
# around the object (behind it too, where the camera never sees the floor again to clear them); no frame of these
# states goes into the grid
TEACHING_STATES = frozenset({"name", "clash", *POINT_NAMES, "validate", "rejected", "ready"})


class FloorMap:
    """The camera's grid and the robot's published map, merged for the planner."""

    def __init__(self, cfg: MapConfig, T_camerabase_camera: np.ndarray, slam: SlamTracker, max_skew_s: float,
                 clock: Callable[[], int], publish: Callable[[OccupancyGrid], None] | None = None) -> None:
        self.cfg = cfg
        self._publish = publish or (lambda grid: None)
        self._next_pub_ns = 0
        self._T_cb_c = np.asarray(T_camerabase_camera, float)
        self._slam, self._max_skew_s, self._clock = slam, max_skew_s, clock
        self._depth: DepthGrid | None = None          # made at the first frame with a pose (centred there)
        self._next_ns = 0
        self._pending: RGBDFrame | None = None        # a frame waiting for its SLAM pose
        self._published: OccupancyGrid | None = None
        self._published_at_ns = 0
        self._said: str | None = None                 # the last map state logged (said once per change)
        self._sent_version = (-1, -1)
        self._teaching = False

    # --- inputs (worker thread) ---------------------------------------------------------------------
    def phase(self, state: str) -> None:
        """The dialog's state: no frame goes into the grid while a person teaches (TEACHING_STATES)."""
        self._teaching = state in TEACHING_STATES
        if self._teaching:
            self._pending = None

    def frame(self, frame: RGBDFrame) -> None:
        """A camera frame: into the grid when one is due and its SLAM pose is known (the pose of a frame comes
        after it, by SLAM's latency: the frame waits for it until the next frame arrives, then once more)."""
        if self._teaching:
            return
        pending, self._pending = self._pending, None
        if pending is not None and not self._integrate(pending) and frame.stamp_ns - pending.stamp_ns < NS:
            self._pending = pending
        if frame.stamp_ns >= self._next_ns and frame.depth_mm.size and self._pending is None:
            self._next_ns = frame.stamp_ns + int(NS / self.cfg.integrate_hz)
            if not self._integrate(frame):
                self._pending = frame

    def _integrate(self, frame: RGBDFrame) -> bool:
        pose, _why = self._slam.pose_at(frame.stamp_ns, self._max_skew_s)
        if pose is None or not pose.tracking:
            return False
        T_wc = pose.T_world_camerabase @ self._T_cb_c
        depth = self._grid_at(T_wc[:2, 3])
        depth.stand(T_wc[:2, 3], self.cfg.robot_radius_m)
        stride = max(1, int(round(frame.intrinsics.width / 160)))      # ~160 columns, whatever the resolution
        depth.integrate(frame.depth_mm, frame.intrinsics, T_wc, stride)
        return True

    def _grid_at(self, xy: np.ndarray) -> DepthGrid:
        if self._depth is None:
            c = self.cfg
            self._depth = DepthGrid(xy, DepthGridSettings(c.resolution_m, c.size_m, c.robot_height_m,
                                                          c.floor_tolerance_m, c.max_range_m))
        return self._depth

    def published(self, grid: OccupancyGrid) -> None:
        """The robot's own map (key ``map``) arrived."""
        if grid.frame_id and grid.frame_id != "map":
            self._say(f"the published map is in frame {grid.frame_id!r}, not the SLAM map's 'map': it is used as if "
                      "it were")
        self._published, self._published_at_ns = grid, self._clock()

    # --- what the planner and the status read ---------------------------------------------------------
    def map_state(self) -> str:
        """``off`` | ``missing`` (none published yet) | ``fresh`` | ``stale``."""
        if not self.cfg.use_published:
            return "off"
        if self._published is None:
            return "missing"
        age = (self._clock() - self._published_at_ns) / NS
        return "stale" if self.cfg.stale_after_s > 0 and age > self.cfg.stale_after_s else "fresh"

    def describe(self) -> str:
        """One line: what the grid is made of now."""
        state = self.map_state()
        frames = self._depth.frames if self._depth is not None else 0
        camera = f"the camera's depth ({frames} frames)" if frames else None
        age = (self._clock() - self._published_at_ns) / NS
        if state == "fresh":
            assert self._published is not None
            p = self._published
            return (f"{camera or 'no depth yet'} and the robot's map ({p.width} x {p.height} cells of "
                    f"{p.resolution_m:g} m, {age:.0f} s old)")
        why = {"stale": f"the robot's map is stale (the last one {age:.0f} s ago, [map] stale_after_s = "
                        f"{self.cfg.stale_after_s:g})",
               "missing": "no map published on the map key (a map server's /map, Nav2's costmap)",
               "off": "[map] use_published = false"}[state]
        return f"{camera} only: {why}" if camera else f"nothing yet: no depth seen, and {why}"

    def grid(self, lo_xy: np.ndarray, hi_xy: np.ndarray) -> FloorGrid:
        """The merged grid over the map rectangle ``lo_xy`` .. ``hi_xy`` (said once when the map is missing or
        stale)."""
        state = self.map_state()
        if state in ("missing", "stale"):
            self._say(f"the floor grid is {self.describe()}")
        elif state == "fresh":
            self._say(None)
        if self._depth is not None:
            out = self._depth.grid().window(lo_xy, hi_xy)
        else:
            out = FloorGrid.empty(lo_xy, hi_xy, self.cfg.resolution_m)
        if state == "fresh" and self._published is not None:
            out = merge_published(out, self._published, self.cfg.free_max, self.cfg.occupied_min)
        return out

    def tick(self, now_ns: int) -> None:
        """The worker's loop: publish the grid (key floor_grid) when it changed, at most ``publish_hz``."""
        if now_ns < self._next_pub_ns:
            return
        self._next_pub_ns = now_ns + int(NS / self.cfg.publish_hz)
        grid = self.publication()
        if grid is not None:
            self._publish(grid)

    def publication(self, force: bool = False) -> OccupancyGrid | None:
        """The grid to publish (key floor_grid): the camera's known cells merged with the map, once per change."""
        if self._depth is None:
            return None
        version = (self._depth.version, self._published_at_ns)
        if version == self._sent_version and not force:
            return None
        self._sent_version = version
        state = self._depth.state_codes()
        rows, cols = np.nonzero(state)
        if not len(rows):
            return None
        g = self._depth.grid()
        res = g.resolution_m
        lo = np.array([g.origin_xy[0] + cols.min() * res, g.origin_xy[1] + rows.min() * res]) - 0.5
        hi = np.array([g.origin_xy[0] + (cols.max() + 1) * res, g.origin_xy[1] + (rows.max() + 1) * res]) + 0.5
        if self.map_state() == "fresh" and self._published is not None:
            p = self._published
            corners = np.array([[p.origin_xy_yaw[0], p.origin_xy_yaw[1]]])
            lo = np.minimum(lo, corners.min(axis=0))
            hi = np.maximum(hi, corners.max(axis=0) + [p.width * p.resolution_m, p.height * p.resolution_m])
        return self.grid(lo, hi).to_occupancy(self._clock())

    def _say(self, line: str | None) -> None:
        if line is not None and line != self._said:
            log.warning(line)
        self._said = line
