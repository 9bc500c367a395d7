"""Continuous capture: which frames taken while the base drives between scan stops become views.

``[scan] capture = "continuous"`` keeps the halts (the paper's capture, one view per stop) and adds
views on the way: the base turns slowly (``capture_yaw_rate_degps``; its drives, which hardly blur
a frame, are limited by ``capture_speed_mps``; both sent with each goal) and a frame is taken once
the camera has moved ``capture_every_m`` or turned ``capture_every_deg`` since the last view. A
candidate is posed at its own stamp, interpolated between the SLAM poses before and after it
(translation linear, rotation SLERP:
:func:`labelbot.wire.spatial.interpolate_pose`, used by :class:`~labelbot.drivers.slam.SlamTracker`),
and rejected when

* **out of view**: no target is in the image with at most ``capture_max_truncation`` of its
  projected box cut off (the base drives turn-drive-turn: on a drive the camera looks along the way,
  often past the object). The targets are the taught object in a teaching scan (the known objects
  are labeled in every view taken, but a view is not taken for them alone) and the known objects in
  a scan of known objects;
* **hidden** (``capture_min_visible`` > 0; off by default): a target is in view, but less than
  that fraction of its camera-facing surface is visible in the frame (in the image and not behind a
  nearer depth reading: another object, the person;
  :func:`~labelbot.service.geometry.projection.visibility`, the label's own ``visibility``). It is
  judged with the SLAM pose, before the writer's per-view refinement (a pose a few cm off can put
  the box's samples on the floor in front of it, likely why), and at 0.8 the rule rejected most of
  the in-view frames of paper_workspace's one box (docs/benchmarks.md, "Continuous capture");
* **pose uncertainty**: SLAM was not tracking, its quality is below ``capture_min_quality``, or
  there is no pose on both sides of the stamp within ``[sync] pose_wait_s`` (the nearest pose of a
  moving camera is off by speed × gap, so only an interpolated pose counts);
* **motion**: the base moved faster than the capture limits (with a 25 % allowance) at the stamp;
* **blur**: the frame's sharpness (variance of the Laplacian of its grey image, at a quarter of the
  resolution) is below ``capture_min_sharpness`` × the sharpness of the last frame captured at a
  halt (a still frame of the same scene).

This module is pure policy (no I/O, no threads): :class:`ContinuousCapture` is told the frames,
base states and the halt's reference frame, and answers with :class:`MovingCapture` decisions.
"""
from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from labelbot.service.geometry.cuboid import Cuboid, box_corners
from labelbot.service.geometry.projection import project_box, visibility
from labelbot.wire.spatial import invert_T, rotation_angle_deg
from labelbot.wire.types import BaseState, CameraIntrinsics, RGBDFrame, SlamPose

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject

log = logging.getLogger("labelbot.service")

SPEED_ALLOWANCE = 1.25    # a moving frame is refused above this × the capture speed limits
STILL_MPS, STILL_RADPS = 1e-3, 1e-3   # slower than both: the base stands and its frames are no moving views


@dataclass(frozen=True)
class CaptureSettings:
    """The ``[scan] capture*`` keys (defaults: :class:`~labelbot.service.config.loader.ScanConfig`)."""

    mode: str                 # halts | continuous
    every_m: float            # a moving view every this much camera travel ...
    every_deg: float          # ... or this much camera rotation since the last view
    speed_mps: float          # the base's speed limit while capturing
    yaw_rate_degps: float     # and its turn rate limit
    min_sharpness: float      # a moving frame's sharpness / the last halt frame's
    min_quality: float        # SLAM quality (0..1) a moving frame's pose needs
    max_truncation: float     # an object counts as in view with at most this fraction of its 2D box cut off
    min_visible: float = 0.0  # ... and shown with at least this fraction of its camera-facing surface visible

    @property
    def continuous(self) -> bool:
        return self.mode == "continuous"

    @property
    def yaw_rate_radps(self) -> float:
        return math.radians(self.yaw_rate_degps)


