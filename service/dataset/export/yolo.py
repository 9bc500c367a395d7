"""Ultralytics YOLO detection and segmentation layouts.

``images/<split>/<view_id>.png``, ``labels/<split>/<view_id>.txt`` for every split of the export
(``train``, ``val`` and ``test`` when asked for; export.split) and ``data.yaml`` (``path``, ``train``,
``val``, ``test``, ``nc``, ``names``): ``val`` is the validation folder, never the training one.
One line per object, normalised to 0..1 from the image's top-left edge:
``class cx cy w h`` (``task = "detect"``), or ``class x1 y1 x2 y2 ...`` (``task = "segment"``:
the outer contour of the largest part of the object's instance mask; objects without a mask are
left out, and a session without any mask is refused).
"""
from __future__ import annotations

import json
import pathlib

import numpy as np

from labelbot.service.dataset.atomic import DatasetError, atomic_write_text
from labelbot.service.dataset.export.common import (
    YOLO_TASKS,
    ExportOptions,
    ExportSummary,
    class_index,
    class_names,
    edge_box,
    iter_views,
    kept_objects,
    place_image,
)
from labelbot.service.dataset.instances import object_mask
from labelbot.service.dataset.session import Session
from labelbot.service.geometry.masks import mask_polygon


def _yaml_str(text: str) -> str:
    """A YAML double-quoted scalar (JSON string syntax is valid YAML)."""
    return json.dumps(text, ensure_ascii=False)


def _segment_line(cls: int, entry: dict, width: int, height: int, where: str) -> str | None:
    """``class x1 y1 ...`` of the object's mask polygon (pixel-edge coordinates / image size), None
    without a mask."""
    mask = object_mask(entry, width, height, where)
    poly = None if mask is None else mask_polygon(mask)
    if poly is None:
        return None
    xy = np.clip(poly / np.array([width, height], float), 0.0, 1.0)
    return f"{cls} " + " ".join(f"{x:.6f} {y:.6f}" for x, y in xy)


def export_yolo(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:
    names = class_names(session, options)
    for split in options.split_names():
        (out_dir / "images" / split).mkdir(parents=True, exist_ok=True)
        (out_dir / "labels" / split).mkdir(parents=True, exist_ok=True)
    summary = ExportSummary("yolo", out_dir)
    w, h = session.camera.width, session.camera.height
    if options.task not in YOLO_TASKS:
        raise DatasetError(f"unknown YOLO task {options.task!r}; choose one of {', '.join(YOLO_TASKS)}")
    segment = options.task == "segment"
    if segment and not any(view.labels().get("instances") for view in session.views):
        raise DatasetError("the session has no instance masks (written before masks or with [dataset] masks = "
                           "\"off\"); export it with --task detect")
    for view, data in iter_views(session, options, "yolo"):
        split = options.split_of(view.id)
        images, labels = out_dir / "images" / split, out_dir / "labels" / split
        lines = []
        for entry in kept_objects(data, options):
            cls = class_index(names, entry["name"])
            if segment:
                line = _segment_line(cls, entry, w, h, str(view.labels_path))
                if line is not None:
                    lines.append(line)
                continue
            x0, y0, x1, y1 = edge_box(entry["box_2d_px"], w, h)
            cx, cy, bw, bh = (x0 + x1) / 2 / w, (y0 + y1) / 2 / h, (x1 - x0) / w, (y1 - y0) / h
            lines.append(f"{cls} {cx:.6f} {cy:.6f} {bw:.6f} {bh:.6f}")
        place_image(view.color_path, images / f"{view.id}.png", options.link)
        atomic_write_text(labels / f"{view.id}.txt", "".join(line + "\n" for line in lines))
        summary.images += 1
        summary.annotations += len(lines)
    yaml = [f"path: {_yaml_str(str(out_dir.resolve()))}"] + [f"{s}: images/{s}" for s in options.split_names()]
    yaml += [f"nc: {len(names)}", "names:"]
    yaml += [f"  {i}: {_yaml_str(n)}" for i, n in enumerate(names)]
    atomic_write_text(out_dir / "data.yaml", "\n".join(yaml) + "\n")
    return summary
