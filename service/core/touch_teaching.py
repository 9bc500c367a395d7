"""One touch per object, the service's side: the proposal computed off the worker thread, the box shown,
the table of objects accepted for one scan (docs/dialog.md, "One touch"; the geometry in
``service/geometry/proposal.py``).

The dialog's ``ProposeBox`` names the touched point. The proposal is made from a frame in which the
person's hand has left it (the first frame after the touch whose right hand is ``clear_m`` away from
the touched pixel, or, after ``wait_s``, the newest frame with both hands and forearms left out of it),
once per object, on this module's own thread: the camera and the worker thread go on. Its result comes
back through the inbox (kind ``"proposed"``) and becomes the dialog's ``ProposalMade``. An accepted
proposal is a :class:`~labelbot.service.dataset.labeling.LabeledObject` like a six-point box (its six
points are the box's own corners, so every later step, relabel included, reads it the same way) and
joins the table; one scan then labels every object on it.

Threads: the worker thread calls everything but ``_run`` (this module's thread, which only computes
and puts the result in the inbox). A lockstep simulation's clock stands still while the geometry runs
(``Pacer.hold``): the proposal's CPU time (this thread's) is measured and reported instead (``Proposed.cpu_s``).
"""
from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from labelbot.dialogs import events as ev
from labelbot.drivers.slam import SlamTracker
from labelbot.service.core.inbox import FrameBuffer
from labelbot.service.core.pacer import Pacer
from labelbot.service.core.settings import NS, ServiceSettings
from labelbot.service.dataset.labeling import LabeledObject
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.lens import pixel_rays, project_points
from labelbot.service.geometry.masks import mask_polygon
from labelbot.service.geometry.projection import project_box
from labelbot.service.geometry.proposal import Proposal, propose_box
from labelbot.wire.types import CameraIntrinsics, HandsObservation, RGBDFrame

log = logging.getLogger("labelbot.service")

CLEAR_M = 0.15          # the right hand's landmarks at least this far (at the touched depth) from the touched pixel
WAIT_S = 1.5            # ... else, this long after the touch, the newest frame with the hands left out
HAND_MARGIN_M = 0.04    # the hands left out with this margin, the forearms this wide and long
FOREARM_M = (0.09, 0.30)


@dataclass(frozen=True)
class ProposalJob:
    frame: RGBDFrame
    point_m: np.ndarray                  # the touched point, camera frame (the robot stands still while teaching)
    T_world_camera: np.ndarray
    up_camera: np.ndarray | None
    ignore: np.ndarray | None            # (H, W) bool: the person's hands and forearms
    hand_clear: bool


@dataclass(frozen=True)
class Proposed:
    """The proposal's thread's answer (an inbox message)."""

    job: ProposalJob
    proposal: Proposal
    cpu_s: float
    stamp_ns: int = 0


