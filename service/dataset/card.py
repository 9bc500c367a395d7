"""A card for every dataset: what is in it, as numbers (``DatasetCard``) and as a Markdown page with figures.

``gather`` reads a session or a merged dataset root (``export.root.merge_root``) once, view by view:
per object the views it is labeled in, its sessions, where the camera was around it (azimuth and
elevation in the object's frame, distance), its visibility and truncation, its box; per session its
robot, map, date, views, views lost, revisions and what its ``scan.json`` says; the split when an
export made one. ``write_card`` writes ``DATASET_CARD.md``, ``card.json`` (the same numbers) and the
figures (``card/*.png``, card_figures.py). An object counts in a view when its label has a 2D box
(it is in the image) and ``visibility`` at least ``min_visibility`` (an export's own threshold; 0 for
``labelbot dataset``), so an export's card counts exactly what the export wrote.
"""
from __future__ import annotations

import json
import math
import pathlib
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from labelbot.service.dataset.atomic import atomic_write_json, atomic_write_text
from labelbot.service.dataset.card_figures import draw_figures
from labelbot.service.dataset.card_markdown import render_markdown
from labelbot.service.dataset.export.common import class_names
from labelbot.service.dataset.progress import progress
from labelbot.service.dataset.revisions import list_revisions
from labelbot.service.dataset.session import Session, SessionView, load_session
from labelbot.wire.spatial import invert_T

if TYPE_CHECKING:
    from labelbot.service.dataset.export.common import ExportOptions
    from labelbot.service.dataset.export.split import SplitPlan

__all__ = ["CARD_FILE", "DatasetCard", "ObjectStats", "SessionStats", "gather", "render_markdown", "write_card"]

CARD_FILE = "DATASET_CARD.md"
FIGURES = "figures"
SCAN_FILE = "scan.json"


@dataclass
class ObjectStats:
    """One object over the dataset: the views it counts in and where they saw it from."""

    id: str
    name: str
    dimensions_m: list[float]
    views: int = 0
    sessions: list[str] = field(default_factory=list)
    splits: dict[str, int] = field(default_factory=dict)
    azimuth_deg: list[float] = field(default_factory=list)
    elevation_deg: list[float] = field(default_factory=list)
    distance_m: list[float] = field(default_factory=list)
    visibility: list[float] = field(default_factory=list)
    truncation: list[float] = field(default_factory=list)
    sample_views: list[str] = field(default_factory=list)       # view names in order, for the contact sheet
    view_splits: list[str | None] = field(default_factory=list)  # the split of each of those views

    def summary(self) -> dict[str, Any]:
        def med(a: list[float]) -> float | None:
            return round(float(np.median(a)), 3) if a else None
        return {"id": self.id, "name": self.name, "views": self.views, "sessions": len(self.sessions),
                "splits": self.splits, "dimensions_m": self.dimensions_m, "median_distance_m": med(self.distance_m),
                "median_visibility": med(self.visibility), "median_truncation": med(self.truncation),
                "azimuth_coverage_deg": azimuth_coverage(self.azimuth_deg)}


@dataclass
class SessionStats:
    """One session: whose, when, how many views, what was lost and rewritten, what its scan says."""

    id: str
    robot: str
    map: str
    created: str
    taught: str | None
    views: int
    views_lost: int | None
    revisions: list[dict[str, Any]]
    scan: dict[str, Any] | None
    splits: list[str] = field(default_factory=list)


@dataclass
class DatasetCard:
    """Everything the card shows (``to_json``: card.json)."""

    title: str
    source: str
    views: int
    instances: int
    min_visibility: float
    objects: list[ObjectStats]
    sessions: list[SessionStats]
    classes: list[str]
    split: dict[str, Any] | None = None
    figures: dict[str, str] = field(default_factory=dict)      # what -> file relative to the card

    def to_json(self) -> dict[str, Any]:
        return {"format": "labelbot-dataset-card", "version": 1, "title": self.title, "source": self.source,
                "views": self.views, "instances": self.instances, "min_visibility": self.min_visibility,
                "classes": self.classes, "objects": [asdict(o) for o in self.objects],
                "sessions": [asdict(s) for s in self.sessions], "split": self.split, "figures": self.figures}


