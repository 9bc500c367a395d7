"""The writer thread: refines the box per view, labels and writes each view, publishes its preview.

Views are written on their own thread while the robot drives on to the next stop. The worker
hands over work as typed, frozen jobs (:class:`OpenSession`, :class:`WriteJob`,
:class:`CloseSession`), executed one after another in the order given; the writer reports each
view back through the inbox as a :class:`~labelbot.service.core.inbox.WriteResult`.

Threads: the public methods are called by the worker thread (``close`` by the thread that stops
the service, after the worker has ended); everything they hand over runs on the writer thread.
The open :class:`~labelbot.service.dataset.session.SessionWriter` and the session's
:class:`~labelbot.service.dataset.view_labeler.ViewLabeler` (refinement state: the object's own
points, kept at the first view of a session) live only on the writer thread; the labeler starts
afresh when a job names a new session.
"""
from __future__ import annotations

import concurrent.futures
import logging
import pathlib
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from labelbot.service.core.completion import DatasetCompletion
from labelbot.service.core.inbox import Inbox, WriteResult
from labelbot.service.core.settings import ServiceSettings
from labelbot.service.dataset.atomic import DatasetError, atomic_write_json
from labelbot.service.dataset.final_refit import refit_session
from labelbot.service.dataset.preview import draw_preview
from labelbot.service.dataset.session import SessionWriter
from labelbot.service.dataset.view_labeler import ViewLabeler
from labelbot.wire.types import CameraIntrinsics, RGBDFrame, SlamPose

if TYPE_CHECKING:
    import numpy as np

    from labelbot.service.dataset.labeling import LabeledObject, ViewLabels

log = logging.getLogger("labelbot.service")

SCAN_FILE = "scan.json"   # in a session folder: the scan's stops, the stops saved, finished or not


@dataclass(frozen=True)
class OpenSession:
    """From now on views go to ``writer`` (a session numbered ``session_id``)."""

    session_id: int
    writer: SessionWriter


@dataclass(frozen=True)
class WriteJob:
    """One view to write: color, depth and pose captured at scan stop ``stop_index``."""

    session_id: int
    stop_index: int
    frame: RGBDFrame
    pose: SlamPose
    obj: LabeledObject | None                 # the object taught (None: a scan of known objects)
    others: tuple[LabeledObject, ...] = ()    # the other known objects, labeled where seen
    capture: dict | None = None               # a view taken while moving: how (capture.MovingCapture.record)


@dataclass(frozen=True)
class CloseSession:
    """The session is over: close its writer once the views before this job are written; a
    ``summary`` of the scan (views planned, saved, lost) goes to the session's ``scan.json``."""

    summary: dict | None = None


@dataclass(frozen=True)
class Progress:
    """The scan so far (``summary``): written to the session's ``scan.json`` in order with the
    views, so a session a crash interrupted says which stops it still lacks."""

    summary: dict


Job = OpenSession | WriteJob | CloseSession | Progress


def _warm_up() -> None:
    try:
        import open3d  # lazy: start-up cost (Open3D, loaded once before the first view)  # noqa: F401 - for its side effect
    except Exception:  # noqa: BLE001 - the first refinement reports it when it needs it
        log.debug("open3d could not be imported in advance", exc_info=True)


