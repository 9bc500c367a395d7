"""What a scan begins with: the dialog's ``BeginScan`` (the taught object), ``BeginKnownScan`` (the known
objects) and ``ctl resume`` (an interrupted session) each become one :class:`~labelbot.service.core.scan.ScanStart`
for the scan's one start path.

Threads: ``begin_scan`` and ``begin_known_scan`` run on the service's worker thread; ``resume_interrupted``
on remote control's (it only plans the resume and posts the dialog's event; the worker starts it).
"""
from __future__ import annotations

import dataclasses
import logging
import pathlib
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs.machine import Dialog
from labelbot.drivers.interfaces import Base
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.floor_map import FloorMap
from labelbot.service.core.known_objects import KnownObjects
from labelbot.service.core.placement import Placement
from labelbot.service.core.recovery import resumable
from labelbot.service.core.scan import ScanSchedule, ScanStart
from labelbot.service.core.scan_plan import KnownScanSettings, plan_around, plan_known
from labelbot.service.core.scan_route import CoveragePlanner, PlannerInputs, ScanRoute
from labelbot.service.core.settings import ServiceSettings, coverage_settings
from labelbot.service.dataset.session import load_session
from labelbot.service.planning.faces import Box, as_box
from labelbot.wire.types import BaseGoal, CameraIntrinsics

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject

log = logging.getLogger("labelbot.service")