class TouchTeaching:
    """The touch's proposal and the table of objects accepted for the scan."""

    def __init__(self, settings: ServiceSettings, frames: FrameBuffer, slam: SlamTracker,
                 put: Callable[[Proposed], None], pacer: Pacer, now_s: Callable[[], float],
                 placement_object: Callable[[], LabeledObject | None], label: Callable[[], tuple[str, str, str]],
                 up_camera: Callable[[np.ndarray], np.ndarray | None]) -> None:
        self.settings = settings
        self._up_camera = up_camera          # gravity in the camera frame ([camera] up_from), from its pose
        self._frames, self._slam, self._put, self._pacer, self._now_s = frames, slam, put, pacer, now_s
        self._placement_object, self._label = placement_object, label
        self._hands: deque[HandsObservation] = deque(maxlen=60)
        self._request: tuple[np.ndarray, int] | None = None     # (point, stamp_ns) waiting for a clear frame
        self._running = False
        self._jobs: queue.Queue[ProposalJob | CameraIntrinsics | None] = queue.Queue()
        self._warm: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self.shown: dict[str, Any] | None = None     # what the screen draws (status "proposal")
        self.proposal: LabeledObject | None = None   # the proposed object, until accepted or rejected
        self.table: list[LabeledObject] = []
        self.last_cpu_s: float | None = None

    # --- the dialog's actions (worker thread) ------------------------------------------------------
    def request(self, a: ev.ProposeBox) -> None:
        newest = self._frames.latest()
        self._request = (np.asarray(a.point_m, float), newest.stamp_ns if newest is not None else 0)
        self.shown, self.proposal = None, None
        self.poll()

    def accept(self, a: ev.AcceptObject) -> None:
        obj = self.proposal if self.proposal is not None else self._placement_object()
        if obj is None:
            log.warning("an object was accepted but there is no box for it")
            return
        self.table.append(obj)
        self.proposal, self.shown = None, None
        log.info("on the table: %s", ", ".join(o.name for o in self.table))

    def reject(self, a: ev.RejectProposal) -> None:
        self._request, self.proposal, self.shown = None, None, None

    def next_object(self, a: ev.NextObject) -> None:
        self._request, self.proposal, self.shown = None, None, None

    def undo(self, a: ev.UndoObject) -> None:
        if self.table:
            log.info("taken back from the table: %s", self.table.pop().name)

    def clear(self) -> None:
        """The session is over (done or aborted)."""
        self._request, self.proposal, self.shown = None, None, None
        self.table.clear()

    def on_hands(self, obs: HandsObservation) -> None:
        self._hands.append(obs)

    # --- the frame, the job, the answer ------------------------------------------------------------
    def poll(self) -> None:
        """Starts the proposal once a frame shows the touched object without the hand on it."""
        if self._request is None or self._running:
            return
        point, since_ns = self._request
        job = self._job(point, since_ns)
        if job is None:
            return
        self._request, self._running = None, True
        self._pacer.hold(True)
        self._start()
        self._jobs.put(job)

    def _job(self, point: np.ndarray, since_ns: int) -> ProposalJob | None:

        late = self._now_s() - since_ns / NS >= WAIT_S
        for frame in self._frames.newest_first():
            if frame.stamp_ns < since_ns:
                break
            px = project_points(point[None, :], frame.intrinsics)[0]
            obs = self._hands_at(frame.stamp_ns)
            clear = obs is None or _hand_clear(obs, px, float(point[2]), frame)
            if not (clear or late):
                continue
            pose, _ = self._slam.pose_at(frame.stamp_ns, self.settings.sync.max_skew_s)
            if pose is None:
                continue
            T_wc = pose.T_world_camerabase @ self.settings.T_camerabase_camera
            ignore = None if obs is None else hands_mask(obs, frame, float(point[2]))
            return ProposalJob(frame, point, T_wc, self._up_camera(T_wc), ignore, clear)
        return None

    def _hands_at(self, stamp_ns: int) -> HandsObservation | None:
        skew = int(self.settings.sync.max_skew_s * NS)
        best = min(self._hands, key=lambda o: abs(o.stamp_ns - stamp_ns), default=None)
        return best if best is not None and abs(best.stamp_ns - stamp_ns) <= skew else None

    def warm(self, frame: RGBDFrame) -> None:
        """Once per camera, on this module's thread: the rays of every pixel (lens.pixel_rays, ~0.7 s for
        1280x720) so that the first proposal does not pay for them."""
        if self._warm is None or self._warm != (frame.intrinsics.width, frame.intrinsics.height):
            self._warm = (frame.intrinsics.width, frame.intrinsics.height)
            self._start()
            self._jobs.put(frame.intrinsics)

    def _start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="labelbot-proposal", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            if isinstance(job, CameraIntrinsics):
                pixel_rays(job)
                continue
            t0 = time.thread_time()
            try:
                f = job.frame
                res = propose_box(f.color_rgb, f.depth_mm, f.intrinsics, job.point_m, up=job.up_camera,
                                  ignore=job.ignore)
            except Exception as exc:  # noqa: BLE001 - a bad frame must not stop teaching: the corners remain
                log.exception("the proposal failed")
                res = Proposal(False, f"the proposal failed ({type(exc).__name__}: {exc})")
            self._put(Proposed(job, res, time.thread_time() - t0))

    def on_result(self, p: Proposed) -> ev.ProposalMade:
        """The proposal's thread answered (worker thread): kept, shown, and the dialog's event."""
        self._running = False
        self._pacer.hold(False)
        self.last_cpu_s = p.cpu_s
        res = p.proposal
        log.info("proposal (%.0f ms of CPU, hand %s): %s", 1000 * p.cpu_s, "clear" if p.job.hand_clear else
                 "left out", f"{np.round(res.cuboid.dimensions_m, 3)} m, confidence {res.confidence:.2f}"
                 if res.ok and res.cuboid is not None else res.reason)
        now = self._now_s()
        if not res.ok or res.cuboid is None:
            return ev.ProposalMade(stamp_s=now, ok=False, reason=res.reason)
        self.proposal = proposed_object(res, p.job, self._label())
        self.shown = shown_proposal(res, p.job.frame, p.cpu_s, self._label()[0])
        d = res.cuboid.dimensions_m
        return ev.ProposalMade(stamp_s=now, ok=True, dimensions_m=(float(d[0]), float(d[1]), float(d[2])),
                               confidence=float(res.confidence))

    def close(self) -> None:
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout=5)


def _hand_clear(obs: HandsObservation, touch_px: np.ndarray, z_m: float, frame: RGBDFrame) -> bool:
    """Is the right hand (if seen) ``CLEAR_M`` away from the touched pixel?"""
    hand = obs.hand("right")
    if hand is None or not np.all(np.isfinite(touch_px)):
        return True
    f = 0.5 * (frame.intrinsics.fx + frame.intrinsics.fy)
    d = np.linalg.norm(np.asarray(hand.landmarks_px, float) - touch_px, axis=1)
    return float(d.min()) > f * CLEAR_M / max(z_m, 0.1)


