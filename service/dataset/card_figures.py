"""The dataset card's figures (PNG, matplotlib's Agg canvas: no display, no server, no pyplot state).

Per object: ``<id>-views.png`` (a polar plot of the viewpoints around the object: azimuth in the
object's frame as the angle, elevation as the distance from the rim, 90° at the centre; the
distances; the visibility and truncation histograms; the box) and ``<id>-sheet.png`` (a contact sheet:
up to 12 labeled views spread over the dataset, each cropped around the object with its 2D box);
``overview.png``: the labeled instances of each object per split.
"""
from __future__ import annotations

import io
import math
import pathlib
from typing import TYPE_CHECKING

import cv2
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.projections.polar import PolarAxes

from labelbot.service.dataset.atomic import atomic_write_bytes
from labelbot.wire.images import try_read_image

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from labelbot.service.dataset.card import DatasetCard, ObjectStats
    from labelbot.service.dataset.session import Session, SessionView

__all__ = ["draw_figures"]

SHEET_TILES = 12
SPLIT_COLOURS = {"train": "#3b7dd8", "val": "#e8862a", "test": "#4caf50", None: "#555555"}


def _save(fig: Figure, path: pathlib.Path) -> None:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    atomic_write_bytes(path, buf.getvalue())


def _file_name(object_id: str, what: str) -> str:
    return f"{object_id}-{what}.png"


def _overview(card: DatasetCard, path: pathlib.Path) -> None:
    names = [o.name for o in card.objects]
    splits = list((card.split or {}).get("counts", {})) or [None]
    fig = Figure(figsize=(7.5, 0.6 + 0.45 * max(1, len(names))), layout="constrained")
    ax = fig.add_subplot()
    left = np.zeros(len(names))
    for split in splits:
        counts = np.array([o.splits.get(split, 0) if split else o.views for o in card.objects], float)
        ax.barh(names, counts, left=left, color=SPLIT_COLOURS.get(split, "#888"), label=split or "views")
        left += counts
    ax.invert_yaxis()
    ax.set_xlabel("views in which the object is labeled")
    if splits != [None]:
        ax.legend(loc="lower right")
    ax.set_title(f"{card.views} views, {card.instances} labeled instances")
    _save(fig, path)


def _polar(ax: PolarAxes, o: ObjectStats, splits: list[str | None]) -> None:
    theta = np.radians(np.asarray(o.azimuth_deg, float))
    r = 90.0 - np.asarray(o.elevation_deg, float)
    colours = [SPLIT_COLOURS.get(s, "#555") for s in splits] if len(splits) == len(theta) else "#3b7dd8"
    ax.scatter(theta, r, s=14, c=colours, alpha=0.8)
    ax.set_rlim(0, 90)
    ax.set_rlabel_position(100)
    ax.set_rticks([30, 60], labels=["60°", "30°"])      # the rim is the horizon (0°)
    ax.set_title("viewpoints: azimuth; elevation 90° at the centre, 0° at the rim\n"
                 "(blue train, orange val, green test)", fontsize=9)


def _hist(ax: Axes, values: list[float], title: str, bins: np.ndarray, xlabel: str) -> None:
    ax.hist(values, bins=list(bins), color="#3b7dd8", edgecolor="white")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel("views", fontsize=8)


