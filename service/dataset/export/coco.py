"""COCO instances JSON (detection): one annotation file per split, ``annotations/instances_<split>.json``
(``train``, ``val``, ``test`` as the export's split has them; export.split), the images in ``images/``.

``bbox`` is ``[x, y, w, h]`` from the image's top-left edge (ours + 0.5 px), ``iscrowd = 0``; one
category per distinct object name (ids from 1). ``segmentation`` is the object's instance mask as
COCO's uncompressed RLE (column-major, as labels.json keeps it) and ``area`` its pixel count; an
object without a mask (sessions written before masks or with ``[dataset] masks = "off"``, or a mask
with no pixel) gets ``segmentation = []`` and ``area = w·h`` as before. Each annotation also carries
our extras under ``labelbot`` (object id, owner, place, truncation, visibility).
"""
from __future__ import annotations

import pathlib

from labelbot.service.dataset.atomic import atomic_write_json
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
from labelbot.service.dataset.instances import object_mask
from labelbot.service.dataset.session import Session


def _annotation(entry: dict, image_id: int, ann_id: int, names: list[str], w: int, h: int, where: str) -> dict:
    x0, y0, x1, y1 = edge_box(entry["box_2d_px"], w, h)
    bw, bh = x1 - x0, y1 - y0
    mask = object_mask(entry, w, h, where)
    segmentation: dict | list = []
    area: float = bw * bh
    if mask is not None and mask.any():
        segmentation, area = entry["mask"], int(mask.sum())
    return {
        "id": ann_id, "image_id": image_id, "category_id": class_index(names, entry["name"]) + 1,
        "bbox": [x0, y0, bw, bh], "area": area, "iscrowd": 0, "segmentation": segmentation,
        "labelbot": {"object_id": entry["id"], "name": entry["name"], "owner": entry.get("owner", ""),
                     "place": entry.get("place", ""), "truncation": entry.get("truncation"),
                     "visibility": entry.get("visibility")},
    }


def export_coco(session: Session, out_dir: pathlib.Path, options: ExportOptions) -> ExportSummary:
    names = class_names(session, options)
    images_dir = out_dir / "images"
    images_dir.mkdir(parents=True, exist_ok=True)
    w, h = session.camera.width, session.camera.height
    images: dict[str, list[dict]] = {s: [] for s in options.split_names()}
    annotations: dict[str, list[dict]] = {s: [] for s in options.split_names()}
    for image_id, (view, data) in enumerate(iter_views(session, options, "coco"), start=1):
        split = options.split_of(view.id)
        file_name = f"{view.id}.png"
        place_image(view.color_path, images_dir / file_name, options.link)
        images[split].append({"id": image_id, "file_name": file_name, "width": w, "height": h,
                              "labelbot_view_id": view.id, "labelbot_split": split,
                              "stamp_ns": data.get("stamp_ns", view.stamp_ns)})
        for entry in kept_objects(data, options):
            n = sum(len(a) for a in annotations.values()) + 1      # ids unique over the splits
            annotations[split].append(_annotation(entry, image_id, n, names, w, h, str(view.labels_path)))
    categories = [{"id": i + 1, "name": n, "supercategory": "object"} for i, n in enumerate(names)]
    (out_dir / "annotations").mkdir(exist_ok=True)
    for split in options.split_names():
        doc = {"info": {"description": f"labelbot {session.session_id}, {split} split", "version": "1.0",
                        "date_created": session.created},
               "licenses": [], "images": images[split], "annotations": annotations[split], "categories": categories}
        atomic_write_json(out_dir / "annotations" / f"instances_{split}.json", doc, indent=None)
    return ExportSummary("coco", out_dir, sum(map(len, images.values())), sum(map(len, annotations.values())))