class ScanStarts:
    """Plans each kind of scan start and hands it to the scan."""

    def __init__(self, settings: ServiceSettings, *, scan: ScanSchedule, placement: Placement, known: KnownObjects,
                 dialog: Dialog, slam: SlamTracker, base: Base | None, post_remote: Callable[[ev.Event], None],
                 now_s: Callable[[], float], known_changed: Callable[[], None], floor: FloorMap,
                 intrinsics: Callable[[], CameraIntrinsics], publish_plan: Callable[[dict], None],
                 table: list[LabeledObject] | None = None) -> None:
        self.settings = settings
        self._table = table if table is not None else []   # the objects accepted by touch (touch_teaching.py)
        self._scan, self._placement, self._known, self._dialog = scan, placement, known, dialog
        self._slam, self._base = slam, base
        self._post_remote, self._now_s, self._known_changed = post_remote, now_s, known_changed
        self._floor, self._publish_plan = floor, publish_plan
        self._planner_inputs = PlannerInputs(floor, slam, settings.T_camerabase_camera, intrinsics,
                                             coverage_settings(settings))
        self.interrupted: list[dict] = []          # repaired at start-up (recovery.py)
        self._resume: ScanStart | None = None      # ctl resume: the interrupted session's rest

    def _abort(self, reason: str) -> None:
        self._post_remote(ev.RemoteAbort(stamp_s=self._now_s(), reason=reason))

    def begin_scan(self, a: ev.BeginScan) -> None:
        """The dialog's BeginScan: resume an interrupted session (ctl resume), carry on after a pause, or
        scan the object just taught (it joins the object map; the other known objects are labeled too)."""
        resume, self._resume = self._resume, None
        if resume is not None and self._dialog.state == "scan" and not self._scan.in_session:
            self._scan.begin(resume)
            return
        if self._scan.in_session:          # after a pause: carry on where the scan was
            self._scan.carry_on()
            return
        obj = self._table[0] if self._table else self._placement.object
        if obj is None:
            self._dialog.post(ev.SaveFailed(stamp_s=self._now_s(), reason="no accepted box to scan"))
            return
        self._known.failed = None
        self._placement.object = obj
        obj = self._placement.object = self._known.teach(obj, replace=self._replace_id())
        # the rest of the table joins the map too: every view labels them as it labels the known objects
        rest = [self._known.teach(o) for o in self._table[1:]]
        self._scan.begin(ScanStart(obj, self._known.others(obj.id), (), route=self._teaching_route([obj, *rest])))
        if self._scan.in_session and self._known.failed:
            log.warning(self._known.failed)
            self._known.failed = None
        self._known.session_opened(obj.id, self._scan.session_dir)
        self._known_changed()

    def _stops_around(self, objects: list[LabeledObject]) -> tuple[BaseGoal, ...]:
        """The stops on a circle around the objects' middle, wide enough to keep the scan's radius to
        the farthest of them."""
        s = self.settings
        centres = np.array([o.T_world_object[:3, 3] for o in objects])
        middle = centres.mean(axis=0)
        spread = float(np.max(np.linalg.norm((centres - middle)[:, :2], axis=1))) if len(objects) > 1 else 0.0
        return plan_around(middle, objects[0].T_world_camera_at_label[:3, 3], s.scan.count, s.scan.radius_m + spread)

    def begin_known_scan(self, a: ev.BeginKnownScan) -> None:
        """A scan of known objects (``a.objects``, all for none): stops planned around them from the
        robot's SLAM pose, clear of every known footprint; a new session teaching no object."""
        if self._scan.in_session:      # after a pause: carry on
            self._scan.carry_on()
            return
        try:
            chosen = self._known.chosen(tuple(a.objects))
        except KeyError as exc:
            self._abort(f"no known object {exc}")
            return
        if self._base is None:
            self._abort("a scan of known objects drives the base, and this robot has none ([base] driver)")
            return
        pose = self._slam.latest
        if pose is None:
            self._abort("no SLAM pose to plan the scan from")
            return
        T_wc = pose.T_world_camerabase @ self.settings.T_camerabase_camera
        forward = T_wc[:3, 2]            # the optical axis, on the floor
        robot = (float(T_wc[0, 3]), float(T_wc[1, 3]), float(np.arctan2(forward[1], forward[0])))
        known = self._known.others(None)
        route = self._known_route(chosen, known, robot)
        if not route.stops:
            self._abort(f"no stop for the scan of {', '.join(o.id for o in chosen)}: {route.note or 'none is safe'}")
            return
        log.info("scan of known objects %s: %d stops (%s plan)", ", ".join(o.id for o in chosen), len(route.stops),
                 route.kind)
        self._known.failed = None
        self._scan.begin(ScanStart(None, known, tuple(route.stops), skip=frozenset({0}), route=route))

    # --- the routes -------------------------------------------------------------------------------------
    def _route(self, kind: str, targets: list[Box], stops: tuple[BaseGoal, ...] = (),
               planner: CoveragePlanner | None = None) -> ScanRoute:
        settings = (planner.inputs if planner is not None else self._planner_inputs).settings
        return ScanRoute(kind, targets, stops, planner, settings, self._publish_plan, self._floor.describe)

    def _coverage_planner(self, targets: list[Box], occluders: list[Box]) -> CoveragePlanner:
        """The coverage plan over every target's faces, the view budget once per target."""
        inputs = self._planner_inputs
        if len(targets) > 1:
            budget = min(inputs.settings.views_max * len(targets), 64)
            inputs = dataclasses.replace(inputs, settings=dataclasses.replace(inputs.settings, views_max=budget))
        return CoveragePlanner(inputs, targets, occluders)

    def _teaching_route(self, objects: list[LabeledObject]) -> ScanRoute:
        """The taught objects' route (one, or a table of them accepted by touch): the plan of ``[scan] plan``;
        a coverage plan is made now (the screen shows it while the labeling spot's view is taken) and again
        after that view."""
        s, kind = self.settings, self.settings.scan.plan_kind
        targets = [as_box(o) for o in objects]
        if kind == "circle":
            return self._route(kind, targets, self._stops_around(objects))
        if kind == "list":
            return self._route(kind, targets, s.stops)
        ids = {o.id for o in objects}
        others = [as_box(o) for o in self._known.others(objects[0].id) if o.id not in ids]
        planner = self._coverage_planner(targets, [*targets, *others])
        route = self._route(kind, targets, (), planner)
        route.plan_ahead(1)
        route.publish(0)
        return route

    def _known_route(self, chosen: tuple[LabeledObject, ...], known: tuple[LabeledObject, ...],
                     robot: tuple[float, float, float]) -> ScanRoute:
        """Stops around the chosen known objects, all at once: the coverage plan over all their faces (the view
        budget once per object), or ``known_count`` per object on circles clear of the known footprints."""
        targets = [as_box(o) for o in chosen]
        scan = self.settings.scan
        if scan.plan_kind == "coverage":
            planner = self._coverage_planner(targets, [as_box(o) for o in known])
            route = self._route("coverage", targets, (), planner)
            route.plan_ahead(1)
            return route
        area = scan.area_m
        plan = plan_known(chosen, known, robot, KnownScanSettings(
            scan.known_count, scan.radius_m, scan.clearance_m,
            (area[0], area[1], area[2], area[3]) if len(area) == 4 else None))
        route = self._route(scan.plan_kind, targets, tuple(s.goal for s in plan))
        if not plan:
            route.note = "no stop around the chosen objects is clear of the known ones"
        return route

    def _replace_id(self) -> str | None:
        """The known object the person chose to replace (same name, fist at the clash prompt), if any."""
        if not self._dialog.replace_known:
            return None
        same = self._known.map.named(self._placement.object.name) if self._placement.object else []
        return same[0].id if same else None

    def resume_interrupted(self) -> dict:
        """``ctl resume``: scan the stops the most recent interrupted session lacks, with its saved
        object (its box in the world: valid only while the SLAM map is the one it was labeled in).
        Raises ValueError with the reason when there is nothing to resume. Remote control's thread."""
        if self._dialog.state != "idle":
            raise ValueError(f"the dialog is busy (state {self._dialog.state}); resume starts from idle")
        candidates = [e for e in self.interrupted if resumable(e)]
        if not candidates:
            raise ValueError("no interrupted session with stops left to scan")
        entry = candidates[-1]                       # the most recent (session ids start with the time)
        folder = pathlib.Path(entry["session"])
        session = load_session(folder)
        if not session.objects:
            raise ValueError(f"{folder} holds no object to scan")
        taught = session.taught
        if taught is None:
            raise ValueError(f"{folder.name} was a scan of known objects: start a new one with `labelbot ctl scan`")
        stops = tuple(BaseGoal(k + 1, float(x), float(y), float(yaw)) for k, (x, y, yaw) in enumerate(entry["stops"]))
        saved = tuple(k for k in range(len(stops) + 1) if k not in entry["missing_stops"])
        # the labeling spot is where the person stood, not a stop to drive to
        self._resume = ScanStart(taught, (), stops, skip=frozenset(saved) | {0}, resume_folder=folder.name,
                                 saved=saved, route=self._route("list", [as_box(taught)], stops))
        self._post_remote(ev.RemoteResume(stamp_s=self._now_s()))
        self.interrupted = [e for e in self.interrupted if e is not entry]
        missing = [k for k in entry["missing_stops"] if k > 0]
        return {"session": str(folder), "object": taught.name, "stops": missing,
                "message": f"resuming {folder.name}: stops {', '.join(str(k) for k in missing)}"}