def hands_mask(obs: HandsObservation, frame: RGBDFrame, z_m: float) -> np.ndarray:
    """(H, W) bool: the person's hands (their landmarks' hull, grown) and forearms (from the wrist,
    away from the fingers), at the touched depth's scale: left out of the proposal's depth."""

    intr = frame.intrinsics
    mask = np.zeros((intr.height, intr.width), np.uint8)
    px_per_m = 0.5 * (intr.fx + intr.fy) / max(z_m, 0.1)
    grow = max(2, int(HAND_MARGIN_M * px_per_m))
    for hand in obs.hands:
        lm = np.asarray(hand.landmarks_px, float)
        if not np.all(np.isfinite(lm)):
            continue
        cv2.fillConvexPoly(mask, cv2.convexHull(np.round(lm).astype(np.int32)), 1)
        wrist, knuckle = lm[0], lm[9]
        away = wrist - knuckle
        n = float(np.linalg.norm(away))
        if n > 1e-6:
            end = wrist + away / n * FOREARM_M[1] * px_per_m
            cv2.line(mask, tuple(int(v) for v in np.round(wrist)), tuple(int(v) for v in np.round(end)), 1,
                     max(1, int(FOREARM_M[0] * px_per_m)))
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * grow + 1, 2 * grow + 1))
    return cv2.dilate(mask, k).astype(bool)


def box_feature_points(corners_cam: np.ndarray) -> dict[str, np.ndarray]:
    """The six feature points a person would show on a box (camera frame): P1, P2 the top corners of
    the face nearest the camera (left to right), P0 below P1, P3 behind P2, Aux1 and Aux2 at a third
    and two thirds of P1 -> P2. The default fit of these is the box itself."""
    c = np.asarray(corners_cam, float)
    faces = [(0, 1), (1, 2), (2, 3), (3, 0)]              # bottom edges of the four side faces
    near = min(faces, key=lambda e: float(np.linalg.norm((c[e[0]] + c[e[1]]) / 2.0)))
    a, b = near
    if c[a][0] > c[b][0]:
        a, b = b, a
    adjacent = {0: (1, 3), 1: (0, 2), 2: (1, 3), 3: (2, 0)}        # bottom corners, docs/conventions.md
    behind = next(k for k in adjacent[b] if k != a)
    p1, p2 = c[a + 4], c[b + 4]
    return {"P0": c[a].copy(), "P1": p1.copy(), "P2": p2.copy(), "P3": c[behind + 4].copy(),
            "Aux1": p1 + (p2 - p1) / 3.0, "Aux2": p1 + 2.0 * (p2 - p1) / 3.0}


def proposed_object(res: Proposal, job: ProposalJob, label: tuple[str, str, str]) -> LabeledObject:
    """The accepted proposal as the object a scan labels (as a six-point box would be)."""

    assert res.cuboid is not None
    name, owner, place = label
    cub_cam = res.cuboid
    world = Cuboid(cub_cam.dimensions_m, job.T_world_camera @ cub_cam.T_frame_object, "default")
    return LabeledObject(id=name, name=name, owner=owner, place=place, cuboid_world=world, method="default",
                         feature_points_camera=box_feature_points(cub_cam.corners()),
                         T_world_camera_at_label=job.T_world_camera,
                         details={"taught_by": "touch", "touch_point_m": job.point_m.tolist(),
                                  "proposal": {"confidence": round(float(res.confidence), 3),
                                               "box_2d_px": res.box_2d_px, "mask_pixels": res.mask_pixels,
                                               **{k: v for k, v in res.details.items()
                                                  if isinstance(v, (int, float, str, bool, list))}},
                                  "stamp_ns_at_label": int(job.frame.stamp_ns),
                                  "cuboid_camera_at_label": {"dimensions_m": cub_cam.dimensions_m.tolist(),
                                                             "T_camera_object": cub_cam.T_frame_object.tolist()}})


def shown_proposal(res: Proposal, frame: RGBDFrame, cpu_s: float, name: str = "object") -> dict[str, Any]:
    """What the robot's screen draws over the live image (status ``proposal``): the question, the box in the
    camera frame (``box_camera``, as the fitted box's), its edges and 2D box, the mask's outline (pixels)."""

    assert res.cuboid is not None
    proj = project_box(res.cuboid.corners(), frame.intrinsics)
    poly = mask_polygon(res.mask) if res.mask is not None else None
    return {"name": name, "question": f"Is this the {name}?",
            "box_camera": {"dimensions_m": res.cuboid.dimensions_m.tolist(),
                           "T_camera_object": res.cuboid.T_frame_object.tolist()},
            "edges_px": [[[round(a[0], 1), round(a[1], 1)], [round(b[0], 1), round(b[1], 1)]] for a, b in proj.edges_px],
            "box_2d_px": [round(float(v), 1) for v in (res.box_2d_px or [])],
            "mask_polygon_px": [] if poly is None else np.round(poly, 1).tolist(),
            "dimensions_m": [round(float(v), 3) for v in res.cuboid.dimensions_m],
            "confidence": round(float(res.confidence), 3), "frame_stamp_ns": int(frame.stamp_ns),
            "image_size": [frame.intrinsics.width, frame.intrinsics.height], "cpu_ms": round(1000 * cpu_s, 1)}
