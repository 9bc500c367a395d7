"""Instance masks of a labeled view: ``instances.png`` and the per-object ``mask`` of labels.json.

:func:`view_instances` runs the mask computation (:mod:`labelbot.service.geometry.masks`) on a
frame and its :class:`~labelbot.service.dataset.labeling.ViewLabels` (the boxes the view's labels
hold, refined where the writer refined them); the session writer calls it on the writer thread, and
so can anything that re-labels a saved view. :func:`mask_entry` is what labels.json keeps per object;
:func:`object_mask` reads it back (None for a session written before masks, or with masks off).

Ids (docs/dataset.md): 0 = background, ``k + 1`` = the k-th entry of the view's labels.json
``objects`` (``instance_id`` of that entry says it too).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import cv2
import numpy as np

from labelbot.service.dataset.atomic import DatasetError
from labelbot.service.geometry.masks import MASK_METHODS, MaskBox, instance_masks, rle_decode, rle_encode

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import ViewLabels

INSTANCES_FILE = "instances.png"
__all__ = ["INSTANCES_FILE", "MASK_METHODS", "encode_instances", "mask_entry", "object_mask", "view_instances"]


def view_instances(depth_mm: np.ndarray, color_rgb: np.ndarray, view_labels: ViewLabels,
                   method: str = "grabcut") -> np.ndarray:
    """The instance image ``(H, W)`` of a view: ``k + 1`` where ``view_labels.objects[k]`` is seen."""
    boxes = [MaskBox(np.asarray(lb.T_camera_object, float), np.asarray(lb.object.dimensions_m, float))
             for lb in view_labels.objects]
    return instance_masks(depth_mm, color_rgb, view_labels.intrinsics, boxes, method)


def encode_instances(instances: np.ndarray) -> bytes:
    """``instances.png``: lossless; ids compress to almost nothing, so deflate level 1 costs a few ms
    and saves ~0.9 MB at 1280x720."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(instances), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ValueError("the instance image could not be encoded as PNG")
    return buf.tobytes()


def mask_entry(instances: np.ndarray, k: int) -> dict:
    """labels.json fields of the k-th object: ``instance_id``, ``mask`` (COCO uncompressed RLE,
    column-major) and ``mask_area_px``."""
    m = np.asarray(instances) == k + 1
    return {"instance_id": k + 1, "mask": rle_encode(m), "mask_area_px": int(np.count_nonzero(m))}


def object_mask(entry: dict, width: int, height: int, where: str = "labels.json") -> np.ndarray | None:
    """The boolean mask of one labels.json object, None when it has none; DatasetError (naming
    ``where``) when it is malformed or of another size than the image."""
    rle = entry.get("mask")
    if rle is None:
        return None
    try:
        m = rle_decode(rle)
    except ValueError as exc:
        raise DatasetError(f"{where}: mask of {entry.get('id')!r}: {exc}") from None
    if m.shape != (height, width):
        raise DatasetError(f"{where}: mask of {entry.get('id')!r} is {m.shape[1]}x{m.shape[0]}, "
                           f"the image {width}x{height}")
    return m
