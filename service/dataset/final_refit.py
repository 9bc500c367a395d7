"""The scan's last step: the taught box refit from every saved view, and the session relabeled with it.

:func:`~labelbot.service.dataset.fused_box.fused_final_box` refits the box from the points of every
view whose pose the refinement confirmed (the far sides are seen now), and moves a small object's
faces to its colour outlines; :func:`refit_session` then relabels every view of the session with that
box through the one relabel core (:func:`~labelbot.service.dataset.relabel.relabel_session`: the
same per-view refinement, projection, visibility and masks as the writer) and writes the new labels
as one revision (:mod:`~labelbot.service.dataset.revisions`), so ``labelbot relabel SESSION --undo``
gives back the labels of the scan. The service's writer thread calls it when a teaching session's
scan ends, before it closes the session (``[geometry] final_refit``); nothing runs while the robot
waits.
"""
from __future__ import annotations

import pathlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.fused_box import fused_final_box
from labelbot.service.dataset.relabel import ObjectBox, read_details, relabel_session, write_relabeled
from labelbot.service.dataset.revisions import Revision
from labelbot.service.dataset.session import DatasetError, load_session

REASON = "final refit: the box from every saved view"


@dataclass(frozen=True)
class RefitResult:
    """What the refit changed: the box's dimensions before and after, the views whose points made
    it, and the revision that keeps the scan's labels."""

    object_id: str
    dimensions_before_m: tuple[float, float, float]
    dimensions_after_m: tuple[float, float, float]
    views_used: tuple[str, ...]
    revision: Revision


def refit_session(session_dir: str | pathlib.Path, refine: bool, margin_m: npt.ArrayLike = (0.03, 0.03, 0.02),
                  lock_held: bool = False) -> RefitResult | None:
    """Refits the session's taught object from every view and relabels the session with it (one
    revision). None when there is nothing to refit: a scan of known objects, or no view. Raises
    DatasetError when the session cannot be read or written; the labels are then unchanged.
    ``lock_held``: the caller is the session's own open writer."""

    session = load_session(pathlib.Path(session_dir))
    taught = session.taught
    if taught is None or not session.views:
        return None
    final = fused_final_box(session, taught.id)
    if not final.view_ids:
        raise DatasetError(f"{session.path}: no view shows {taught.id} at a trusted pose; nothing to refit from")
    box = ObjectBox(final.T_world_object_for(taught.T_world_object), np.asarray(final.dimensions_m, float))
    # the views whose points made the refit are labeled where the alignment put the box in each
    # (their own labels' pose, moved by their offset); the others are refined again with the new box
    relabeled = relabel_session(session, boxes={taught.id: box}, refine=refine, margin_m=margin_m,
                                placed=final.final_poses())
    details = relabeled.details.get(taught.id) or read_details(session, taught.id) or {"id": taught.id}
    details["final_refit"] = {
        "views": list(final.view_ids), "skipped": dict(final.skipped),
        "dimensions_before_m": np.round(np.asarray(taught.dimensions_m, float), 5).tolist(),
        "dimensions_m": np.round(np.asarray(final.dimensions_m, float), 5).tolist(),
        "T_object_final": np.round(np.asarray(final.T_object_final, float), 6).tolist(),
        "snap": final.box.snap.to_json(), "outline": final.outline is not None,
        "alignment": None if final.box.alignment is None else final.box.alignment.to_json(final.view_ids),
    }
    relabeled.details[taught.id] = details
    revision = write_relabeled(relabeled, REASON, lock_held=lock_held)
    b, a = np.asarray(taught.dimensions_m, float), np.asarray(final.dimensions_m, float)
    before, after = (float(b[0]), float(b[1]), float(b[2])), (float(a[0]), float(a[1]), float(a[2]))
    return RefitResult(taught.id, before, after, tuple(final.view_ids), revision)
