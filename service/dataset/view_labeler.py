"""One view's labels as the service saves them: each box refined against the view, then labeled.

:class:`ViewLabeler` keeps what refinement carries from one view of a session to the next (the
taught object's own points, kept at the session's first view; each known object's refiner) and
labels the views of *one* session in the order they were taken. The writer thread uses one per
session while it scans; ``labelbot relabel`` uses one to re-derive a saved session's labels from
corrected poses, so both give the same labels for the same inputs.

The taught object is ``obj`` (refined with :func:`~labelbot.service.geometry.refine.refine_for_view`:
the first view keeps the reference points); the other known objects (``others``) are refined
against their own box (:func:`~labelbot.service.geometry.refine.refine_known_for_view`) and
labeled where they are in the image and not hidden (:func:`~labelbot.service.dataset.labeling.label_known`).
"""
from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from labelbot.service.dataset.labeling import label_known, label_view
from labelbot.service.geometry.cuboid import Cuboid
from labelbot.service.geometry.refine import refine_for_view, refine_known_for_view

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import LabeledObject, ViewLabels
    from labelbot.service.geometry.refine import ObjectRefiner, ViewRefinement
    from labelbot.wire.types import RGBDFrame

log = logging.getLogger("labelbot.service")


class ViewLabeler:
    """Refines and labels the views of one session, one after another (one thread)."""

    def __init__(self, refine: bool, margin_m: npt.ArrayLike = (0.03, 0.03, 0.02)) -> None:
        self.refine = bool(refine)
        self.margin_m = tuple(float(v) for v in np.asarray(margin_m, float).reshape(3))
        self._refiner: ObjectRefiner | None = None
        self._known: dict[str, ObjectRefiner] = {}

    def label(self, frame: RGBDFrame, T_world_camera: np.ndarray, obj: LabeledObject | None,
              others: Sequence[LabeledObject] = (), placed_pose: np.ndarray | None = None
              ) -> tuple[ViewLabels, ViewRefinement | None]:
        """The labels of the next view of the session and the taught object's refinement record
        (None with refinement off, or with no taught object: a scan of known objects). A failed
        refinement keeps the box's own (SLAM) pose. ``placed_pose``: the taught object's
        ``T_world_object`` in this view, found already (the final refit's alignment of the views):
        the view is labeled there; the refinement still runs, for its record and for what it
        carries to the next view."""

        refinement = None
        if self.refine and obj is not None:
            try:
                self._refiner, obj, refinement = refine_for_view(self._refiner, obj, frame, T_world_camera)
            except Exception:  # noqa: BLE001 - a failed refinement falls back to the SLAM pose
                log.exception("refinement failed; using the SLAM pose")
        if placed_pose is not None and obj is not None:
            obj = dataclasses.replace(obj, cuboid_world=Cuboid(obj.dimensions_m, np.asarray(placed_pose, float),
                                                               obj.method))
        if not others and obj is not None:
            return label_view([obj], frame, T_world_camera, margin_m=self.margin_m), refinement
        placed = []
        for other in others:
            if self.refine:
                try:
                    refiner, other, _ = refine_known_for_view(self._known.get(other.id), other, frame,
                                                              T_world_camera)
                    self._known[other.id] = refiner
                except Exception:  # noqa: BLE001 - its map pose will do
                    log.debug("refinement of known object %s failed", other.id, exc_info=True)
            placed.append(other)
        return label_known([obj] if obj is not None else [], placed, frame, T_world_camera, margin_m=self.margin_m), refinement
