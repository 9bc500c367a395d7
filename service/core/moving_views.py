"""``[scan] capture = "continuous"``: the views a scan takes while the base drives between its stops.

:class:`MovingViews` runs the policy of ``capture.py`` on the frames that arrive while a goal is in
flight, hands the frames it takes to the writer and counts the writer's reports. The halts' views are
the scan's own (``scan.py``); a moving view is never told to the dialog.

Threads: only the service's worker thread calls it (through :class:`~labelbot.service.core.scan.ScanSchedule`).
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.capture import (
    CaptureSettings,
    ContinuousCapture,
    MovingCapture,
    capture_targets,
    pose_after_is_due,
)
from labelbot.service.core.inbox import FrameBuffer, WriteResult
from labelbot.service.core.settings import NS
from labelbot.service.core.status import StatusBoard
from labelbot.wire.types import BaseState, RGBDFrame, SlamPose

if TYPE_CHECKING:
    import numpy as np

    from labelbot.service.dataset.labeling import LabeledObject

log = logging.getLogger("labelbot.service")

ViewSavedFn = Callable[[str, dict], None]


class MovingViews:
    """The continuous capture of one scan after another."""

    def __init__(self, capture: CaptureSettings, T_camerabase_camera: np.ndarray, *, frames: FrameBuffer,
                 slam: SlamTracker, board: StatusBoard, clock: Callable[[], int], max_skew_s: float,
                 pose_wait_s: float, on_view_saved: ViewSavedFn | None = None) -> None:
        self.settings = capture
        self._policy = ContinuousCapture(capture, T_camerabase_camera)
        self._frames, self._slam, self._board, self._clock = frames, slam, board, clock
        self._max_skew_s, self._pose_wait_s = max_skew_s, pose_wait_s
        self._on_view_saved = on_view_saved
        self._writes: set[int] = set()    # frame stamps of moving views being written
        self.saved = 0                    # this session's moving views saved

    def reset(self, taught: LabeledObject | None, known: tuple[LabeledObject, ...]) -> None:
        """A new scan: its targets (the taught object, else the known ones); nothing counted yet."""
        self._policy.reset(capture_targets(taught, known))
        self._writes.clear()
        self.saved = 0

    def on_base(self, state: BaseState) -> None:
        self._policy.on_base(state)

    def on_halt_view(self, frame: RGBDFrame, pose: SlamPose) -> None:
        """A halt's view was captured: the reference for blur, and the next moving view's start."""
        self._policy.on_halt_view(frame, pose)

    def take(self) -> list[MovingCapture]:
        """While the base drives to the next stop: judge the frames not judged yet, oldest first; a frame
        waits for a SLAM pose after it (so its pose is interpolated, not the nearest). Returns the frames
        taken, for the writer (each counted as being written)."""
        wait_ns = int(self._pose_wait_s * NS)
        taken: list[MovingCapture] = []
        for frame in self._policy.candidates(self._frames.first_after(0)):
            latest = self._slam.latest
            if latest is None or not pose_after_is_due(latest.stamp_ns, frame.stamp_ns, self._clock(), wait_ns):
                break
            # between the SLAM poses around the frame, up to pose_wait_s away (a 10 Hz SLAM brackets a
            # frame with poses up to 0.1 s apart; the policy takes interpolated poses only)
            pose, how = self._slam.pose_at(frame.stamp_ns, max(self._max_skew_s, self._pose_wait_s))
            view = self._policy.judge(frame, pose, how)
            if view is not None:
                self._writes.add(view.frame.stamp_ns)
                taken.append(view)
        return taken

    def is_mine(self, result: WriteResult) -> bool:
        """Is this writer's report of a moving view?"""
        return result.frame_stamp_ns in self._writes

    def written(self, result: WriteResult, progress: Callable[[], None]) -> None:
        """A moving view's report: counted (then ``progress`` runs), never told to the dialog (it waits
        for its halts' views)."""
        self._writes.discard(result.frame_stamp_ns)
        if result.view_id is None:
            log.info("a moving view was not saved: %s", result.reason)
            return
        self.saved += 1
        self._board.views_saved.append(result.view_id)
        progress()
        if self._on_view_saved is not None:
            self._on_view_saved(result.view_id, {"stop_index": result.stop_index, "stamp_ns": result.frame_stamp_ns,
                                                 "capture": "moving"})

    def summary(self) -> dict:
        out: dict = {"capture": self.settings.mode}
        if self.settings.continuous:
            out["views_moving"] = self.saved
            out["moving_frames"] = self._policy.counts.to_json()
        return out
