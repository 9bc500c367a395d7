"""What every exporter shares: the views to export, image copies, class names, box conventions.

Our pixel convention puts the centre of the top-left pixel at (0, 0), so the image spans
[-0.5, W-0.5]. COCO, YOLO and Objectron's normalised points measure from the image's top-left
*edge*, so they get ``+0.5``; KITTI's boxes and P2 use pixel centres like ours.
"""
from __future__ import annotations

import os
import pathlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from labelbot.service.dataset.atomic import DatasetError, atomic_write_bytes
from labelbot.service.dataset.progress import progress
from labelbot.service.dataset.session import Session, SessionView

if TYPE_CHECKING:
    from labelbot.service.dataset.export.split import SplitPlan, SplitSpec


@dataclass(frozen=True)
class ExportOptions:
    """``min_visibility``: objects less visible than this (0..1, depth test) are left out.
    ``link``: hard-link images instead of copying them (falls back to a copy across devices).
    ``progress``: show a tqdm bar on stderr (only when stderr is a terminal).
    ``task``: YOLO's label kind, ``detect`` or ``segment`` (one of YOLO_TASKS).
    ``split``: how to split (export.split; None: the default, 0.8/0.2 by session, seed 0);
    ``previous``: a previous export's ``sessions.json`` whose split and class ids are kept.
    ``card``: write the dataset card (DATASET_CARD.md, card.json, figures/*.png) into the export folder.
    ``plan`` and ``classes`` are filled in by ``export_session`` (the split made, the class names in
    id order) for the exporters."""

    min_visibility: float = 0.1
    link: bool = False
    progress: bool = True
    task: str = "detect"      # YOLO only: "detect" (boxes) or "segment" (mask polygons)
    split: SplitSpec | None = None
    previous: pathlib.Path | None = None
    card: bool = True
    plan: SplitPlan | None = None
    classes: tuple[str, ...] = field(default=())

    def split_of(self, view_id: str) -> str:
        """The split a view is exported into (``train`` without a plan)."""
        return (self.plan.of(view_id) if self.plan is not None else None) or "train"

    def split_names(self) -> tuple[str, ...]:
        return self.plan.spec.names if self.plan is not None else ("train",)


YOLO_TASKS = ("detect", "segment")


@dataclass
class ExportSummary:
    format: str
    out_dir: pathlib.Path
    images: int = 0
    annotations: int = 0
    splits: dict[str, int] = field(default_factory=dict)      # exported images per split
    notes: list[str] = field(default_factory=list)             # one line each: an empty split, dropped views

    def describe(self) -> str:
        """The one line `labelbot export` ends with: what was written, counted as this format counts it,
        and per split."""
        splits = f" ({', '.join(f'{k} {v}' for k, v in self.splits.items())})" if self.splits else ""
        if self.format == "ply":
            return f"exported {self.images} scene clouds{splits}, one PLY per view, to {self.out_dir}"
        if self.format == "mcap":
            return (f"exported {self.images} views{splits} with {self.annotations} object labels as MCAP "
                    f"to {self.out_dir}")
        return f"exported {self.images} images{splits}, {self.annotations} objects as {self.format} to {self.out_dir}"


def iter_views(session: Session, options: ExportOptions, desc: str) -> Iterator[tuple[SessionView, dict]]:
    """Each listed view with its parsed labels.json, behind a progress bar on stderr (a terminal only)."""
    for view in progress(session.views, desc, options.progress, unit="view"):
        yield view, view.labels()


def kept_objects(labels: dict, options: ExportOptions) -> list[dict]:
    """Objects of a view that are in the image and visible enough to be annotated."""
    kept = []
    for entry in labels.get("objects", []):
        box = entry.get("box_2d_px")
        if box is None or len(box) != 4 or box[2] <= box[0] or box[3] <= box[1]:
            continue
        if float(entry.get("visibility", 0.0)) < options.min_visibility:
            continue
        kept.append(entry)
    return kept


def class_key(name: str) -> str:
    """Names that differ only in case or spacing are one class."""
    return " ".join(str(name).split()).lower()


def class_names(session: Session, options: ExportOptions | None = None) -> list[str]:
    """One class per distinct object name, in the order the objects were taught (the export's class
    list when ``export_session`` made one: ids stable across exports)."""
    if options is not None and options.classes:
        return list(options.classes)
    names: dict[str, str] = {}
    for obj in session.objects:
        key = class_key(obj.name) or "object"
        names.setdefault(key, " ".join(obj.name.split()) or "object")
    return list(names.values())


def class_index(names: list[str], name: str) -> int:
    keys = [class_key(n) for n in names]
    key = class_key(name) or "object"
    if key not in keys:
        raise DatasetError(f"object name {name!r} is not among the session's objects")
    return keys.index(key)


def edge_box(box_2d_px: Sequence[float], width: int, height: int) -> tuple[float, float, float, float]:
    """Our [x0, y0, x1, y1] (pixel centres) as pixel-edge coordinates clipped to [0, W] × [0, H]."""
    x0, y0, x1, y1 = (float(v) + 0.5 for v in box_2d_px)
    return max(0.0, x0), max(0.0, y0), min(float(width), x1), min(float(height), y1)


def place_image(src: pathlib.Path, dst: pathlib.Path, link: bool) -> None:
    """Copy (atomically) or hard-link ``src`` to ``dst``."""
    if link:
        try:
            tmp = dst.with_name(f".tmp-{dst.name}.{os.getpid()}")
            if tmp.exists():
                tmp.unlink()
            os.link(src, tmp)
            os.replace(tmp, dst)
            return
        except OSError:
            pass  # other device or no hard links: copy instead
    atomic_write_bytes(dst, src.read_bytes())


def prepare_out_dir(out_dir: pathlib.Path, force: bool) -> pathlib.Path:
    """Create ``out_dir``; an existing non-empty folder needs ``force`` (no stale files mixed in)."""
    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise DatasetError(f"output {out_dir} exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not force:
        raise DatasetError(f"output folder {out_dir} is not empty (use --force to write into it)")
    out_dir.mkdir(parents=True, exist_ok=True)
    return out_dir
