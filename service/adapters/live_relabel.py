"""Live relabeling: a corrected SLAM trajectory arrives, the finished sessions are relabeled.

The service subscribes to the ``slam_trajectory`` key (``nav_msgs/msg/Path`` of ``PoseStamped``,
as a bridge delivers RTAB-Map's optimized path). Each message is handed to one background thread
(only the newest waits; an older one not yet started is dropped): for every session under the
dataset root whose views the trajectory covers, it computes the corrected poses, and when one of
them moves a view's camera by more than ``[relabel] min_move_m`` or turns it by more than
``min_turn_deg`` it relabels the session (refinement as ``[geometry] refine``) as a new revision;
a teaching session is then refit from its relabeled views as at the scan's end (``[geometry]
final_refit``: the box and each view's alignment, another revision).
A session a writer has open (its ``.lock`` held: the running scan) is skipped and taken up with
the next trajectory, so the running session is never blocked or touched.

Threads: the bus's callback thread only stores the message; the ``labelbot-relabel`` thread does
everything else; :meth:`LiveRelabel.wait_idle` and :meth:`status` may be called from any thread.
"""
from __future__ import annotations

import logging
import pathlib
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import zenoh

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.dataset.final_refit import refit_session
from labelbot.service.dataset.relabel import corrections_from_trajectory, relabel_session, write_relabeled
from labelbot.service.dataset.revisions import REWRITES
from labelbot.service.dataset.session import load_session, lock_session, unlock_session
from labelbot.wire.messages import MessageError
from labelbot.wire.ros_msgs import path_from_cdr

if TYPE_CHECKING:
    from labelbot.service.config.sections import Config
    from labelbot.service.core.settings import ServiceSettings
    from labelbot.service.dataset.trajectory import Trajectory
    from labelbot.wire.bus import Bus, Received

log = logging.getLogger("labelbot.service")


@dataclass(frozen=True)
class LiveRelabelSettings:
    dataset_root: pathlib.Path
    T_camerabase_camera: np.ndarray
    frame: str = "camerabase"
    min_move_m: float = 0.01
    min_turn_deg: float = 0.5
    refine: bool = True
    margin_m: tuple[float, ...] = (0.03, 0.03, 0.02)
    final_refit: bool = True        # with refine: a relabeled teaching session is refit again (a revision)


def settings_for(cfg: Config, service: ServiceSettings) -> LiveRelabelSettings:
    """From ``[relabel]`` and the service's settings (camera mount, dataset root, refinement, margins)."""
    r = cfg.relabel
    return LiveRelabelSettings(pathlib.Path(service.dataset_root), np.asarray(service.T_camerabase_camera, float),
                               r.frame, r.min_move_m, r.min_turn_deg, service.geometry.refine,
                               tuple(service.geometry.margin_m), service.geometry.final_refit)


@dataclass
class SessionOutcome:
    """What one trajectory did to one session."""

    session: str
    relabeled: bool
    why: str
    revision: int | None = None
    largest_move_m: float = 0.0
    largest_turn_deg: float = 0.0
    outside: list[str] = field(default_factory=list)