def sharpness(color_rgb: np.ndarray) -> float:
    """Variance of the Laplacian of the grey image at a quarter of the resolution (higher: sharper)."""
    grey = cv2.cvtColor(np.ascontiguousarray(color_rgb), cv2.COLOR_RGB2GRAY)
    small = cv2.resize(grey, (max(grey.shape[1] // 4, 1), max(grey.shape[0] // 4, 1)),
                       interpolation=cv2.INTER_AREA)
    return float(cv2.Laplacian(small, cv2.CV_64F).var())


@dataclass(frozen=True)
class MovingCapture:
    """A frame taken while the base moved, with its interpolated pose and how it was judged."""

    frame: RGBDFrame
    pose: SlamPose
    linear_mps: float
    angular_radps: float
    sharpness_ratio: float | None       # None: no halt frame to compare with yet

    def record(self) -> dict:
        """What the dataset keeps about the capture (dataset.json and labels.json ``capture``)."""
        return {"mode": "moving", "linear_mps": round(self.linear_mps, 4),
                "angular_radps": round(self.angular_radps, 4),
                "sharpness_ratio": None if self.sharpness_ratio is None else round(self.sharpness_ratio, 3)}


@dataclass
class CaptureCounts:
    """Per session: moving frames considered, taken and rejected (by reason)."""

    considered: int = 0
    taken: int = 0
    rejected_blur: int = 0
    rejected_motion: int = 0
    rejected_pose: int = 0
    rejected_out_of_view: int = 0
    rejected_hidden: int = 0
    rejected_color: int = 0         # the camera's compressed color did not decode

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def pose_after_is_due(newest_pose_ns: int, frame_ns: int, now_ns: int, wait_ns: int) -> bool:
    """May a frame be posed now? Yes once SLAM has a pose at or after the frame (so the pose is
    interpolated), or when ``wait_ns`` has passed since the frame (then the nearest pose is used)."""
    return newest_pose_ns >= frame_ns or now_ns - frame_ns >= wait_ns


def undecodable(frame: RGBDFrame) -> str | None:
    """Why the frame's color cannot be read (an MJPEG camera's frame is decoded here, once), or None."""
    try:
        _ = frame.color_rgb
    except ValueError as exc:
        return str(exc)
    return None


def in_view(T_world_camera: np.ndarray, intrinsics: CameraIntrinsics, T_world_object: np.ndarray,
            dimensions_m: np.ndarray, max_truncation: float) -> bool:
    """Is the box in the image, with at most ``max_truncation`` of its projected 2D box cut off?"""
    corners = box_corners(invert_T(np.asarray(T_world_camera, float)) @ np.asarray(T_world_object, float),
                          dimensions_m)
    proj = project_box(corners, intrinsics)
    return proj.box_2d_px is not None and float(proj.truncation) <= max_truncation


def visible_fraction(T_world_camera: np.ndarray, frame: RGBDFrame, T_world_object: np.ndarray,
                     dimensions_m: np.ndarray) -> float:
    """The fraction of the box's camera-facing surface that the frame shows (in the image, not behind
    a nearer depth reading): the label's ``visibility`` for this camera pose."""
    T_camera_object = invert_T(np.asarray(T_world_camera, float)) @ np.asarray(T_world_object, float)
    return visibility(Cuboid(np.asarray(dimensions_m, float), T_camera_object, "default"), frame.depth_mm,
                      frame.intrinsics)


def capture_targets(taught: LabeledObject | None,
                    known: Sequence[LabeledObject]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The boxes ``(T_world_object, dimensions_m)`` a moving view must show one of: the taught object
    in a teaching scan (the known ones are labeled in its views, but no view is taken for them alone),
    every known object in a scan of known objects (``taught`` None)."""
    objects = [taught] if taught is not None else list(known)
    return [(np.asarray(o.T_world_object, float), np.asarray(o.dimensions_m, float)) for o in objects]


@dataclass
class ContinuousCapture:
    """The moving-capture policy of one scan (``reset`` at every session start)."""

    settings: CaptureSettings
    T_camerabase_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    counts: CaptureCounts = field(default_factory=CaptureCounts)
    _last_T: np.ndarray | None = None          # camera-base pose of the last view (halt or moving)
    _reference: float | None = None            # sharpness of the last halt frame
    _examined_ns: int = -1                     # frames up to this stamp have been judged
    _states: deque = field(default_factory=lambda: deque(maxlen=64))

    # the scan's targets (T_world_object, dimensions_m): a moving view must show one of them
    targets: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    def reset(self, targets: list[tuple[np.ndarray, np.ndarray]] | None = None) -> None:
        self.targets = list(targets or [])
        self.counts = CaptureCounts()
        self._last_T, self._reference, self._examined_ns = None, None, -1
        self._states.clear()

    def on_base(self, state: BaseState) -> None:
        self._states.append(state)

    def on_halt_view(self, frame: RGBDFrame, pose: SlamPose) -> None:
        """A view was captured at a halt: the travel counts from here; its sharpness is the reference."""
        self._last_T = np.asarray(pose.T_world_camerabase, float)
        self._reference = sharpness(frame.color_rgb)
        self._examined_ns = max(self._examined_ns, frame.stamp_ns)

    def skip_until(self, stamp_ns: int) -> None:
        """Frames up to ``stamp_ns`` are not candidates (e.g. those of a halt)."""
        self._examined_ns = max(self._examined_ns, stamp_ns)

    def motion_at(self, stamp_ns: int) -> tuple[float, float] | None:
        """The base's ``(linear_mps, angular_radps)`` of the newest state at or before the stamp."""
        best = None
        for s in self._states:
            if s.stamp_ns <= stamp_ns:
                best = s
        return None if best is None else (float(best.linear_mps), float(best.angular_radps))

    def due(self, pose: SlamPose) -> bool:
        """Has the camera moved far enough since the last view?"""
        if self._last_T is None:
            return True
        T = np.asarray(pose.T_world_camerabase, float)
        moved_m = float(np.linalg.norm(T[:3, 3] - self._last_T[:3, 3]))
        turned_deg = rotation_angle_deg(T[:3, :3], self._last_T[:3, :3])
        return moved_m >= self.settings.every_m or turned_deg >= self.settings.every_deg

    def judge(self, frame: RGBDFrame, pose: SlamPose | None, pose_how: str) -> MovingCapture | None:
        """One candidate frame (posed by ``SlamTracker.pose_at``: ``pose_how`` is its reason).
        Returns the capture when it is taken; the counts say why not otherwise."""
        self._examined_ns = max(self._examined_ns, frame.stamp_ns)
        motion = self.motion_at(frame.stamp_ns)
        if motion is None or (abs(motion[0]) < STILL_MPS and abs(motion[1]) < STILL_RADPS):
            return None              # the base stood (starting, settling at a stop): the halt's view is taken there
        if pose is not None and not self.due(pose):
            return None
        self.counts.considered += 1
        if (pose is None or pose_how not in ("interpolated", "exact") or not pose.tracking
                or pose.quality < self.settings.min_quality):
            self.counts.rejected_pose += 1
            return None
        T_wc = np.asarray(pose.T_world_camerabase, float) @ self.T_camerabase_camera
        seen = [(T, d) for T, d in self.targets if in_view(T_wc, frame.intrinsics, T, d, self.settings.max_truncation)]
        if self.targets and not seen:
            self.counts.rejected_out_of_view += 1
            return None
        if self.settings.min_visible > 0 and seen and not any(
                visible_fraction(T_wc, frame, T, d) >= self.settings.min_visible for T, d in seen):
            self.counts.rejected_hidden += 1
            return None
        lin, ang = motion
        if (abs(lin) > self.settings.speed_mps * SPEED_ALLOWANCE
                or abs(ang) > self.settings.yaw_rate_radps * SPEED_ALLOWANCE):
            self.counts.rejected_motion += 1
            return None
        bad = undecodable(frame)
        if bad:
            self.counts.rejected_color += 1
            log.warning("a moving view passed over: %s", bad)
            return None
        ratio = None
        if self._reference is not None and self._reference > 0:
            ratio = sharpness(frame.color_rgb) / self._reference
            if ratio < self.settings.min_sharpness:
                self.counts.rejected_blur += 1
                return None
        self.counts.taken += 1
        self._last_T = np.asarray(pose.T_world_camerabase, float)
        return MovingCapture(frame, pose, lin, ang, ratio)

    def candidates(self, frames: list[RGBDFrame]) -> list[RGBDFrame]:
        """The frames not judged yet, oldest first."""
        return sorted((f for f in frames if f.stamp_ns > self._examined_ns), key=lambda f: f.stamp_ns)
