"""The route of one scan: its stops, the goals the base refused, and what its views have seen of the faces.

A :class:`ScanRoute` is made by ``scan_starts.py`` for every scan. Its stops are fixed (``[scan] plan =
"circle"`` or ``"list"``, a resumed session) or planned on the floor grid by the next-best view
(``"coverage"``, :class:`CoveragePlanner`): then the stops still ahead are planned again before every drive,
from where the robot stands, with what the views so far have seen and the grid as it is now (a goal the base
refused is not planned again). Whatever the plan, every halt's view is scored against the targets' faces
from its depth (:func:`labelbot.service.planning.faces.seen_in_depth`), so scan.json says each face's
coverage (docs/dataset.md, "Scan plan and coverage in scan.json").

Threads: only the service's worker thread.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.floor_map import FloorMap
from labelbot.service.planning.faces import Box, CameraModel, FaceSamples, depth_verdicts, face_samples
from labelbot.service.planning.nbv import CoverageSettings, coverage_summary, plan_coverage
from labelbot.wire.types import BaseGoal, CameraIntrinsics, RGBDFrame

log = logging.getLogger("labelbot.service")
REFUSED_KEEP_OUT_M = 0.3        # no new stop this near a goal the base refused or a stop already visited
# a face sample farther than [scan] max_distance_m + this from the camera does not count as seen (a known box seen
# across the room is seldom refined: its depth is too noisy, and its labels keep the SLAM error)
SEEN_BEYOND_M = 0.3


@dataclass(frozen=True)
class PlannerInputs:
    """What the coverage planner needs besides the targets: the grid, the robot's pose and its camera."""

    floor: FloorMap
    slam: SlamTracker
    T_camerabase_camera: np.ndarray
    intrinsics: Callable[[], CameraIntrinsics]
    settings: CoverageSettings
    depth_range_m: tuple[float, float] = (0.5, 3.5)


class CoveragePlanner:
    """Plans the stops still ahead of a coverage scan (nbv.py) from the robot's latest SLAM pose."""

    def __init__(self, inputs: PlannerInputs, targets: Sequence[Box], occluders: Sequence[Box]) -> None:
        self.inputs, self.targets, self.occluders = inputs, tuple(targets), tuple(occluders)
        self.last_reason: str | None = None
        self.last_candidates = 0

    def plan(self, seen: np.ndarray, samples: FaceSamples, avoid: Sequence[tuple[float, float]],
             first_id: int, budget: int) -> tuple[BaseGoal, ...]:
        """The stops from ``first_id`` on; ``seen`` are the ``samples`` the views so far show; no stop near the
        places in ``avoid`` (refused goals, views already taken)."""
        i = self.inputs
        pose = i.slam.latest
        if pose is None or not pose.tracking:
            self.last_reason = "no tracking SLAM pose to plan from"
            return ()
        T_wc = pose.T_world_camerabase @ i.T_camerabase_camera
        intr = i.intrinsics()
        near, far = i.depth_range_m
        camera = CameraModel.from_pose(T_wc, intr.K, intr.width, intr.height, near,
                                       min(far, i.settings.max_distance_m + SEEN_BEYOND_M))
        robot = (float(T_wc[0, 3]), float(T_wc[1, 3]), math.atan2(T_wc[1, 2], T_wc[0, 2]))
        reach = i.settings.max_distance_m + i.settings.robot_radius_m + 0.5
        pts = np.array([[robot[0], robot[1]], *[b.centre[:2] for b in self.targets]])
        grid = i.floor.grid(pts.min(axis=0) - reach, pts.max(axis=0) + reach)
        plan = plan_coverage(self.targets, self.occluders, grid, robot, camera,
                             dataclasses.replace(i.settings, views_max=budget), seen=seen, samples=samples,
                             avoid_xy=avoid, avoid_m=REFUSED_KEEP_OUT_M)
        self.last_reason, self.last_candidates = plan.reason, plan.candidates
        return tuple(BaseGoal(first_id + k, v.x_m, v.y_m, v.yaw_rad) for k, v in enumerate(plan.stops))