class LiveRelabel:
    """The background relabeler of one service (``start`` subscribes, ``stop`` ends it)."""

    def __init__(self, bus: Bus, settings: LiveRelabelSettings) -> None:
        self.bus = bus
        self.settings = settings
        self._cond = threading.Condition()
        self._pending: Trajectory | None = None
        self._received = 0          # trajectories received
        self._handled = 0           # trajectories handled (the newest one dropped older ones)
        self._busy = False
        self._stop = False
        self.outcomes: list[SessionOutcome] = []     # of the last trajectory handled
        self._thread = threading.Thread(target=self._run, name="labelbot-relabel", daemon=True)
        self._sub: zenoh.Subscriber[None] | None = None

    def start(self) -> LiveRelabel:
        def decode(received: Received) -> Trajectory:     # imports on the first message: the start costs nothing
            from labelbot.service.dataset.trajectory import Trajectory, TrajectoryError  # lazy: the start costs nothing
            try:
                _, _, stamps, poses = path_from_cdr(bytes(received.payload))
                return Trajectory.from_poses(stamps, poses, "the corrected trajectory")
            except (ValueError, TrajectoryError) as exc:
                raise MessageError(str(exc)) from None
        self._thread.start()
        self._sub = self.bus.subscribe("slam_trajectory", self.offer, decode)
        return self

    def offer(self, traj: Trajectory) -> None:
        """A corrected trajectory (from the bus, or handed over directly)."""
        with self._cond:
            self._pending = traj
            self._received += 1
            self._cond.notify_all()

    def stop(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001 - the session may be closing already
                pass
            self._sub = None
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()

    def wait_idle(self, received: int, timeout_s: float) -> bool:
        """Waits until at least ``received`` trajectories arrived and all of them were handled."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._received < received or self._busy or self._pending is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
            return True

    def status(self) -> dict:
        with self._cond:
            return {"received": self._received, "handled": self._handled, "busy": self._busy,
                    "relabeled": [o.session for o in self.outcomes if o.relabeled]}

    # --- the relabel thread ----------------------------------------------------------------
    def _run(self) -> None:
        while True:
            with self._cond:
                while self._pending is None and not self._stop:
                    self._cond.wait()
                if self._stop:
                    return
                traj, self._pending, self._busy = self._pending, None, True
            assert traj is not None
            try:
                outcomes = self.relabel_all(traj)
            except Exception:  # noqa: BLE001 - a bad session must not end live relabeling
                log.exception("relabeling from the corrected trajectory failed")
                outcomes = []
            with self._cond:
                self.outcomes = outcomes
                self._handled += 1
                self._busy = False
                self._cond.notify_all()

    def relabel_all(self, traj: Trajectory) -> list[SessionOutcome]:
        """Every session under the dataset root the trajectory covers (see the module's doc)."""
        root = self.settings.dataset_root
        if not root.is_dir():
            return []
        out = []
        for folder in sorted(p for p in root.iterdir() if (p / "dataset.json").is_file()):
            with self._cond:
                if self._stop:
                    break
            try:
                with REWRITES:       # not while the dataset's completion rewrites a session
                    outcome = self.relabel_one(folder, traj)
            except DatasetError as exc:
                outcome = SessionOutcome(folder.name, False, f"skipped: {exc}")
            if outcome is not None:
                out.append(outcome)
                log.info("corrected trajectory: %s %s", outcome.session, outcome.why)
        return out

    def relabel_one(self, folder: pathlib.Path, traj: Trajectory) -> SessionOutcome | None:
        s = self.settings
        try:            # a session a writer has open is the running scan: leave it for the next trajectory
            unlock_session(folder, lock_session(folder))
        except DatasetError:
            return SessionOutcome(folder.name, False, "skipped: a writer has it open")
        session = load_session(folder)
        fix = corrections_from_trajectory(session, traj, s.T_camerabase_camera, s.frame)
        if not fix.poses:
            return None     # the trajectory does not cover this session
        moved, turned = fix.largest_move(session)
        if moved <= s.min_move_m and turned <= s.min_turn_deg:
            return SessionOutcome(folder.name, False, f"left as is: views move at most {moved * 100:.1f} cm, "
                                  f"{turned:.2f} deg", None, moved, turned, fix.outside)
        relabeled = relabel_session(session, fix.poses, fix.boxes, views=set(fix.poses), refine=s.refine,
                                    margin_m=s.margin_m)
        span = traj.span_ns or (0, 0)
        rev = write_relabeled(relabeled, f"live: corrected trajectory ({len(traj)} poses, "
                                         f"{span[0] / 1e9:.3f}..{span[1] / 1e9:.3f} s, frame {s.frame})")
        refit = ""
        if s.refine and s.final_refit and session.taught is not None:
            # the views were refined again from their new poses: the box refit and the views aligned
            # once more, as at the scan's end (its own revision; a failure leaves the relabel)
            try:
                result = refit_session(folder, s.refine, s.margin_m)
                if result is not None:
                    refit = f"; refit as revision {result.revision.number}"
            except Exception as exc:  # noqa: BLE001 - the relabel stands, as the writer's refit failure leaves the scan's
                log.exception("the refit of %s after the corrected trajectory failed", folder.name)
                refit = f"; not refit: {exc}"
        return SessionOutcome(folder.name, True, f"relabeled as revision {rev.number}: views moved up to "
                              f"{moved * 100:.1f} cm, {turned:.2f} deg; {len(fix.outside)} outside{refit}",
                              rev.number, moved, turned, fix.outside)
