"""The scan: the stops, the goal in flight, the capture at each halt, and what waits for a write.

:class:`ScanSchedule` carries out the dialog's ``BeginScan``, ``SaveView`` and ``StopBase``. At a
halt it waits for a frame after the halt and a SLAM pose for it (a pending save, retried on every
frame and every loop until its deadline), hands the view to the writer and sends the base on to
the next stop. Events that must not overtake a write still running (the next halt, the end of the
scan) are held until the writer reports.

Threads: only the service's worker thread calls it; the writer's reports reach it through the
inbox (``on_written``).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from labelbot.dialogs import events as ev
from labelbot.drivers.interfaces import Base, Camera
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.capture import MovingCapture, pose_after_is_due, undecodable
from labelbot.service.core.inbox import FrameBuffer, WriteResult
from labelbot.service.core.moving_views import MovingViews, ViewSavedFn
from labelbot.service.core.pacer import Pacer
from labelbot.service.core.scan_route import ScanRoute
from labelbot.service.core.settings import NS, ServiceSettings
from labelbot.service.core.status import StatusBoard
from labelbot.service.core.writer_thread import WriteJob, WriterThread
from labelbot.wire.types import BaseGoal, BaseState, RGBDFrame, SlamPose

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject

log = logging.getLogger("labelbot.service")

@dataclass
class _PendingSave:
    stop_index: int
    after_ns: int
    deadline_ns: int
    requested_ns: int = 0
    last_reason: str = "waiting for a frame after the halt"


@dataclass(frozen=True)
class ScanStart:
    """What a scan begins with: the object taught (None: a scan of known objects), the other known
    objects labeled where seen, the stops after the labeling spot, the stops not to visit (0 = the
    labeling spot: a scan of known objects or a resumed session has none), and, to resume an interrupted
    session, its folder and the stops it has saved. ``route`` (scan_route.py) plans the stops ahead (a coverage
    scan) and scores the views against the targets' faces; None: the fixed ``stops``, nothing scored."""

    obj: LabeledObject | None
    known: tuple[LabeledObject, ...]
    stops: tuple[BaseGoal, ...]
    skip: frozenset[int] = frozenset()
    resume_folder: str | None = None
    saved: tuple[int, ...] = ()
    route: ScanRoute | None = None