class ScanRoute:
    """One scan's stops (1, 2, ...; 0 is the labeling spot), the refused goals and the faces seen."""

    def __init__(self, kind: str, targets: Sequence[Box], stops: Sequence[BaseGoal] = (),
                 planner: CoveragePlanner | None = None, coverage: CoverageSettings = CoverageSettings(),
                 publish: Callable[[dict], None] | None = None, map_words: Callable[[], str] | None = None) -> None:
        self.kind = kind
        self.targets = tuple(targets)
        self.stops: list[BaseGoal] = list(stops)
        self.coverage = coverage
        self.samples = face_samples(self.targets, coverage.sample_spacing_m)
        self.seen = np.zeros(len(self.samples.area_m2), bool)
        self.absent = np.zeros(len(self.samples.area_m2), bool)   # where a view's depth read past the box
        self.refused: list[dict] = []
        self.views: list[dict] = []         # per halt view: its stop and the faces it added
        self.visited: list[tuple[float, float]] = []   # where the views were taken (camera on the floor)
        self.planner = planner
        self._publish = publish or (lambda body: None)
        self._map_words = map_words or (lambda: "")
        self.note: str | None = None        # why the plan ends short (said when the scan ends)

    # --- the plan -------------------------------------------------------------------------------------
    def plan_ahead(self, next_index: int) -> None:
        """Before driving to stop ``next_index``: a coverage route plans the stops from there on again."""
        if self.planner is None:
            return
        avoid = [(r["x_m"], r["y_m"]) for r in self.refused] + self.visited    # nothing new to see there
        budget = self.coverage.views_max - (next_index - 1)
        done = self.seen | self.gone()       # what the views saw, and the parts of faces they showed are not there
        ahead = self.planner.plan(done, self.samples, avoid, next_index, budget) if budget > 0 else ()
        if budget <= 0:
            self.planner.last_reason = f"the view budget of {self.coverage.views_max} stops is spent"
        self.stops = self.stops[:next_index - 1] + list(ahead)
        self.note = self.planner.last_reason
        if self.note and not ahead:
            log.warning("scan plan: no more stops: %s", self.note)

    def refuse(self, goal: BaseGoal, status: str, reason: str | None) -> None:
        why = f"{status}: {reason}" if reason else status
        self.refused.append({"stop": goal.goal_id, "x_m": round(goal.x_m, 3), "y_m": round(goal.y_m, 3),
                             "yaw_rad": round(goal.yaw_rad, 4), "reason": why})
        log.warning("the base refused stop %d at (%.2f, %.2f): %s; on to the next stop", goal.goal_id, goal.x_m,
                    goal.y_m, why)

    # --- what the views saw ---------------------------------------------------------------------------
    def view_taken(self, stop_index: int, frame: RGBDFrame, T_world_camera: np.ndarray) -> None:
        """A halt's view: the face samples its depth shows are seen."""
        self.visited.append((float(T_world_camera[0, 3]), float(T_world_camera[1, 3])))
        if not len(self.seen) or frame.depth_mm.size == 0:
            return
        depth_m = np.asarray(frame.depth_mm, float) * 0.001
        seen, absent = depth_verdicts(self.samples, depth_m, frame.intrinsics.K, T_world_camera,
                                      self.coverage.max_incidence_deg,
                                      max_range_m=self.coverage.max_distance_m + SEEN_BEYOND_M)
        before = self.samples.fractions(self.seen, self.gone())
        self.seen |= seen
        self.absent |= absent
        after = self.samples.fractions(self.seen, self.gone())
        added = {f"{oid} {f}": round(after[oid][f] - before[oid][f], 3) for oid in after for f in after[oid]
                 if after[oid][f] > before[oid].get(f, 0.0)}
        self.views.append({"stop": stop_index, "added": added})

    def gone(self) -> np.ndarray:
        """The face samples no view saw where a view's depth read past them (FaceSamples.not_there): the box
        was taught a little larger than the object there; a face's share is of the rest of it."""
        return self.samples.not_there(self.absent, self.seen)

    def face_coverage(self) -> dict[str, dict]:
        return coverage_summary(self.samples.fractions(self.seen, self.gone()), self.coverage.coverage_target)

    def summary(self) -> dict:
        """scan.json's ``plan`` and ``coverage`` (docs/dataset.md)."""
        return {"plan": self.kind, "goals_refused": list(self.refused), "plan_note": self.note,
                "floor_grid": self._map_words(),
                "coverage": {"target": self.coverage.coverage_target,
                             "max_incidence_deg": self.coverage.max_incidence_deg,
                             "objects": self.face_coverage(), "views": list(self.views)}}

    def finish_note(self) -> str | None:
        """What the person hears when the scan ends short, in plain words (the planner's own reason is in the
        log and scan.json): no stop is safe, sides no safe stop saw, goals the base refused."""
        parts = []
        if self.kind == "coverage" and not self.stops:
            parts.append(f"no stop is safe to drive to: {self.note}" if self.note else "no stop is safe to drive to")
        elif self.kind == "coverage":
            cov = self.face_coverage().values()
            short = sum(c["sides"] - c["sides_covered"] for c in cov)
            if short:
                sides = sum(c["sides"] for c in cov)
                parts.append(f"{short} of {sides} sides could not be seen well from a safe place")
        if self.refused:
            parts.append(f"the base refused {len(self.refused)} of {len(self.stops)} stops")
        return "; ".join(parts) or None

    def publish(self, next_index: int | None) -> None:
        """The plan as the screen and Foxglove draw it (key scan_plan; docs/messages.md); ``next_index`` None:
        the scan is over."""
        self._publish({"plan": self.kind, "next_stop": next_index, "active": next_index is not None,
                       "stops": [{"stop": g.goal_id, "x_m": round(g.x_m, 3), "y_m": round(g.y_m, 3),
                                  "yaw_rad": round(g.yaw_rad, 4)} for g in self.stops],
                       "refused": [r["stop"] for r in self.refused], "note": self.note,
                       "targets": [{"id": b.id, "dimensions_m": [float(v) for v in b.dimensions_m],
                                    "T_world_object": np.asarray(b.T_world_object, float).round(5).tolist()}
                                   for b in self.targets],
                       "coverage": self.face_coverage(), "coverage_target": self.coverage.coverage_target,
                       "floor_grid": self._map_words()})
