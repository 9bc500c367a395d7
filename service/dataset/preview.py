"""A preview picture of one view: 2D boxes (green), projected 3D box edges (blue) and label text.

Works on RGB images (docs/conventions.md); the colours below are RGB. cv2 drawing only.
"""
from __future__ import annotations

import unicodedata
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from labelbot.service.dataset.labeling import ViewLabels

GREEN_RGB = (0, 220, 0)
BLUE_RGB = (30, 90, 255)
TEXT_RGB = (255, 255, 255)
TEXT_BG_RGB = (20, 20, 20)
_COORD_LIMIT_PX = 100_000.0  # clamp far-off points so integer pixel maths cannot overflow


def label_text(name: str, owner: str, place: str) -> str:
    """``name / owner / place`` with empty parts left out, reduced to printable ASCII for cv2's fonts."""
    parts = [p.strip() for p in (name, owner, place) if p and p.strip()]
    text = " / ".join(" ".join(p.split()) for p in parts) or "object"
    text = "".join(c for c in unicodedata.normalize("NFKD", text) if not unicodedata.combining(c))
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in text)


def _pt(p: npt.ArrayLike) -> tuple[int, int]:
    u, v = np.clip(np.asarray(p, dtype=np.float64), -_COORD_LIMIT_PX, _COORD_LIMIT_PX)
    return int(round(u)), int(round(v))


def _overlaps(a: Sequence[float], b: Sequence[float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _draw_label(img: np.ndarray, text: str, x0: float, y0: float, scale: float,
                placed: list[tuple[int, int, int, int]]) -> None:
    """Text on a filled box above the 2D box (inside its top when there is no room above),
    moved up or down until it does not cover a label drawn before."""
    import cv2

    font = cv2.FONT_HERSHEY_SIMPLEX
    thickness = max(1, int(round(scale * 2)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
    pad = max(2, int(round(4 * scale)))
    h, w = img.shape[:2]
    box_w, box_h = tw + 2 * pad, th + base + 2 * pad
    bx = int(np.clip(round(x0), 0, max(0, w - box_w)))
    first = int(round(y0)) - box_h
    candidates = [first - k * box_h for k in range(0, 8)] + [int(round(y0)) + k * box_h for k in range(0, 8)]
    by = None
    for y in candidates:
        if 0 <= y <= h - box_h and not any(_overlaps((bx, y, bx + box_w, y + box_h), r) for r in placed):
            by = y
            break
    if by is None:
        by = int(np.clip(first, 0, max(0, h - box_h)))
    placed.append((bx, by, bx + box_w, by + box_h))
    cv2.rectangle(img, (bx, by), (bx + box_w, by + box_h), TEXT_BG_RGB, thickness=-1)
    cv2.putText(img, text, (bx + pad, by + pad + th), font, scale, TEXT_RGB, thickness, cv2.LINE_AA)


def draw_preview(color_rgb: np.ndarray, view_labels: ViewLabels) -> np.ndarray:
    """A copy of ``color_rgb`` (H, W, 3 uint8 RGB) with every object's boxes and label drawn."""
    import cv2

    img = np.array(color_rgb, dtype=np.uint8, copy=True)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"color image must be (H, W, 3) RGB, got {img.shape}")
    h, w = img.shape[:2]
    scale = max(0.4, min(w, h) / 900.0)
    line = max(1, int(round(min(w, h) / 360.0)))
    for label in view_labels.objects:
        for a, b in label.edges_px:
            cv2.line(img, _pt(a), _pt(b), BLUE_RGB, line, cv2.LINE_AA)
    shown = [(lb, lb.box_2d_px) for lb in view_labels.objects if lb.box_2d_px is not None]
    for _, (x0, y0, x1, y1) in shown:
        cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), GREEN_RGB, line + 1)
    placed: list[tuple[int, int, int, int]] = []
    for label, box in shown:
        obj = label.object
        _draw_label(img, label_text(obj.name, obj.owner, obj.place), box[0], box[1], scale, placed)
    return img


MASK_RGB = (255, 60, 40)
TOUCH_RGB = (255, 230, 0)


def draw_proposal(color_rgb: np.ndarray, edges_px: Sequence[tuple[tuple[float, float], tuple[float, float]]],
                  mask: np.ndarray | None, box_2d_px: Sequence[float] | None, touch_px: Sequence[float] | None,
                  text: str) -> np.ndarray:
    """A copy of ``color_rgb`` with a proposed box: its mask tinted, its 3D edges (blue), its 2D box
    (green), the touched point (a yellow ring) and ``text`` (what is proposed, or why nothing is)."""
    import cv2

    img = np.array(color_rgb, dtype=np.uint8, copy=True)
    h, w = img.shape[:2]
    scale = max(0.4, min(w, h) / 900.0)
    line = max(1, int(round(min(w, h) / 360.0)))
    if mask is not None and mask.shape == (h, w) and mask.any():
        tint = np.array(MASK_RGB, np.float32)
        img[mask] = (0.55 * img[mask] + 0.45 * tint).astype(np.uint8)
    for a, b in edges_px:
        cv2.line(img, _pt(a), _pt(b), BLUE_RGB, line, cv2.LINE_AA)
    if box_2d_px is not None:
        x0, y0, x1, y1 = box_2d_px
        cv2.rectangle(img, _pt((x0, y0)), _pt((x1, y1)), GREEN_RGB, line)
    if touch_px is not None:
        cv2.circle(img, _pt(touch_px), 4 * line + 2, TOUCH_RGB, line + 1, cv2.LINE_AA)
    placed: list[tuple[int, int, int, int]] = []
    ascii_text = label_text(text, "", "")
    _draw_label(img, ascii_text, 4, 4 + 30 * scale, scale, placed)
    return img