class ScanSchedule:
    """One scan after another: where the base goes next and when a view is captured."""

    def __init__(self, settings: ServiceSettings, *, base: Base | None, camera: Camera, frames: FrameBuffer,
                 slam: SlamTracker, writer: WriterThread, board: StatusBoard, post: Callable[[ev.Event], None],
                 clock: Callable[[], int], pacer: Pacer, on_view_saved: ViewSavedFn | None = None) -> None:
        self.settings = settings
        self._base, self._camera, self._frames, self._slam = base, camera, frames, slam
        self._writer, self._board, self._post, self._clock = writer, board, post, clock
        self._pacer, self._on_view_saved = pacer, on_view_saved
        self._session_id: int | None = None      # the open session (None: no scan)
        self._object: LabeledObject | None = None
        self.known: tuple[LabeledObject, ...] = ()   # other known objects, labeled in every view (set by the service)
        self._route = ScanRoute("list", ())     # the open scan's stops and faces seen
        self._next_stop = 0
        self._goal_sent: int | None = None
        self._pending_save: _PendingSave | None = None
        self._base_state: BaseState | None = None
        self._writes_pending = 0
        self._held: list[ev.Event] = []
        self._holding = False               # an event waits for a write (cleared once it is handled)
        self._interrupted_goal: int | None = None    # what a pause (StopBase in a scan) interrupted: re-done on resume
        self._cancelled_goals: set[int] = set()    # stops a pause cancelled: their "canceled" is not a refusal
        self._interrupted_save: int | None = None
        self.views_failed: list[str] = []   # this session's failed saves (reasons)
        self._saved_stops: list[int] = []    # the stops whose view is saved
        self._skip: set[int] = set()         # stops not to visit (a resumed session has them)
        self._known_scan = False             # the open session scans known objects (no stop 0, no object taught)
        self.last_session: dict | None = None   # the summary of the last finished session
        # per scan stop: the base's settle (still -> halted) and halted -> capture, s (the next goal goes out at the capture)
        self.halt_timings: list[dict[str, float]] = []
        # [scan] capture = "continuous": views on the way between stops (service/core/capture.py)
        self._moving = MovingViews(settings.capture, settings.T_camerabase_camera, frames=frames, slam=slam,
                                   board=board, clock=clock, max_skew_s=settings.sync.max_skew_s,
                                   pose_wait_s=settings.sync.pose_wait_s, on_view_saved=on_view_saved)

    def _now_s(self) -> float:
        return self._clock() / NS

    # --- inputs --------------------------------------------------------------------------------
    def on_base(self, state: BaseState) -> None:
        was_halted = self._base_state is not None and self._base_state.halted
        self._base_state = state
        self._moving.on_base(state)
        goal = self._goal_sent
        if state.goal_status == "canceled" and state.goal_id in self._cancelled_goals:
            return      # our own cancel (a pause), possibly reported after the resume sent that stop again
        if goal is not None and state.goal_id == goal and state.goal_status in ("aborted", "canceled"):
            self._refused(goal, state)     # the base said no (Nav2: aborted): on to the next stop
            return
        done_at_once = state.goal_status == "succeeded" and state.goal_id == goal    # where it already stood
        if goal is None or not state.halted or (was_halted and not done_at_once) or state.goal_id not in (None, goal):
            return
        self._goal_sent = None
        self._pacer.goal_reached(goal)
        self._post_after_writes(ev.Halted(stamp_s=state.stamp_ns / NS, stop_index=goal))

    def poll(self) -> None:
        """A new frame or a loop of the worker: try the pending save, if any."""
        if self._pending_save is not None:
            self._try_save()
        elif self._goal_sent is not None and self._session_id is not None and self.settings.capture.continuous:
            for view in self._moving.take():
                self._save_moving(view)

    def on_written(self, result: WriteResult) -> None:
        self._writes_pending -= 1
        if self._moving.is_mine(result):
            self._moving.written(result, self._progress)
        elif result.view_id is None:
            self._board.last_error = result.reason
            self.views_failed.append(result.reason or f"stop {result.stop_index}: the view was not saved")
            self._post(ev.SaveFailed(stamp_s=self._now_s(), reason=result.reason or "the view was not saved"))
        else:
            self._board.views_saved.append(result.view_id)
            self._saved_stops.append(result.stop_index)
            if self._session_id is not None:
                self._writer.progress(self.summary())
            if self._on_view_saved is not None:
                self._on_view_saved(result.view_id, {"stop_index": result.stop_index,
                                                     "stamp_ns": result.frame_stamp_ns})
            self._post(ev.ViewSaved(stamp_s=result.frame_stamp_ns / NS, view_id=result.view_id))
        if self._writes_pending == 0:
            held, self._held = self._held, []
            for event in held:
                self._post(event)

    def written_handled(self) -> None:
        """A writer's report is fully handled: if nothing is held any more, the hold ends."""
        if not self._held and self._holding:
            self._holding = False
            self._pacer.hold(False)

    # --- actions -------------------------------------------------------------------------------
    def begin(self, start: ScanStart) -> None:
        """The one way a scan starts (a taught object, the known objects, an interrupted session): the
        session opens (a failure stops the dialog with the reason), the plan is set and the first view is
        taken at the labeling spot, or the base drives to the first stop not yet saved."""
        assert self._session_id is None, "a scan starts when no session is open (carry_on resumes one)"
        frame = self._frames.latest()
        intr = frame.intrinsics if frame is not None else self._camera.intrinsics
        try:
            self._session_id, self._board.session_dir = self._writer.open_session(
                intr, start.obj, start.known, session_id=start.resume_folder)
        except Exception as exc:  # noqa: BLE001 - e.g. a full disk: the dialog stops with the reason
            reason = f"cannot {'resume' if start.resume_folder else 'start'} the session: {exc}"
            log.info(reason)      # the dialog says it (one line), the status keeps it
            self._board.last_error = reason
            self._post(ev.RemoteAbort(stamp_s=self._now_s(), reason=reason))
            return
        self._object, self.known = start.obj, start.known
        self._route = start.route or ScanRoute("list", (), start.stops)
        self._known_scan = start.obj is None
        self._board.views_saved, self.views_failed = [], []
        self._saved_stops = list(start.saved)
        self._skip = set(start.skip)
        self._interrupted_goal = self._interrupted_save = None
        self._cancelled_goals = set()
        self._next_stop = 0
        self._moving.reset(start.obj, start.known)
        self._writer.progress(self.summary())
        if 0 in self._skip:
            self._advance()
        else:   # the labeling location is the first stop (as in the paper); the base is already halted there
            self._post(ev.Halted(stamp_s=self._now_s(), stop_index=0))

    def save_view(self, a: ev.SaveView) -> None:
        now = self._clock()
        since = now
        if self._base_state is not None and self._base_state.halted and self._base_state.halted_since_ns is not None:
            since = max(self._base_state.halted_since_ns, 0)
        self._pending_save = _PendingSave(stop_index=a.stop_index, after_ns=since,
                                          deadline_ns=now + int(self.settings.scan.save_timeout_s * NS), requested_ns=now)
        self._try_save()

    def stop_base(self) -> None:
        """Cancels the goal in flight and any pending save (a pause: both are re-done on resume)."""
        if self._session_id is not None:
            if self._goal_sent is not None:
                self._interrupted_goal = self._goal_sent
            if self._pending_save is not None:
                self._interrupted_save = self._pending_save.stop_index
        if self._goal_sent is not None:
            self._pacer.goal_cancelled()
            self._cancelled_goals.add(self._goal_sent)
        self._goal_sent = self._pending_save = None
        if self._base is not None:
            self._base.cancel()

    def finish(self) -> None:
        """The session is over: its writer closes after the views still being written."""
        if self._session_id is not None:
            self.last_session = self.summary()
            self._writer.close_session(self.last_session)
            self._route.publish(None)
            self._session_id = None
            self._object = None
        self._interrupted_goal = self._interrupted_save = None
        self._held.clear()

    @property
    def in_session(self) -> bool:
        return self._session_id is not None

    @property
    def session_dir(self) -> str | None:
        """The open (or last) session's folder."""
        return self._board.session_dir

    def summary(self) -> dict:
        """The open (or last) session's scan: views planned, saved and lost, and why."""
        stops = self._route.stops
        refused = len(self._route.refused)
        planned = len(stops) - refused + (0 if self._known_scan else 1)   # + the labeling spot
        saved = len(self._saved_stops)      # a resumed session counts the views it had
        return {"session": self._board.session_dir, "known_objects_scan": self._known_scan,
                "views_planned": planned, "views_saved": saved,
                "views_lost": planned - saved, "reached_end": self._next_stop > len(stops),
                "failures": list(self.views_failed), "saved_stops": list(self._saved_stops),
                "stops": [[g.x_m, g.y_m, g.yaw_rad] for g in stops], "finished": False,
                **self._moving.summary(), **self._route.summary()}

    # --- a pause and the resume ------------------------------------------------------------------
    def carry_on(self) -> None:
        """After a pause: re-send the goal that was in flight, or take again the capture that was
        pending at the halt. Nothing else: a view is only ever taken at a planned halt."""
        goal, self._interrupted_goal = self._interrupted_goal, None
        save, self._interrupted_save = self._interrupted_save, None
        if goal is not None and self._base is not None:
            stop = self._route.stops[goal - 1]
            log.info("resuming the scan: driving to stop %d again", goal)
            self._goal_sent = goal
            self._pacer.goal_sent(goal)
            self._base.send_goal(self._goal(goal, stop))
        elif save is not None:
            log.info("resuming the scan: capturing stop %d again", save)
            now = self._clock()      # the base still stands at the stop: a frame taken after the resume
            self._pending_save = _PendingSave(stop_index=save, after_ns=now, requested_ns=now,
                                              deadline_ns=now + int(self.settings.scan.save_timeout_s * NS))
            self._try_save()

    # --- the capture -----------------------------------------------------------------------------
    def _try_save(self) -> None:
        p = self._pending_save
        assert p is not None
        wait_ns = int(self.settings.sync.pose_wait_s * NS)
        for frame in self._frames.first_after(p.after_ns):
            latest = self._slam.latest
            if latest is not None and not pose_after_is_due(latest.stamp_ns, frame.stamp_ns, self._clock(), wait_ns):
                # a pose after the frame is on its way (SLAM latency): interpolate rather than take
                # the nearest one; this also makes the capture independent of when it is asked for
                p.last_reason = "waiting for a SLAM pose after the frame"
                break               # (the deadline below still applies: SLAM may be lost)
            pose, why = self._slam.pose_at(frame.stamp_ns, self.settings.sync.max_skew_s)
            if pose is None:
                p.last_reason = why
                continue
            bad = undecodable(frame)
            if bad:
                p.last_reason = bad
                log.warning("stop %d: %s; the next frame is taken", p.stop_index, bad)
                continue
            self._pending_save = None
            if p.stop_index > 0:       # stop 0 is the labeling spot: the robot was standing anyway
                self.halt_timings.append({"settle_s": (p.requested_ns - p.after_ns) / NS,
                                          "capture_s": (self._clock() - p.requested_ns) / NS})
            self._moving.on_halt_view(frame, pose)
            self._save(p.stop_index, frame, pose)
            return
        if self._clock() > p.deadline_ns:
            self._pending_save = None
            reason = f"stop {p.stop_index}: no time-consistent color, depth and pose ({p.last_reason})"
            self._board.last_error = reason
            self.views_failed.append(reason)
            log.warning(reason)
            self._post(ev.SaveFailed(stamp_s=self._now_s(), reason=reason))
            self._advance()

    def _save(self, stop_index: int, frame: RGBDFrame, pose: SlamPose) -> None:
        """Color, depth and pose are captured: the view is written on the writer thread while the
        robot drives on to the next stop (the view enters the index only once complete)."""
        assert self._session_id is not None and (self._object is not None or self._known_scan), \
            "a save outside a scan"
        self._writes_pending += 1
        self._writer.write(WriteJob(self._session_id, stop_index, frame, pose, self._object, self.known))
        self._route.view_taken(stop_index, frame, pose.T_world_camerabase @ self.settings.T_camerabase_camera)
        self._advance()

    def _advance(self) -> None:
        """After a stop: drive to the next one, or tell the dialog the scan is over."""
        self._next_stop += 1
        while self._next_stop in self._skip:     # a resumed session: stops it has already
            self._next_stop += 1
        if self._base is not None:
            self._route.plan_ahead(self._next_stop)     # a coverage scan: the stops ahead, from here, again
        self._route.publish(self._next_stop)
        stops = self._route.stops
        if self._next_stop > len(stops) or self._base is None:
            self._post_after_writes(ev.ScanFinished(stamp_s=self._now_s(), note=self._route.finish_note()))
            return
        goal = stops[self._next_stop - 1]
        goal = self._goal(self._next_stop, goal)
        self._goal_sent = goal.goal_id
        self._pacer.goal_sent(goal.goal_id)
        self._base.send_goal(goal)

    def _refused(self, goal_id: int, state: BaseState) -> None:
        self._goal_sent = None
        self._pacer.goal_cancelled()
        self._route.refuse(self._route.stops[goal_id - 1], str(state.goal_status), state.goal_reason)
        self._progress()
        self._advance()

    def _post_after_writes(self, event: ev.Event) -> None:
        if self._writes_pending:
            if not self._holding:
                self._holding = True
                self._pacer.hold(True)
            self._held.append(event)
        else:
            self._post(event)

    # --- continuous capture (service/core/capture.py) -----------------------------------------
    def _goal(self, goal_id: int, stop: BaseGoal) -> BaseGoal:
        """The goal for a stop; while capturing on the way, with the capture's speed limits."""
        c = self.settings.capture
        if not c.continuous:
            return BaseGoal(goal_id, stop.x_m, stop.y_m, stop.yaw_rad)
        return BaseGoal(goal_id, stop.x_m, stop.y_m, stop.yaw_rad, max_speed_mps=c.speed_mps,
                        max_yaw_rate_radps=c.yaw_rate_radps)

    def _save_moving(self, c: MovingCapture) -> None:
        assert self._session_id is not None and self._goal_sent is not None
        self._writes_pending += 1
        self._writer.write(WriteJob(self._session_id, self._goal_sent, c.frame, c.pose, self._object, self.known,
                                    capture=c.record()))

    def _progress(self) -> None:
        if self._session_id is not None:
            self._writer.progress(self.summary())
