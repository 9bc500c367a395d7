"""Ultralytics YOLO detection layout.

``images/train/<view_id>.png``, ``labels/train/<view_id>.txt`` (one ``class cx cy w h`` line per
object, normalised to 0..1 from the image's top-left edge) and ``data.yaml`` (``path``, ``train``,
``val``, ``names``). There is no separate validation split: ``val`` points at the training images.
"""
from __future__ import annotations

import json
import pathlib

from labelbot.service.dataset.atomic import atomic_write_text
from labelbot.service.dataset.export.common import (
    ExportOptions,
    ExportSummary,
    class_index,
    class_names,
    edge_box,
    iter_views,
    kept_objects,
    place_image,
)
from labelbot.service.dataset.session import Session


def _yaml_str(text: str) -> str:
    """A YAML double-quoted scalar (JSON string syntax is valid YAML)."""
    return json.dumps(text, ensure_ascii=False)


def export_yolo(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:
    names = class_names(session)
    images = out_dir / "images" / "train"
    labels = out_dir / "labels" / "train"
    images.mkdir(parents=True, exist_ok=True)
    labels.mkdir(parents=True, exist_ok=True)
    summary = ExportSummary("yolo", out_dir)
    w, h = session.camera.width, session.camera.height
    for view, data in iter_views(session, options, "yolo"):
        lines = []
        for entry in kept_objects(data, options):
            x0, y0, x1, y1 = edge_box(entry["box_2d_px"], w, h)
            cx, cy, bw, bh = (x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h
            lines.append(f"{class_index(names, entry['name'])} {cx:.6f} {cy:.6f} {bw:.6f} {bh:.6f}")
        place_image(view.color_path, images / f"{view.id}.png", options.link)
        atomic_write_text(labels / f"{view.id}.txt", "".join(line + "\n" for line in lines))
        summary.images += 1
        summary.annotations += len(lines)
    yaml = [f"path: {_yaml_str(str(out_dir.resolve()))}", "train: images/train", "val: images/train",
            f"nc: {len(names)}", "names:"] + [f"  {i}: {_yaml_str(n)}" for i, n in enumerate(names)]
    atomic_write_text(out_dir / "data.yaml", "\n".join(yaml) + "\n")
    return summary