class WriterThread:
    """The writer thread and what only it touches (the open session, the refiner)."""

    def __init__(self, settings: ServiceSettings, inbox: Inbox, publish: Callable[[str, Any], None]) -> None:
        self.settings = settings
        self._inbox = inbox
        self._publish = publish
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="labelbot-writer")
        self._next_session_id = 0           # worker thread
        # writer thread only
        self._session: SessionWriter | None = None
        self._session_id: int | None = None
        self._labeler: ViewLabeler | None = None   # refines and labels the open session's views
        self._refined_session: int | None = None
        # the dataset follows the object map on a thread of its own (never at a halt): a pass after
        # every session closes, and when the map changes
        self.completion: DatasetCompletion | None = None
        if settings.dataset.complete:
            self.completion = DatasetCompletion(settings.dataset_root, settings.robot, settings.dataset.map).start()
        if settings.geometry.refine:
            # open3d takes ~1 CPU-s to import: pay it when the service starts, on the writer thread
            # before any job, not in the first session's first save
            self._pool.submit(_warm_up)

    # --- worker thread ---------------------------------------------------------------------
    def open_session(self, intrinsics: CameraIntrinsics, obj: LabeledObject | None,
                     others: tuple[LabeledObject, ...] = (), session_id: str | None = None) -> tuple[int, str]:
        """A new session for ``obj`` (None: a scan of the known ``others``, teaching none): returns its
        id and folder. The SessionWriter is made here, on the calling thread (so the folder exists and
        is known at once), and then handed over."""

        root = pathlib.Path(self.settings.dataset_root)
        before = set(root.iterdir()) if root.is_dir() else set()
        try:
            objects = [obj, *others] if obj is not None else list(others)
            session = SessionWriter(root, intrinsics, objects, session_id=session_id, teaches=obj is not None,
                                    robot=self.settings.robot, map_id=self.settings.dataset.map)
        except Exception:
            # no partial output: a session folder this call made (e.g. before the disk was full) goes
            for made in (set(root.iterdir()) if root.is_dir() else set()) - before:
                views = made / "views"
                if made.is_dir() and not (views.is_dir() and any(views.iterdir())):
                    shutil.rmtree(made, ignore_errors=True)
            raise
        session.scene_cloud = self.settings.dataset.scene_cloud
        session.masks = self.settings.dataset.masks
        self._next_session_id += 1
        self._hand_over(OpenSession(self._next_session_id, session))
        return self._next_session_id, str(session.path)

    def write(self, job: WriteJob) -> None:
        self._hand_over(job)

    def progress(self, summary: dict) -> None:
        self._hand_over(Progress(summary))

    def close_session(self, summary: dict | None = None) -> None:
        self._hand_over(CloseSession(summary))

    def close(self) -> None:
        """Writes what was handed over, closes the open session and ends the writer thread."""
        self._hand_over(CloseSession())
        self._pool.shutdown(wait=True)
        if self.completion is not None:
            self.completion.stop()

    def _hand_over(self, job: Job) -> None:
        self._pool.submit(self._run, job)

    # --- writer thread ---------------------------------------------------------------------
    def _run(self, job: Job) -> None:
        if isinstance(job, WriteJob):
            self._write_view(job)
        elif isinstance(job, OpenSession):
            self._session, self._session_id = job.writer, job.session_id
        elif isinstance(job, Progress):
            if self._session is not None:
                self._write_summary(self._session, job.summary)
        else:
            session, self._session, self._session_id = self._session, None, None
            if session is not None:
                if job.summary is not None:
                    self._write_summary(session, dict(job.summary, finished=True))
                if self.settings.geometry.refine and self.settings.geometry.final_refit:
                    self._final_refit(session)
                try:
                    session.close()
                except Exception:  # noqa: BLE001 - reported; the service goes on
                    log.exception("closing the session failed")
                if self.completion is not None:     # the other sessions learn of its object
                    self.completion.request()

    def _final_refit(self, session: SessionWriter) -> None:
        """The taught box refit from every saved view, the session relabeled with it (a revision);
        a failure leaves the scan's labels as they are."""
        try:
            result = refit_session(session.path, self.settings.geometry.refine, self.settings.geometry.margin_m, lock_held=True)
        except Exception:  # noqa: BLE001 - the scan's labels stand
            log.exception("the final refit of %s failed; its labels are the scan's", session.path.name)
            return
        if result is not None:
            log.info("final refit of %s from %d views: %s -> %s m (revision %d)", result.object_id,
                     len(result.views_used), " x ".join(f"{v:.3f}" for v in result.dimensions_before_m),
                     " x ".join(f"{v:.3f}" for v in result.dimensions_after_m), result.revision.number)

    @staticmethod
    def _write_summary(session: SessionWriter, summary: dict) -> None:
        try:
            atomic_write_json(session.path / SCAN_FILE, summary)
        except Exception as exc:  # noqa: BLE001 - reported; the views are what counts
            log.warning("could not write the scan summary of %s: %s", session.path, exc)

    def _write_view(self, job: WriteJob) -> None:
        """Refine the box, label and write the view, then report to the worker."""
        try:
            if self._session is None or job.session_id != self._session_id:
                raise RuntimeError(f"session {job.session_id} is not open")
            view_id = self._label_and_write(job, self._session)
        except Exception as exc:  # noqa: BLE001 - a failed save is reported, the scan goes on
            if isinstance(exc, (OSError, DatasetError)):   # e.g. a full disk: the dialog and status say it
                log.info("saving the view at stop %d failed: %s", job.stop_index, exc)
            else:
                log.exception("saving the view at stop %d failed", job.stop_index)
            self._inbox.put("written", WriteResult(job.stop_index, None, job.frame.stamp_ns,
                                                   f"stop {job.stop_index}: {exc}"))
            return
        self._inbox.put("written", WriteResult(job.stop_index, view_id, job.frame.stamp_ns))

    def _label_and_write(self, job: WriteJob, writer: SessionWriter) -> str:
        frame, obj, stop_index = job.frame, job.obj, job.stop_index
        T_world_camera = job.pose.T_world_camerabase @ self.settings.T_camerabase_camera
        if self._labeler is None or job.session_id != self._refined_session:   # a new object
            self._labeler = ViewLabeler(self.settings.geometry.refine, self.settings.geometry.margin_m)
            self._refined_session = job.session_id
        labels, refinement = self._labeler.label(frame, T_world_camera, obj, job.others)
        view_id = writer.write_view(frame, T_world_camera, labels, capture=job.capture)
        log.info("saved view %s at stop %d (%s)", view_id, stop_index,
                 ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in writer.last_timings.items()))
        if refinement is not None:
            log.info("view %s box pose: %s%s (correction %.1f cm %.2f deg, fitness %s, rmse %s)", view_id,
                     refinement.used, f" ({refinement.reason})" if refinement.reason else "",
                     refinement.correction_m * 100, refinement.correction_deg, refinement.fitness,
                     refinement.rmse_m)
            try:
                assert obj is not None, "only the taught object has a refinement record"
                oid = writer.objects[0].id if getattr(writer, "objects", None) else obj.id
                writer.record_refinement(oid, view_id, refinement.to_json(), T_world_camera)
            except Exception:  # noqa: BLE001 - the record is extra; the view is saved
                log.exception("could not record the refinement of view %s", view_id)
        self._publish_preview(frame, labels, writer.last_preview)
        return view_id

    def _publish_preview(self, frame: RGBDFrame, labels: ViewLabels, drawn: np.ndarray | None) -> None:
        """The preview the session writer drew for preview.jpg (drawn once per view), else drawn here."""
        try:
            if drawn is None:
                drawn = draw_preview(frame.color_rgb, labels)
            self._publish("preview", (frame.stamp_ns, drawn))
        except Exception:  # noqa: BLE001 - a preview must never stop a scan
            log.exception("preview failed")