def _object_views(o: ObjectStats, splits: list[str | None], path: pathlib.Path) -> None:
    fig = Figure(figsize=(12, 6.5), layout="constrained")
    fig.suptitle(f"{o.name} ({o.id}): {o.views} views in {len(o.sessions)} sessions")
    polar = fig.add_subplot(2, 3, 1, projection="polar")
    assert isinstance(polar, PolarAxes)
    _polar(polar, o, splits)
    top = max(o.distance_m, default=1.0)
    _hist(fig.add_subplot(2, 3, 2), o.distance_m, "camera distance to the box centre",
          np.linspace(0, max(1.0, math.ceil(top * 2) / 2), 13), "metres")
    _hist(fig.add_subplot(2, 3, 3), o.elevation_deg, "elevation", np.linspace(-30, 90, 13), "degrees")
    _hist(fig.add_subplot(2, 3, 4), o.visibility, "visibility (depth test)", np.linspace(0, 1, 11), "share visible")
    _hist(fig.add_subplot(2, 3, 5), o.truncation, "truncation", np.linspace(0, 1, 11), "share outside the image")
    ax = fig.add_subplot(2, 3, 6)
    ax.bar(["length", "width", "height"], o.dimensions_m, color=["#3b7dd8", "#e8862a", "#4caf50"])
    for k, v in enumerate(o.dimensions_m):
        ax.text(k, v, f"{v:.3f} m", ha="center", va="bottom", fontsize=8)
    ax.set_title("box size (the labels' box)", fontsize=9)
    ax.set_ylabel("metres", fontsize=8)
    _save(fig, path)


def _crop(view: SessionView, object_id: str) -> np.ndarray | None:
    """The view's colour image around the object, its 2D box drawn (RGB), or None."""
    entry = next((e for e in view.labels().get("objects", []) if e.get("id") == object_id), None)
    bgr = try_read_image(view.color_path)
    if entry is None or entry.get("box_2d_px") is None or bgr is None:
        return None
    h, w = bgr.shape[:2]
    x0, y0, x1, y1 = (float(v) for v in entry["box_2d_px"])
    corner0, corner1 = (int(round(x0)), int(round(y0))), (int(round(x1)), int(round(y1)))
    cv2.rectangle(bgr, corner0, corner1, (255, 0, 255), 2)   # magenta: seen on any object colour
    mx, my = max(20.0, 0.25 * (x1 - x0)), max(20.0, 0.25 * (y1 - y0))
    a, b = int(max(0, x0 - mx)), int(max(0, y0 - my))
    c, d = int(min(w, x1 + mx + 1)), int(min(h, y1 + my + 1))
    if c <= a or d <= b:
        return None
    return cv2.cvtColor(bgr[b:d, a:c], cv2.COLOR_BGR2RGB)


def _sheet(o: ObjectStats, views: dict[str, SessionView], path: pathlib.Path) -> bool:
    names = o.sample_views
    if not names:
        return False
    picks = sorted({names[int(round(i))] for i in np.linspace(0, len(names) - 1, min(SHEET_TILES, len(names)))},
                   key=names.index)
    tiles: list[tuple[str, np.ndarray]] = []
    for n in picks:
        tile = _crop(views[n], o.id) if n in views else None
        if tile is not None:
            tiles.append((n, tile))
    if not tiles:
        return False
    cols = min(4, len(tiles))
    rows = math.ceil(len(tiles) / cols)
    fig = Figure(figsize=(3.2 * cols, 2.9 * rows), layout="constrained")
    fig.suptitle(f"{o.name}: {len(tiles)} of its {o.views} labeled views (magenta: the 2D box)")
    for k, (n, tile) in enumerate(tiles):
        ax = fig.add_subplot(rows, cols, k + 1)
        ax.imshow(tile)
        ax.set_title(n if len(n) <= 36 else "…" + n[-35:], fontsize=7)
        ax.axis("off")
    _save(fig, path)
    return True


def draw_figures(card: DatasetCard, session: Session, folder: pathlib.Path, rel: str) -> dict[str, str]:
    """Draws every figure into ``folder``; returns what -> path relative to the card (``rel/<file>``)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {"overview": f"{rel}/overview.png"}
    _overview(card, folder / "overview.png")
    views = {v.id: v for v in session.views}
    for o in card.objects:
        if not o.views:
            continue
        _object_views(o, o.view_splits, folder / _file_name(o.id, "views"))
        out[f"{o.id}:views"] = f"{rel}/{_file_name(o.id, 'views')}"
        if _sheet(o, views, folder / _file_name(o.id, "sheet")):
            out[f"{o.id}:sheet"] = f"{rel}/{_file_name(o.id, 'sheet')}"
    return out