def azimuth_coverage(azimuths_deg: list[float], bin_deg: float = 30.0) -> float:
    """Degrees of the full turn around the object seen by some view (in bins of ``bin_deg``)."""
    if not azimuths_deg:
        return 0.0
    bins = {int((a % 360.0) // bin_deg) for a in azimuths_deg}
    return len(bins) * bin_deg


def viewpoint(T_camera_object: np.ndarray) -> tuple[float, float, float]:
    """(azimuth deg, elevation deg, distance m) of the camera in the object's frame (x length, z up)."""
    p = invert_T(np.asarray(T_camera_object, float))[:3, 3]
    return (math.degrees(math.atan2(p[1], p[0])), math.degrees(math.atan2(p[2], math.hypot(p[0], p[1]))),
            float(np.linalg.norm(p)))


def _session_of(session: Session, view: SessionView) -> tuple[str, pathlib.Path]:
    sid = str(getattr(view, "session_id", "") or session.session_id)
    return sid, view.session_path


def _read_scan(folder: pathlib.Path) -> dict[str, Any] | None:
    try:
        data = json.loads((folder / SCAN_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _session_stats(sid: str, folder: pathlib.Path, views: int, splits: set[str]) -> SessionStats:
    s = load_session(folder)
    scan = _read_scan(folder)
    try:
        revisions = [{"number": r.number, "reason": r.reason, "at": r.at} for r in list_revisions(folder)]
    except Exception as exc:  # noqa: BLE001 - a damaged revision is shown, not fatal to the card
        revisions = [{"number": None, "reason": f"unreadable: {exc}", "at": ""}]
    lost = scan.get("views_lost") if scan else None
    return SessionStats(sid, str(s.index.get("robot", "")), str(s.index.get("map", "")), s.created,
                        None if s.taught is None else s.taught.id, views,
                        int(lost) if isinstance(lost, int) else None, revisions, scan, sorted(splits))


def _count_view(stats: dict[str, ObjectStats], labels: dict, name: str, sid: str, split: str | None,
                min_visibility: float) -> int:
    n = 0
    for entry in labels.get("objects", []):
        box = entry.get("box_2d_px")
        o = stats.get(entry.get("id", ""))
        if o is None or box is None or float(entry.get("visibility", 0.0)) < min_visibility:
            continue
        n += 1
        o.views += 1
        if sid not in o.sessions:
            o.sessions.append(sid)
        if split is not None:
            o.splits[split] = o.splits.get(split, 0) + 1
        if "T_camera_object" in entry:
            az, el, d = viewpoint(np.asarray(entry["T_camera_object"], float))
            o.azimuth_deg.append(round(az, 2))
            o.elevation_deg.append(round(el, 2))
            o.distance_m.append(round(d, 4))
        o.visibility.append(round(float(entry.get("visibility", 0.0)), 4))
        o.truncation.append(round(float(entry.get("truncation", 0.0)), 4))
        o.sample_views.append(name)
        o.view_splits.append(split)
    return n


def gather(session: Session, title: str, plan: SplitPlan | None = None, min_visibility: float = 0.0,
           classes: tuple[str, ...] = (), show_progress: bool = True) -> DatasetCard:
    """The card's numbers of ``session`` (one session, or a merged root), view by view."""
    stats = {o.id: ObjectStats(o.id, o.name, [round(float(v), 4) for v in o.dimensions_m]) for o in session.objects}
    per_session: dict[str, tuple[pathlib.Path, int, set[str]]] = {}
    instances = 0
    for view in progress(session.views, "card", show_progress, unit="view"):
        sid, folder = _session_of(session, view)
        split = plan.of(view.id) if plan is not None else None
        _, count, splits = per_session.get(sid, (folder, 0, set()))
        per_session[sid] = (folder, count + 1, splits | ({split} if split else set()))
        instances += _count_view(stats, view.labels(), view.id, sid, split, min_visibility)
    sessions = [_session_stats(sid, folder, n, splits) for sid, (folder, n, splits) in per_session.items()]
    return DatasetCard(title, str(session.path), len(session.views), instances, min_visibility,
                       list(stats.values()), sessions, list(classes) or class_names(session),
                       None if plan is None else plan.to_json())


def write_card(session: Session, out_dir: pathlib.Path, plan: SplitPlan | None = None,
               options: ExportOptions | None = None, title: str = "", min_visibility: float = 0.0,
               show_progress: bool = True) -> DatasetCard:
    """Writes DATASET_CARD.md, card.json and card/*.png into ``out_dir``; returns the card."""
    if options is not None:
        min_visibility, show_progress = options.min_visibility, options.progress
    card = gather(session, title or f"dataset {session.session_id}", plan, min_visibility,
                  options.classes if options is not None else (), show_progress)
    out_dir.mkdir(parents=True, exist_ok=True)
    card.figures = draw_figures(card, session, out_dir / FIGURES, FIGURES)
    atomic_write_json(out_dir / "card.json", card.to_json())
    atomic_write_text(out_dir / CARD_FILE, render_markdown(card))
    return card
